//! The emulator's parameters as the MAVLink parameter protocol sees them.
//!
//! Every parameter is declared once, in [`PARAMS`], with ArduSub's name, default, range and
//! units where ArduSub has it, and a `SIM_` name for emulator-only ones. Values are `f32`
//! on the wire, as in ArduPilot; `PARAM_SET` values are clamped to the declared range and
//! rounded for integer types, and the reply `PARAM_VALUE` carries the value actually stored.
//! Typed access from the autopilot is by [`P`] (an array index, no string compare), so the
//! 400 Hz loop never looks names up.

use mavlink::dialects::ardupilotmega::MavParamType;

/// Wire type of a parameter (ArduPilot's `AP_Int8/16/32`, `AP_Float`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    Int8,
    Int16,
    Int32,
    Real32,
}

impl ParamKind {
    pub fn mav_type(self) -> MavParamType {
        match self {
            ParamKind::Int8 => MavParamType::MAV_PARAM_TYPE_INT8,
            ParamKind::Int16 => MavParamType::MAV_PARAM_TYPE_INT16,
            ParamKind::Int32 => MavParamType::MAV_PARAM_TYPE_INT32,
            ParamKind::Real32 => MavParamType::MAV_PARAM_TYPE_REAL32,
        }
    }
}

/// One parameter declaration: name on the wire, default, inclusive range, type, and
/// whether `PARAM_SET` may change it.
#[derive(Debug, Clone, Copy)]
pub struct ParamDef {
    pub name: &'static str,
    pub default: f32,
    pub min: f32,
    pub max: f32,
    pub kind: ParamKind,
    pub read_only: bool,
    /// Units and meaning, for `--list-params` and the docs.
    pub doc: &'static str,
}

macro_rules! params {
    ($( $var:ident = $name:literal, $def:expr, $min:expr, $max:expr, $kind:ident, $ro:expr, $doc:literal; )*) => {
        /// Typed handle of a fixed (non-stream) parameter: its index in [`PARAMS`].
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        #[allow(non_camel_case_types)]
        pub enum P { $($var),* }
        /// The fixed parameters, in `P` order (stream rates `SRn_*` follow them in the table).
        pub const PARAMS: &[ParamDef] = &[
            $(ParamDef { name: $name, default: $def, min: $min, max: $max, kind: ParamKind::$kind, read_only: $ro, doc: $doc }),*
        ];
    };
}

params! {
    ArmingCheck = "ARMING_CHECK", 1.0, 0.0, 8191.0, Int32, false,
        "pre-arm check bitmask (1 = all; 256 = battery); 0 disables the boot-time battery check";
    FrameConfig = "FRAME_CONFIG", 1.0, 1.0, 1.0, Int8, true,
        "frame: 1 = vectored six-thruster BlueROV2 (the only one emulated)";
    FsGcsEnable = "FS_GCS_ENABLE", 2.0, 0.0, 4.0, Int8, false,
        "GCS failsafe: 0 off, 1 warn, 2 disarm, 3 depth hold, 4 surface";
    FsGcsTimeout = "FS_GCS_TIMEOUT", 5.0, 0.1, 120.0, Real32, false,
        "s without a SYSID_MYGCS heartbeat before the GCS failsafe";
    FsPilotInput = "FS_PILOT_INPUT", 2.0, 0.0, 2.0, Int8, false,
        "pilot input failsafe: 0 off, 1 warn, 2 disarm";
    FsPilotTimeout = "FS_PILOT_TIMEOUT", 3.0, 0.1, 3.0, Real32, false,
        "s without MANUAL_CONTROL/RC override before the pilot input failsafe";
    JsGainDefault = "JS_GAIN_DEFAULT", 0.5, 0.1, 1.0, Real32, false,
        "pilot gain at boot";
    JsGainMax = "JS_GAIN_MAX", 1.0, 0.2, 1.0, Real32, false, "highest pilot gain";
    JsGainMin = "JS_GAIN_MIN", 0.25, 0.1, 0.8, Real32, false, "lowest pilot gain";
    JsGainSteps = "JS_GAIN_STEPS", 4.0, 1.0, 10.0, Int8, false,
        "number of gain steps between JS_GAIN_MIN and JS_GAIN_MAX";
    JsThrGain = "JS_THR_GAIN", 1.0, 0.5, 4.0, Real32, false, "extra gain on the throttle stick";
    MavGcsSysidHi = "MAV_GCS_SYSID_HI", 0.0, 0.0, 255.0, Int16, false,
        "highest GCS system id (ArduPilot 4.7): above SYSID_MYGCS, every id in SYSID_MYGCS..=MAV_GCS_SYSID_HI is a GCS whose heartbeats and pilot input are accepted; at or below it, SYSID_MYGCS alone";
    PilotAccelZ = "PILOT_ACCEL_Z", 100.0, 50.0, 500.0, Int16, false,
        "cm/s/s vertical acceleration in depth hold";
    PilotSpeedDn = "PILOT_SPEED_DN", 0.0, 0.0, 500.0, Int16, false,
        "cm/s max descent in depth hold (0 = PILOT_SPEED_UP)";
    PilotSpeedUp = "PILOT_SPEED_UP", 200.0, 20.0, 500.0, Int16, false,
        "cm/s max ascent in depth hold";
    PscPosxyP = "PSC_POSXY_P", 1.0, 0.5, 2.0, Real32, false,
        "1/s horizontal position error to velocity (AC_PosControl, ArduSub default 1.0)";
    PscPoszP = "PSC_POSZ_P", 3.0, 1.0, 3.0, Real32, false,
        "1/s vertical position error to climb rate in AUTO/GUIDED/POSHOLD (ArduSub default 3.0)";
    PscVelxyI = "PSC_VELXY_I", 0.5, 0.02, 1.0, Real32, false,
        "1/s² horizontal velocity error integral to acceleration (ArduSub default 0.5)";
    PscVelxyImax = "PSC_VELXY_IMAX", 1000.0, 0.0, 4500.0, Real32, false,
        "cm/s² most acceleration the velocity integrator gives (default 1000)";
    PscVelxyP = "PSC_VELXY_P", 1.0, 0.1, 6.0, Real32, false,
        "1/s horizontal velocity error to acceleration (ArduSub default 1.0)";
    RcOverrideTime = "RC_OVERRIDE_TIME", 3.0, -1.0, 120.0, Real32, false,
        "s an RC override stays valid (-1 never expires, 0 disables overrides)";
    SimCurrentD = "SIM_CURRENT_D", 0.0, -2.0, 2.0, Real32, false, "m/s water current, down";
    SimCurrentE = "SIM_CURRENT_E", 0.0, -2.0, 2.0, Real32, false, "m/s water current, east";
    SimCurrentN = "SIM_CURRENT_N", 0.0, -2.0, 2.0, Real32, false, "m/s water current, north";
    SimCurrentVar = "SIM_CURRENT_VAR", 0.0, 0.0, 1.0, Real32, false,
        "m/s standard deviation of the slow random current variation";
    SimLockstep = "SIM_LOCKSTEP", 0.0, 0.0, 1.0, Int8, false,
        "lockstep: 1 = simulated time stops at each LOCAL_POSITION_NED sent to the client (the sender of the PARAM_SET that set 1) until its MANUAL_CONTROL / RC_CHANNELS_OVERRIDE arrives; 0 = paced. 1 at boot with --lockstep; without it, 0 and read only";
    SimOdomNoise = "SIM_ODOM_NOISE", 0.0, 0.0, 1.0, Real32, false,
        "m standard deviation of noise on reported positions";
    SimPosDelay = "SIM_POS_DELAY", 41.0, 0.0, 600.0, Real32, false,
        "s after boot before LOCAL_POSITION_NED is sent (ArduSub SITL: ~41 s)";
    SimSpeedup = "SIM_SPEEDUP", 1.0, 0.0, 1.0e6, Real32, true,
        "simulated seconds per wall second (0 = as fast as possible); read only";
    SysidMygcs = "SYSID_MYGCS", 255.0, 1.0, 255.0, Int16, false,
        "system id of the GCS whose heartbeats and pilot input are accepted (the low end of the GCS range with MAV_GCS_SYSID_HI)";
    SysidThismav = "SYSID_THISMAV", 1.0, 1.0, 255.0, Int16, false, "this vehicle's system id";
    ThrDz = "THR_DZ", 100.0, 0.0, 400.0, Int16, false,
        "PWM dead zone around mid throttle in depth hold (scaled by the pilot gain)";
    WpnavAccel = "WPNAV_ACCEL", 250.0, 50.0, 500.0, Real32, false,
        "cm/s² horizontal acceleration of AUTO/GUIDED legs (AC_WPNav default 250)";
    WpnavAccelZ = "WPNAV_ACCEL_Z", 100.0, 50.0, 500.0, Real32, false,
        "cm/s² vertical acceleration of AUTO/GUIDED legs (default 100)";
    WpnavJerk = "WPNAV_JERK", 1.0, 1.0, 20.0, Real32, false,
        "m/s³ horizontal jerk of the legs' S-curves (default 1)";
    WpnavRadius = "WPNAV_RADIUS", 200.0, 5.0, 1000.0, Real32, false,
        "cm: a waypoint with a delay is reached within this distance (default 200)";
    WpnavSpeed = "WPNAV_SPEED", 1000.0, 20.0, 2000.0, Real32, false,
        "cm/s horizontal speed between waypoints (AC_WPNav default 1000)";
    WpnavSpeedDn = "WPNAV_SPEED_DN", 150.0, 10.0, 500.0, Real32, false,
        "cm/s descent speed between waypoints (default 150)";
    WpnavSpeedUp = "WPNAV_SPEED_UP", 250.0, 10.0, 1000.0, Real32, false,
        "cm/s climb speed between waypoints (default 250)";
}

/// ArduPilot's telemetry stream groups, per link as `SRn_<name>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    RawSens,
    ExtStat,
    RcChan,
    RawCtrl,
    Position,
    Extra1,
    Extra2,
    Extra3,
    Params,
}

impl Stream {
    pub const ALL: [Stream; 9] = [
        Stream::RawSens,
        Stream::ExtStat,
        Stream::RcChan,
        Stream::RawCtrl,
        Stream::Position,
        Stream::Extra1,
        Stream::Extra2,
        Stream::Extra3,
        Stream::Params,
    ];
    /// Suffix of the `SRn_` parameter.
    pub fn suffix(self) -> &'static str {
        match self {
            Stream::RawSens => "RAW_SENS",
            Stream::ExtStat => "EXT_STAT",
            Stream::RcChan => "RC_CHAN",
            Stream::RawCtrl => "RAW_CTRL",
            Stream::Position => "POSITION",
            Stream::Extra1 => "EXTRA1",
            Stream::Extra2 => "EXTRA2",
            Stream::Extra3 => "EXTRA3",
            Stream::Params => "PARAMS",
        }
    }
    /// ArduSub's default rate in Hz (`GCS_MAVLink_Parameters.cpp`).
    pub fn default_hz(self) -> f32 {
        match self {
            Stream::RawSens | Stream::ExtStat | Stream::RcChan => 2.0,
            Stream::Position | Stream::Extra3 => 3.0,
            Stream::Extra1 | Stream::Extra2 => 10.0,
            Stream::RawCtrl | Stream::Params => 0.0,
        }
    }
    fn index(self) -> usize {
        Stream::ALL.iter().position(|s| *s == self).unwrap()
    }
}

/// Why a parameter access failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    #[error("no parameter named {0:?}")]
    Unknown(String),
    #[error("parameter {0} is read only")]
    ReadOnly(&'static str),
    /// Read only in this configuration of the simulator (see [`ParamTable::lock`]).
    #[error("parameter {name} is read only here: {why}")]
    Locked {
        name: &'static str,
        why: &'static str,
    },
    #[error("parameter {name}: value {value} is not a finite number")]
    NotFinite { name: &'static str, value: f32 },
}

/// Names and values of all parameters (fixed ones, then `SRn_*` for each link).
#[derive(Debug, Clone)]
pub struct ParamTable {
    defs: Vec<ParamDef>,
    values: Vec<f32>,
    /// Names of the stream parameters, owned (they are built per link).
    stream_names: Vec<&'static str>,
    n_links: usize,
    /// Parameters made read only by the simulator's configuration, with the reason.
    locked: Vec<(usize, &'static str)>,
}

impl ParamTable {
    /// Whether `sysid` is a GCS of this vehicle, as ArduPilot's `GCS::sysid_is_gcs`: the range
    /// SYSID_MYGCS..=MAV_GCS_SYSID_HI when the high end is above the low, else SYSID_MYGCS alone.
    /// Every GCS's heartbeats and pilot input are accepted; with two of them sending, the last
    /// writer wins (MANUAL_CONTROL sets every channel, an override the channels it names).
    pub fn sysid_is_gcs(&self, sysid: u32) -> bool {
        let lo = self.get(P::SysidMygcs) as u32;
        let hi = self.get(P::MavGcsSysidHi) as u32;
        if hi <= lo {
            sysid == lo
        } else {
            (lo..=hi).contains(&sysid)
        }
    }

    /// ArduSub's defaults, with stream-rate parameters for `n_links` links (at least one).
    pub fn new(n_links: usize) -> Self {
        let n_links = n_links.max(1);
        let mut defs: Vec<ParamDef> = PARAMS.to_vec();
        let mut stream_names = Vec::new();
        for link in 0..n_links {
            for s in Stream::ALL {
                // Leaked once per table and link; tables are created once per emulator.
                let name: &'static str =
                    Box::leak(format!("SR{link}_{}", s.suffix()).into_boxed_str());
                stream_names.push(name);
                defs.push(ParamDef {
                    name,
                    default: s.default_hz(),
                    min: 0.0,
                    max: 50.0,
                    kind: ParamKind::Int16,
                    read_only: false,
                    doc: "Hz stream rate on this link",
                });
            }
        }
        let values = defs.iter().map(|d| d.default).collect();
        ParamTable {
            defs,
            values,
            stream_names,
            n_links,
            locked: Vec::new(),
        }
    }

    /// Makes `p` read only for PARAM_SET (and [`ParamTable::set_by_name`]) because of how the
    /// simulator was started, `why` in a few words (it ends the "Param write denied" STATUSTEXT):
    /// SIM_LOCKSTEP on an emulator started without lockstep. Code can still set it
    /// ([`ParamTable::set_internal`]).
    pub fn lock(&mut self, p: P, why: &'static str) {
        let i = p as usize;
        self.locked.retain(|(j, _)| *j != i);
        self.locked.push((i, why));
    }

    pub fn len(&self) -> usize {
        self.defs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.defs.is_empty()
    }

    pub fn n_links(&self) -> usize {
        self.n_links
    }

    /// Value of a fixed parameter.
    #[inline]
    pub fn get(&self, p: P) -> f32 {
        self.values[p as usize]
    }

    /// Stream rate in Hz of `stream` on `link` (links beyond the table use link 0's rates).
    pub fn stream_hz(&self, link: usize, stream: Stream) -> f32 {
        let link = if link < self.n_links { link } else { 0 };
        self.values[PARAMS.len() + link * Stream::ALL.len() + stream.index()]
    }

    /// Sets a stream rate (REQUEST_DATA_STREAM), clamped like PARAM_SET.
    pub fn set_stream_hz(&mut self, link: usize, stream: Stream, hz: f32) {
        if link < self.n_links {
            let i = PARAMS.len() + link * Stream::ALL.len() + stream.index();
            let _ = self.set_index(i, hz, true);
        }
    }

    pub fn def(&self, index: usize) -> Option<&ParamDef> {
        self.defs.get(index)
    }

    pub fn value(&self, index: usize) -> Option<f32> {
        self.values.get(index).copied()
    }

    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.defs.iter().position(|d| d.name == name)
    }

    pub fn get_by_name(&self, name: &str) -> Option<f32> {
        self.index_of(name).map(|i| self.values[i])
    }

    /// Sets a parameter by name as PARAM_SET does: clamped to its range, rounded for
    /// integer types. Returns the index and the value stored.
    pub fn set_by_name(&mut self, name: &str, value: f32) -> Result<(usize, f32), ParamError> {
        let i = self
            .index_of(name)
            .ok_or_else(|| ParamError::Unknown(name.to_string()))?;
        self.set_index(i, value, false).map(|v| (i, v))
    }

    /// Sets a fixed parameter from code (command line, tests), bypassing read-only.
    pub fn set_internal(&mut self, p: P, value: f32) -> f32 {
        self.set_index(p as usize, value, true)
            .unwrap_or(self.values[p as usize])
    }

    fn set_index(&mut self, i: usize, value: f32, internal: bool) -> Result<f32, ParamError> {
        let d = self.defs[i];
        if d.read_only && !internal {
            return Err(ParamError::ReadOnly(d.name));
        }
        if !internal && let Some(&(_, why)) = self.locked.iter().find(|(j, _)| *j == i) {
            return Err(ParamError::Locked { name: d.name, why });
        }
        if !value.is_finite() {
            return Err(ParamError::NotFinite {
                name: d.name,
                value,
            });
        }
        let mut v = value.clamp(d.min, d.max);
        if d.kind != ParamKind::Real32 {
            v = v.round();
        }
        self.values[i] = v;
        Ok(v)
    }

    /// Names of all stream parameters (for tests and listings).
    pub fn stream_names(&self) -> &[&'static str] {
        &self.stream_names
    }

    /// Whether `value` was outside the declared range of parameter `index` (counted as
    /// out-of-range traffic when it arrives by PARAM_SET).
    pub fn out_of_range(&self, index: usize, value: f32) -> bool {
        self.defs
            .get(index)
            .is_some_and(|d| !(d.min..=d.max).contains(&value))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_ardusubs() {
        let t = ParamTable::new(1);
        assert_eq!(t.get(P::JsGainDefault), 0.5);
        assert_eq!(t.get(P::FsPilotTimeout), 3.0);
        assert_eq!(t.get(P::FsGcsTimeout), 5.0);
        assert_eq!(t.get(P::FsGcsEnable), 2.0);
        assert_eq!(t.get(P::SysidMygcs), 255.0);
        assert!(t.sysid_is_gcs(255) && !t.sysid_is_gcs(254));
        assert_eq!(t.get(P::SysidThismav), 1.0);
        assert_eq!(t.stream_hz(0, Stream::Position), 3.0);
        assert_eq!(t.stream_hz(0, Stream::Extra1), 10.0);
        assert_eq!(t.get_by_name("SR0_EXT_STAT"), Some(2.0));
    }

    #[test]
    fn typed_handles_match_names() {
        let t = ParamTable::new(2);
        for (i, d) in PARAMS.iter().enumerate() {
            assert_eq!(t.index_of(d.name), Some(i), "{}", d.name);
            assert!(d.min <= d.default && d.default <= d.max, "{}", d.name);
            assert!(
                d.name.len() <= 16,
                "{} longer than a MAVLink param id",
                d.name
            );
        }
        assert_eq!(t.len(), PARAMS.len() + 2 * Stream::ALL.len());
        let mut names: Vec<_> = (0..t.len()).map(|i| t.def(i).unwrap().name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), t.len(), "duplicate parameter names");
    }

    #[test]
    fn set_clamps_rounds_and_refuses_read_only() {
        let mut t = ParamTable::new(1);
        assert_eq!(t.set_by_name("FS_PILOT_TIMEOUT", 10.0).unwrap().1, 3.0);
        assert_eq!(t.set_by_name("FS_PILOT_TIMEOUT", 0.0).unwrap().1, 0.1);
        assert_eq!(t.set_by_name("JS_GAIN_STEPS", 3.6).unwrap().1, 4.0);
        assert!(t.out_of_range(t.index_of("JS_GAIN_STEPS").unwrap(), 11.0));
        assert_eq!(
            t.set_by_name("SIM_SPEEDUP", 5.0),
            Err(ParamError::ReadOnly("SIM_SPEEDUP"))
        );
        assert!(matches!(
            t.set_by_name("NO_SUCH", 1.0),
            Err(ParamError::Unknown(_))
        ));
        assert!(t.set_by_name("JS_GAIN_MAX", f32::NAN).is_err());
        assert_eq!(t.get(P::JsGainMax), 1.0);
        t.set_stream_hz(0, Stream::Position, 100.0);
        assert_eq!(t.stream_hz(0, Stream::Position), 50.0);
    }

    #[test]
    fn a_locked_parameter_refuses_writes_with_its_reason() {
        let mut t = ParamTable::new(1);
        assert_eq!(t.set_by_name("SIM_LOCKSTEP", 1.0).unwrap().1, 1.0);
        t.set_internal(P::SimLockstep, 0.0);
        t.lock(P::SimLockstep, "no --lockstep");
        let e = t.set_by_name("SIM_LOCKSTEP", 1.0).unwrap_err();
        assert_eq!(
            e,
            ParamError::Locked {
                name: "SIM_LOCKSTEP",
                why: "no --lockstep"
            }
        );
        assert_eq!(
            e.to_string(),
            "parameter SIM_LOCKSTEP is read only here: no --lockstep"
        );
        assert_eq!(t.get(P::SimLockstep), 0.0);
        assert_eq!(t.set_internal(P::SimLockstep, 1.0), 1.0, "code still may");
        assert_eq!(
            t.set_by_name("SIM_SPEEDUP", 2.0),
            Err(ParamError::ReadOnly("SIM_SPEEDUP"))
        );
    }
}
