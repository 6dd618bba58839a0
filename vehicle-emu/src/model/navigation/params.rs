//! The `[navigation]` section of the vehicle file: a preset and per-field overrides, resolved
//! into a [`NavigationModel`]; the presets' documented ranges ([`NavigationRanges`]) that a
//! robustness campaign samples from.
//!
//! # Sources
//! Every figure is sourced here or marked **assumed** (no primary source stored; see
//! `../shared/reference/navigation.md`).
//! - Water Linked DVL A50 (`waterlinked/docs`: `docs/dvl/overview.md`, `docs/dvl/range-mode.md`,
//!   `docs/dvl/dead-reckoning.md`): altitude 0.05–50 m, maximum velocity 3.75 m/s, the range-mode
//!   table (altitude band and update rate of modes 0–4, `auto` by default), yaw drift of its gyro
//!   0.1–0.3°/min. "Long-term accuracy" 1 % (Standard firmware) vs 0.1 % (Performance), read as an
//!   average velocity (scale) error (discuss.bluerobotics.com/t/dvl-a50-accuracy/14873). Half-power
//!   beam width 4.4° (`docs/dvl/dvl-a50.md`): the velocity model does not depend on it. The
//!   velocity noise of a single report is **assumed** (the datasheet is not stored).
//! - ArduPilot EKF3 (`libraries/AP_NavEKF3/AP_NavEKF3.cpp`, the defaults a Sub build takes):
//!   `EK3_ACC_P_NSE` 0.35 m/s², `EK3_VIS_VERR_MIN` 0.1 m/s and `EK3_VIS_VERR_MAX` 0.9 m/s (the
//!   body-frame odometry velocity error at full and at no confidence), `EK3_POSNE_M_NSE` 0.5 m
//!   (floor of a GPS fix's reported accuracy), `tiltDriftTimeMax_ms` 15 s (longest time without
//!   aiding), `deadReckonDeclare_ms` 1 s. The BlueOS DVL extension
//!   (`bluerobotics/BlueOS-Water-Linked-DVL:dvl-a50/dvl.py`) maps the DVL's figure of merit to a
//!   confidence `100·(1 − min(fom, 0.4)/0.4)` and leaves the yaw source at the compass.
//! - Underwater GPS G2 fixes: rate and accuracy are **assumed** (1 Hz, 0.5 m); Water Linked says
//!   only that the rate is "in general lower compared to the DVL".
//! - Compass bias, DVL mounting misalignment, how fast the EKF's compass fusion pulls the gyro's
//!   drift back, and the IMU's noise and residual bias: **assumed** (stated beside each value).

use rand::Rng;
use serde::{Deserialize, Serialize};

/// Which navigation the vehicle reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Preset {
    /// The truth, as the emulator reported it before it had a navigation model (the existing
    /// `odometry_*_noise_std` keys still add their white noise to LOCAL_POSITION_NED).
    #[default]
    #[serde(rename = "perfect")]
    Perfect,
    /// A Water Linked DVL A50 fused by an EKF3-like filter with the compass heading: dead
    /// reckoning, as a BlueROV2 with the BlueOS DVL extension's "dvl" parameters.
    #[serde(rename = "dvl-a50")]
    DvlA50,
    /// The same plus acoustic position fixes from an Underwater GPS (the extension's
    /// "dvl_gps" use: velocity from the DVL, position from GPS_INPUT).
    #[serde(rename = "dvl-a50+ugps")]
    DvlA50Ugps,
}

impl Preset {
    pub const ALL: [Preset; 3] = [Preset::Perfect, Preset::DvlA50, Preset::DvlA50Ugps];

    /// The name in the vehicle file.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Perfect => "perfect",
            Preset::DvlA50 => "dvl-a50",
            Preset::DvlA50Ugps => "dvl-a50+ugps",
        }
    }
}

impl std::fmt::Display for Preset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One range mode of the A50/A125: the altitude band where it holds bottom lock and its
/// velocity update rate (`waterlinked/docs:docs/dvl/range-mode.md`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeMode {
    pub lower_m: f64,
    /// `f64::INFINITY` for mode 4, whose upper bound is the model's maximum altitude.
    pub upper_m: f64,
    /// Update rate, Hz; the middle of the published span where it is a span (5–6 Hz: 5.5).
    pub rate_hz: f64,
}

/// The A50/A125 range modes 0–4. Water tracking (`wt`, velocity relative to the water 1.5–4.5 m
/// below at 2 Hz, "untested" for dead reckoning) is not modelled.
pub const A50_RANGE_MODES: [RangeMode; 5] = [
    RangeMode {
        lower_m: 0.05,
        upper_m: 0.6,
        rate_hz: 15.0,
    },
    RangeMode {
        lower_m: 0.3,
        upper_m: 3.0,
        rate_hz: 10.0,
    },
    RangeMode {
        lower_m: 1.5,
        upper_m: 14.0,
        rate_hz: 5.5,
    },
    RangeMode {
        lower_m: 7.7,
        upper_m: 36.0,
        rate_hz: 7.5,
    },
    RangeMode {
        lower_m: 15.0,
        upper_m: f64::INFINITY,
        rate_hz: 3.0,
    },
];

/// Water Linked's range specifier: `"auto"` (search the full area), `"=a"` (locked to mode a),
/// `"a<=b"` (modes a through b).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum RangeSpec {
    Auto,
    Modes { first: u8, last: u8 },
}

impl TryFrom<String> for RangeSpec {
    type Error = String;
    fn try_from(s: String) -> Result<Self, String> {
        s.parse()
    }
}

impl From<RangeSpec> for String {
    fn from(r: RangeSpec) -> String {
        r.to_string()
    }
}

impl std::fmt::Display for RangeSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            RangeSpec::Auto => f.write_str("auto"),
            RangeSpec::Modes { first, last } if first == last => write!(f, "={first}"),
            RangeSpec::Modes { first, last } => write!(f, "{first}<={last}"),
        }
    }
}

impl std::str::FromStr for RangeSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "range mode {s:?}: expected \"auto\", \"=a\" or \"a<=b\" with modes 0..4 \
                 (water tracking \"wt\" is not modelled)"
            )
        };
        let mode = |t: &str| -> Result<u8, String> {
            match t.trim().parse::<u8>() {
                Ok(m) if (m as usize) < A50_RANGE_MODES.len() => Ok(m),
                _ => Err(bad()),
            }
        };
        let t = s.trim();
        if t == "auto" {
            return Ok(RangeSpec::Auto);
        }
        if let Some(m) = t.strip_prefix('=') {
            let m = mode(m)?;
            return Ok(RangeSpec::Modes { first: m, last: m });
        }
        if let Some((a, b)) = t.split_once("<=") {
            let (first, last) = (mode(a)?, mode(b)?);
            if first <= last {
                return Ok(RangeSpec::Modes { first, last });
            }
        }
        Err(bad())
    }
}

impl RangeSpec {
    /// The range mode the DVL works in at `altitude_m`, and its rate: the shortest-range mode
    /// allowed by the specifier whose band holds the altitude (the published bands overlap and
    /// Water Linked does not document its switching rule: **assumed**). `None`: no bottom lock.
    pub fn select(self, altitude_m: f64, dvl: &DvlParams) -> Option<(u8, f64)> {
        if !(dvl.min_altitude_m..=dvl.max_altitude_m).contains(&altitude_m) {
            return None;
        }
        let (first, last) = match self {
            RangeSpec::Auto => (0, A50_RANGE_MODES.len() as u8 - 1),
            RangeSpec::Modes { first, last } => (first, last),
        };
        (first..=last).find_map(|m| {
            let r = &A50_RANGE_MODES[m as usize];
            (r.lower_m..=r.upper_m.min(dvl.max_altitude_m))
                .contains(&altitude_m)
                .then_some((m, r.rate_hz))
        })
    }
}

/// Defines a parameter struct and its overrides (every field optional, unknown keys refused)
/// from one field list, so that the two cannot drift apart.
macro_rules! overridable {
    (
        $(#[$meta:meta])*
        pub struct $name:ident / $over:ident {
            $( $(#[$fmeta:meta])* pub $field:ident : $ty:ty, )*
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct $name {
            $( $(#[$fmeta])* pub $field: $ty, )*
        }

        #[doc = concat!("Overrides of a preset's [`", stringify!($name), "`]: each key set replaces the preset's value.")]
        #[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $over {
            $(
                #[serde(skip_serializing_if = "Option::is_none")]
                pub $field: Option<$ty>,
            )*
        }

        impl $over {
            /// The keys set, in declaration order.
            pub fn keys(&self) -> Vec<&'static str> {
                let mut k = Vec::new();
                $( if self.$field.is_some() { k.push(stringify!($field)); } )*
                k
            }

            /// `base` with the keys set here replaced.
            pub fn apply(&self, mut base: $name) -> $name {
                $( if let Some(v) = self.$field { base.$field = v; } )*
                base
            }
        }
    };
}

overridable! {
    /// The Doppler velocity log (`[navigation.dvl]`).
    pub struct DvlParams / DvlOverrides {
        /// Lowest altitude with bottom lock, m. A50: 0.05.
        pub min_altitude_m: f64,
        /// Highest altitude with bottom lock, m ("under ideal conditions"). A50: 50; A125: 125.
        pub max_altitude_m: f64,
        /// Fastest velocity measured, m/s; faster gives no valid report. A50: 3.75 (the current
        /// table; the older key-spec list said 2).
        pub max_velocity_mps: f64,
        /// Range specifier, as the DVL's configuration takes it: "auto" (default), "=a", "a<=b".
        pub range_mode: RangeSpec,
        /// White noise of one velocity report, m/s per axis (also the figure of merit the DVL
        /// reports, which sets the EKF's confidence). 0.01: **assumed** (datasheet not stored).
        pub velocity_noise_std_mps: f64,
        /// Scale-factor error: the DVL reports (1 + e)·v. The A50's "long-term accuracy" is 1 %
        /// (Standard firmware; 0.1 % Performance): 0.01, the documented figure.
        pub scale_factor_error: f64,
        /// Mounting yaw of the DVL relative to the hull that the integration does not know, deg
        /// (positive clockwise seen from above). 0.5: **assumed** (a bracket fitted by hand; the
        /// BlueOS extension knows only "down" and "forward").
        pub misalignment_deg: f64,
    }
}

overridable! {
    /// The heading the EKF uses (`[navigation.heading]`): compass bias plus the gyro's drift,
    /// pulled back by the compass fusion. Heading error e = bias + d with
    /// ḋ = drift − d/τ (τ = `compass_time_constant_s`; 0 = no compass, the drift integrates).
    pub struct HeadingParams / HeadingOverrides {
        /// Heading bias of the calibrated compass, deg. 1.0: **assumed** (thrusters, battery
        /// currents and the frame's steel near the Navigator).
        pub bias_deg: f64,
        /// Gyro yaw drift, deg/min (signed). Water Linked: 0.1–0.3 after gyro calibration; 0.2.
        pub drift_deg_per_min: f64,
        /// Time constant with which the EKF's compass fusion removes the gyro drift, s; 0 = no
        /// compass (the DVL's own dead reckoning). 60: **assumed** (EKF3 learns its gyro bias in
        /// about a minute).
        pub compass_time_constant_s: f64,
    }
}

overridable! {
    /// The accelerometers the filter predicts with (`[navigation.imu]`).
    pub struct ImuParams / ImuOverrides {
        /// White noise density of each horizontal accelerometer, m/s²/√Hz. 0.001 ≈ 100 µg/√Hz:
        /// **assumed** (an ICM-20602-class MEMS part).
        pub accel_noise_mps2_per_rthz: f64,
        /// Residual accelerometer bias after the EKF's bias estimation, m/s², body x and y.
        /// [0.01, 0.0] ≈ 1 mg: **assumed**. It matters only while the DVL has no bottom lock.
        pub accel_bias_mps2: [f64; 2],
    }
}

overridable! {
    /// Acoustic position fixes from an Underwater GPS (`[navigation.fixes]`).
    pub struct FixParams / FixOverrides {
        /// Whether fixes arrive at all (true in `dvl-a50+ugps`).
        pub enabled: bool,
        /// Fix rate, Hz. 1: **assumed** (the G2 datasheet is not stored).
        pub rate_hz: f64,
        /// White noise of a fix, m per horizontal axis (also the accuracy it reports to the
        /// EKF). 0.5: **assumed**.
        pub noise_std_m: f64,
    }
}

overridable! {
    /// The estimator (`[navigation.filter]`): EKF3's parameters with their defaults.
    pub struct FilterParams / FilterOverrides {
        /// Accelerometer process noise, m/s² per 12 ms prediction (EK3_ACC_P_NSE, 0.35).
        pub accel_process_noise_mps2: f64,
        /// DVL velocity error assumed at full confidence, m/s (EK3_VIS_VERR_MIN, 0.1).
        pub dvl_velocity_error_min_mps: f64,
        /// DVL velocity error assumed at no confidence, m/s (EK3_VIS_VERR_MAX, 0.9).
        pub dvl_velocity_error_max_mps: f64,
        /// Floor of a fix's accuracy, m (EK3_POSNE_M_NSE, 0.5; the BlueOS extension's "dvl_gps"
        /// parameters raise it to 100 to trust the fixes very little).
        pub fix_noise_floor_m: f64,
        /// Time without any aiding after which the filter stops dead reckoning and holds its
        /// position, s (EKF3's tiltDriftTimeMax_ms, 15 s).
        pub aiding_timeout_s: f64,
        /// Initial position and velocity uncertainty, m and m/s (EKF3 initialises its covariance
        /// from EK3_POSNE_M_NSE 0.5 m and EK3_VELNE_M_NSE 0.5 m/s).
        pub initial_position_std_m: f64,
        pub initial_velocity_std_mps: f64,
        /// Time constant of the output complementary filter, s (EK3_TAU_OUTPUT, 25 cs; EKF3
        /// constrains it to 0.1–0.5 s). What LOCAL_POSITION_NED reports is EKF3's output
        /// predictor, which integrates the IMU and is pulled towards the filter's state by a PI
        /// feedback with this time constant, so a fix's correction is spread over it rather
        /// than stepped (`NavEKF3_core::calcOutputStates`).
        pub output_time_constant_s: f64,
        /// Innovation gate of a position fix, standard deviations (EK3_POS_I_GATE, 500 = 5σ):
        /// a fix whose innovation exceeds it is not fused (`FuseVelPosNED`'s `posTestRatio`).
        pub position_innovation_gate_sd: f64,
    }
}

/// The sensors and filter of an estimated navigation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EstimatedModel {
    pub dvl: DvlParams,
    pub heading: HeadingParams,
    pub imu: ImuParams,
    pub fixes: FixParams,
    pub filter: FilterParams,
}

/// What the navigation reports: the truth, or an estimate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum NavigationModel {
    Perfect,
    Estimated(EstimatedModel),
}

impl DvlParams {
    /// Water Linked DVL A50, Standard firmware.
    pub const A50: DvlParams = DvlParams {
        min_altitude_m: 0.05,
        max_altitude_m: 50.0,
        max_velocity_mps: 3.75,
        range_mode: RangeSpec::Auto,
        velocity_noise_std_mps: 0.01,
        scale_factor_error: 0.01,
        misalignment_deg: 0.5,
    };
}

impl HeadingParams {
    pub const COMPASS: HeadingParams = HeadingParams {
        bias_deg: 1.0,
        drift_deg_per_min: 0.2,
        compass_time_constant_s: 60.0,
    };
}

impl ImuParams {
    pub const MEMS: ImuParams = ImuParams {
        accel_noise_mps2_per_rthz: 0.001,
        accel_bias_mps2: [0.01, 0.0],
    };
}

impl FixParams {
    pub const UGPS: FixParams = FixParams {
        enabled: true,
        rate_hz: 1.0,
        noise_std_m: 0.5,
    };
}

impl FilterParams {
    pub const EKF3: FilterParams = FilterParams {
        accel_process_noise_mps2: 0.35,
        dvl_velocity_error_min_mps: 0.1,
        dvl_velocity_error_max_mps: 0.9,
        fix_noise_floor_m: 0.5,
        aiding_timeout_s: 15.0,
        initial_position_std_m: 0.5,
        initial_velocity_std_mps: 0.5,
        output_time_constant_s: 0.25,
        position_innovation_gate_sd: 5.0,
    };
}

impl FilterParams {
    /// The velocity error the filter assumes for a DVL report whose figure of merit is
    /// `fom_mps`: the BlueOS extension's confidence `100·(1 − min(fom, 0.4)/0.4)` interpolated
    /// between EK3_VIS_VERR_MIN (full confidence) and EK3_VIS_VERR_MAX (none), as EKF3 does.
    pub fn dvl_velocity_error_mps(&self, fom_mps: f64) -> f64 {
        const FOM_MAX_MPS: f64 = 0.4;
        let confidence = 1.0 - fom_mps.clamp(0.0, FOM_MAX_MPS) / FOM_MAX_MPS;
        self.dvl_velocity_error_min_mps
            + (self.dvl_velocity_error_max_mps - self.dvl_velocity_error_min_mps)
                * (1.0 - confidence)
    }
}

impl EstimatedModel {
    /// The preset's values, before overrides (`None` for `perfect`).
    pub fn preset(preset: Preset) -> Option<EstimatedModel> {
        let fixes = match preset {
            Preset::Perfect => return None,
            Preset::DvlA50 => FixParams {
                enabled: false,
                ..FixParams::UGPS
            },
            Preset::DvlA50Ugps => FixParams::UGPS,
        };
        Some(EstimatedModel {
            dvl: DvlParams::A50,
            heading: HeadingParams::COMPASS,
            imu: ImuParams::MEMS,
            fixes,
            filter: FilterParams::EKF3,
        })
    }

    /// Checks physical sense; returns the offending key (below `navigation.`) and why.
    pub fn validate(&self) -> Result<(), (String, String)> {
        fn check(
            ok: bool,
            key: &str,
            what: &str,
            v: impl std::fmt::Debug,
        ) -> Result<(), (String, String)> {
            if ok {
                Ok(())
            } else {
                Err((
                    format!("navigation.{key}"),
                    format!("must be {what}, got {v:?}"),
                ))
            }
        }
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let nonneg = |v: f64| v.is_finite() && v >= 0.0;
        let d = &self.dvl;
        check(
            nonneg(d.min_altitude_m),
            "dvl.min_altitude_m",
            "≥ 0",
            d.min_altitude_m,
        )?;
        check(
            d.max_altitude_m.is_finite() && d.max_altitude_m > d.min_altitude_m,
            "dvl.max_altitude_m",
            "above dvl.min_altitude_m",
            d.max_altitude_m,
        )?;
        check(
            pos(d.max_velocity_mps),
            "dvl.max_velocity_mps",
            "> 0",
            d.max_velocity_mps,
        )?;
        check(
            nonneg(d.velocity_noise_std_mps),
            "dvl.velocity_noise_std_mps",
            "≥ 0",
            d.velocity_noise_std_mps,
        )?;
        check(
            d.scale_factor_error.is_finite() && d.scale_factor_error.abs() < 0.5,
            "dvl.scale_factor_error",
            "a fraction within ±0.5",
            d.scale_factor_error,
        )?;
        check(
            d.misalignment_deg.is_finite() && d.misalignment_deg.abs() <= 45.0,
            "dvl.misalignment_deg",
            "within ±45°",
            d.misalignment_deg,
        )?;
        let h = &self.heading;
        check(
            h.bias_deg.is_finite() && h.bias_deg.abs() <= 180.0,
            "heading.bias_deg",
            "within ±180°",
            h.bias_deg,
        )?;
        check(
            h.drift_deg_per_min.is_finite(),
            "heading.drift_deg_per_min",
            "finite",
            h.drift_deg_per_min,
        )?;
        check(
            nonneg(h.compass_time_constant_s),
            "heading.compass_time_constant_s",
            "≥ 0 (0 = no compass)",
            h.compass_time_constant_s,
        )?;
        let i = &self.imu;
        check(
            nonneg(i.accel_noise_mps2_per_rthz),
            "imu.accel_noise_mps2_per_rthz",
            "≥ 0",
            i.accel_noise_mps2_per_rthz,
        )?;
        check(
            i.accel_bias_mps2
                .iter()
                .all(|b| b.is_finite() && b.abs() < 1.0),
            "imu.accel_bias_mps2",
            "finite and within ±1 m/s²",
            i.accel_bias_mps2,
        )?;
        let x = &self.fixes;
        check(
            pos(x.rate_hz) && x.rate_hz <= 100.0,
            "fixes.rate_hz",
            "in (0, 100] Hz",
            x.rate_hz,
        )?;
        check(
            nonneg(x.noise_std_m),
            "fixes.noise_std_m",
            "≥ 0",
            x.noise_std_m,
        )?;
        let f = &self.filter;
        check(
            pos(f.accel_process_noise_mps2),
            "filter.accel_process_noise_mps2",
            "> 0",
            f.accel_process_noise_mps2,
        )?;
        check(
            pos(f.dvl_velocity_error_min_mps),
            "filter.dvl_velocity_error_min_mps",
            "> 0",
            f.dvl_velocity_error_min_mps,
        )?;
        check(
            f.dvl_velocity_error_max_mps.is_finite()
                && f.dvl_velocity_error_max_mps >= f.dvl_velocity_error_min_mps,
            "filter.dvl_velocity_error_max_mps",
            "≥ filter.dvl_velocity_error_min_mps",
            f.dvl_velocity_error_max_mps,
        )?;
        check(
            pos(f.fix_noise_floor_m),
            "filter.fix_noise_floor_m",
            "> 0",
            f.fix_noise_floor_m,
        )?;
        check(
            pos(f.aiding_timeout_s),
            "filter.aiding_timeout_s",
            "> 0",
            f.aiding_timeout_s,
        )?;
        check(
            pos(f.initial_position_std_m),
            "filter.initial_position_std_m",
            "> 0",
            f.initial_position_std_m,
        )?;
        check(
            pos(f.initial_velocity_std_mps),
            "filter.initial_velocity_std_mps",
            "> 0",
            f.initial_velocity_std_mps,
        )?;
        check(
            (0.1..=0.5).contains(&f.output_time_constant_s),
            "filter.output_time_constant_s",
            "in 0.1–0.5 s (EK3_TAU_OUTPUT's range)",
            f.output_time_constant_s,
        )?;
        check(
            f.position_innovation_gate_sd.is_finite() && f.position_innovation_gate_sd >= 1.0,
            "filter.position_innovation_gate_sd",
            "≥ 1 (EKF3 floors EK3_POS_I_GATE at 100)",
            f.position_innovation_gate_sd,
        )?;
        Ok(())
    }
}

/// The `[navigation]` section: a preset and overrides of its fields in sub-tables
/// (`[navigation.dvl]`, `.heading`, `.imu`, `.fixes`, `.filter`). Its random streams are seeded
/// by `environment.seed`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NavigationSection {
    /// "perfect" (default: the truth, as before), "dvl-a50" or "dvl-a50+ugps".
    pub preset: Preset,
    pub dvl: DvlOverrides,
    pub heading: HeadingOverrides,
    pub imu: ImuOverrides,
    pub fixes: FixOverrides,
    pub filter: FilterOverrides,
    /// Stream the truth as ArduPilot SITL does (SIMSTATE in EXTRA1, SIM_STATE on request).
    /// Absent: true. false: neither is sent, as SITL with `set_stop_MAVLink_sim_state` (and as
    /// a real vehicle): clients then have the estimate only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stream_truth: Option<bool>,
}

impl NavigationSection {
    /// Whether SIMSTATE and SIM_STATE are sent (`stream_truth`, default true).
    pub fn streams_truth(&self) -> bool {
        self.stream_truth.unwrap_or(true)
    }
}

impl NavigationSection {
    /// The model this section describes. Errors name the key (`navigation.dvl.…`) and why: an
    /// out-of-range value, or an override given with `perfect`, which has nothing to override.
    pub fn resolve(&self) -> Result<NavigationModel, (String, String)> {
        let Some(base) = EstimatedModel::preset(self.preset) else {
            let overridden: Vec<String> = [
                ("dvl", self.dvl.keys()),
                ("heading", self.heading.keys()),
                ("imu", self.imu.keys()),
                ("fixes", self.fixes.keys()),
                ("filter", self.filter.keys()),
            ]
            .into_iter()
            .flat_map(|(t, ks)| ks.into_iter().map(move |k| format!("navigation.{t}.{k}")))
            .collect();
            return match overridden.first() {
                None => Ok(NavigationModel::Perfect),
                Some(key) => Err((
                    key.clone(),
                    "has no effect with preset \"perfect\" (the truth has no sensors): choose \
                     preset \"dvl-a50\" or \"dvl-a50+ugps\""
                        .to_owned(),
                )),
            };
        };
        let m = EstimatedModel {
            dvl: self.dvl.apply(base.dvl),
            heading: self.heading.apply(base.heading),
            imu: self.imu.apply(base.imu),
            fixes: self.fixes.apply(base.fixes),
            filter: self.filter.apply(base.filter),
        };
        m.validate()?;
        Ok(NavigationModel::Estimated(m))
    }
}

/// A documented range of one error: its magnitude lies in `lo..=hi`; `signed` errors take
/// either sign.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Span {
    pub lo: f64,
    pub hi: f64,
    pub signed: bool,
}

impl Span {
    const fn signed(lo: f64, hi: f64) -> Span {
        Span {
            lo,
            hi,
            signed: true,
        }
    }
    const fn magnitude(lo: f64, hi: f64) -> Span {
        Span {
            lo,
            hi,
            signed: false,
        }
    }

    /// One draw: magnitude uniform in `lo..=hi`, sign uniform when signed.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> f64 {
        let m = if self.hi > self.lo {
            rng.gen_range(self.lo..=self.hi)
        } else {
            self.lo
        };
        if self.signed && rng.gen_bool(0.5) {
            -m
        } else {
            m
        }
    }

    pub fn contains(&self, v: f64) -> bool {
        let m = if self.signed { v.abs() } else { v };
        (self.lo..=self.hi).contains(&m)
    }
}

/// The ranges a preset's errors are documented to lie in (sources as for the preset values;
/// the assumed ones are marked there). A robustness campaign samples a vehicle's navigation
/// from them: [`NavigationRanges::sample`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct NavigationRanges {
    /// DVL noise, m/s: 0.002–0.02, **assumed** about the 0.01 m/s preset value.
    pub dvl_velocity_noise_std_mps: Span,
    /// DVL scale-factor error: ±(0–1 %), the Standard firmware's long-term accuracy.
    pub dvl_scale_factor_error: Span,
    /// DVL mounting yaw, deg: ±(0–1), **assumed**.
    pub dvl_misalignment_deg: Span,
    /// Compass bias, deg: ±(0–2), **assumed**.
    pub heading_bias_deg: Span,
    /// Gyro drift, deg/min: ±(0.1–0.3), Water Linked's figure.
    pub heading_drift_deg_per_min: Span,
    /// Fix noise, m: 0.2–1.0 (**assumed**), with fixes.
    pub fix_noise_std_m: Option<Span>,
    /// Fix rate, Hz: 0.5–2 (**assumed**), with fixes.
    pub fix_rate_hz: Option<Span>,
}

impl NavigationRanges {
    /// The ranges of a preset; `perfect` has none.
    pub fn of(preset: Preset) -> Option<NavigationRanges> {
        let fixes = match preset {
            Preset::Perfect => return None,
            Preset::DvlA50 => false,
            Preset::DvlA50Ugps => true,
        };
        Some(NavigationRanges {
            dvl_velocity_noise_std_mps: Span::magnitude(0.002, 0.02),
            dvl_scale_factor_error: Span::signed(0.0, 0.01),
            dvl_misalignment_deg: Span::signed(0.0, 1.0),
            heading_bias_deg: Span::signed(0.0, 2.0),
            heading_drift_deg_per_min: Span::signed(0.1, 0.3),
            fix_noise_std_m: fixes.then_some(Span::magnitude(0.2, 1.0)),
            fix_rate_hz: fixes.then_some(Span::magnitude(0.5, 2.0)),
        })
    }

    /// `base` with each ranged error drawn from its range (the rest, e.g. the filter's
    /// parameters and the DVL's limits, kept).
    pub fn sample<R: Rng + ?Sized>(&self, base: &EstimatedModel, rng: &mut R) -> EstimatedModel {
        let mut m = *base;
        m.dvl.velocity_noise_std_mps = self.dvl_velocity_noise_std_mps.sample(rng);
        m.dvl.scale_factor_error = self.dvl_scale_factor_error.sample(rng);
        m.dvl.misalignment_deg = self.dvl_misalignment_deg.sample(rng);
        m.heading.bias_deg = self.heading_bias_deg.sample(rng);
        m.heading.drift_deg_per_min = self.heading_drift_deg_per_min.sample(rng);
        if let Some(s) = self.fix_noise_std_m {
            m.fixes.noise_std_m = s.sample(rng);
        }
        if let Some(s) = self.fix_rate_hz {
            m.fixes.rate_hz = s.sample(rng);
        }
        m
    }

    /// Whether every ranged error of `m` lies in its range.
    pub fn contains(&self, m: &EstimatedModel) -> bool {
        self.dvl_velocity_noise_std_mps
            .contains(m.dvl.velocity_noise_std_mps)
            && self
                .dvl_scale_factor_error
                .contains(m.dvl.scale_factor_error)
            && self.dvl_misalignment_deg.contains(m.dvl.misalignment_deg)
            && self.heading_bias_deg.contains(m.heading.bias_deg)
            && self
                .heading_drift_deg_per_min
                .contains(m.heading.drift_deg_per_min)
            && self
                .fix_noise_std_m
                .is_none_or(|s| s.contains(m.fixes.noise_std_m))
            && self.fix_rate_hz.is_none_or(|s| s.contains(m.fixes.rate_hz))
    }
}
