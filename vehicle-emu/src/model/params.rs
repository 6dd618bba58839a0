//! Vehicle parameters: rigid body, hydrodynamics, thruster geometry, T200 curve, mixer,
//! environment and integrator, one serde struct per TOML section of
//! `params/vehicle/bluerov2.toml`. `Default` holds the same values as that file (a test
//! keeps them in step); the file carries the sources and the reasoning as comments.
//!
//! Frames: body FRD (x forward, y right, z down) with its origin at the centre of gravity
//! unless `r_g_m` says otherwise; earth NED.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::model::battery::BatteryParams;
use crate::model::environment::EnvironmentParams;
use crate::model::mixer::MixerParams;
use crate::model::navigation::params::NavigationSection;
use crate::model::sonar::params::{EchosounderParams, ScanningSonarParams};
use crate::model::thrusters::T200Params;

/// The fastest water current the model accepts, m/s: ten knots, far beyond what any ROV
/// can work in, and where the explicit 400 Hz integration of the quadratic damping still
/// holds.
pub const MAX_CURRENT_MPS: f64 = 5.0;

/// All parameters of the emulated vehicle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    pub rigid_body: RigidBodyParams,
    pub hydrodynamics: HydrodynamicParams,
    /// The six thrusters in SERVO order (motor 1..6 of the mixer table).
    pub thrusters: [ThrusterGeometry; 6],
    pub t200: T200Params,
    /// The battery behind the thrusters (optional): absent, they run at the voltage of the
    /// `[t200]` table, as before; present, its voltage sags under their current and scales
    /// their thrust (`model::battery`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub battery: Option<BatteryParams>,
    pub mixer: MixerParams,
    pub environment: EnvironmentParams,
    pub integrator: IntegratorParams,
    /// The Ping360-like scanning sonar (OBSTACLE_DISTANCE).
    pub scanning_sonar: ScanningSonarParams,
    /// The Ping-like echosounder (DISTANCE_SENSOR).
    pub echosounder: EchosounderParams,
    /// What the vehicle reports of its position: the truth (`perfect`, default) or an
    /// estimate from a DVL, the compass and optional acoustic fixes.
    pub navigation: NavigationSection,
}

/// Mass, inertia and hydrostatics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigidBodyParams {
    /// Mass in air, kg. Standard BlueROV2 with battery and default ballast: 11–12 kg
    /// (Blue Robotics); 11.5.
    pub mass_kg: f64,
    /// Principal moments of inertia about the body axes through the CG, kg·m²
    /// (products of inertia neglected: the frame is symmetric).
    pub inertia_kg_m2: [f64; 3],
    /// Centre of gravity in the body frame, m (FRD).
    pub r_g_m: [f64; 3],
    /// Centre of buoyancy in the body frame, m (FRD; negative z = above the CG).
    pub r_b_m: [f64; 3],
    /// Displaced volume when fully submerged, m³; buoyancy = ρ·g·V.
    pub displaced_volume_m3: f64,
    /// Water density, kg/m³ (1000 fresh, ≈1025 sea water).
    pub water_density_kg_m3: f64,
    /// Gravitational acceleration, m/s².
    pub gravity_mps2: f64,
    /// Hull height, m: buoyancy fades out over this band as the centre of buoyancy crosses
    /// the surface (half above, half below).
    pub height_m: f64,
    /// Frame length (along x), m: with `width_m` the footprint the contact with a world's
    /// obstacles uses (`model::world::Hull`). Blue Robotics: 0.457 m.
    pub length_m: f64,
    /// Frame width (along y), m. Blue Robotics: 0.338 m (standard frame).
    pub width_m: f64,
}

/// Hydrodynamic coefficients, in DOF order surge, sway, heave, roll, pitch, yaw.
/// Magnitudes (Fossen's X_u̇ etc. carry a minus sign; here all entries are ≥ 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HydrodynamicParams {
    /// Added mass |X_u̇ Y_v̇ Z_ẇ| kg, |K_ṗ M_q̇ N_ṙ| kg·m².
    pub added_mass: [f64; 6],
    /// Linear damping |X_u Y_v Z_w| N·s/m, |K_p M_q N_r| N·m·s/rad.
    pub linear_damping: [f64; 6],
    /// Quadratic damping |X_u|u| …| N·s²/m², |K_p|p| …| N·m·s²/rad².
    pub quadratic_damping: [f64; 6],
    /// Share of the potential-flow Munk moments (the v_r × M_A v_r part of the added-mass
    /// Coriolis moment, e.g. (Z_ẇ − X_u̇)·u·w in pitch) that acts, 0..1. Potential flow (1)
    /// overestimates them for a bluff, open frame whose wake is separated; at 1 the
    /// published coefficients make the vehicle pitch over above about 0.9 m/s, which a
    /// BlueROV2 does not do (SITL: level within 0.2°). 0.25 keeps it stable to 1.8 m/s.
    pub munk_moment_factor: f64,
}

/// Where one thruster sits and which way its positive (1500–1900 µs) thrust pushes, and
/// how this one unit differs from the `[t200]` table (each override optional: absent, the
/// table's value).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrusterGeometry {
    /// Point of application in the body frame, m (FRD, relative to the body origin).
    pub position_m: [f64; 3],
    /// Direction of the force for positive thrust, body frame (normalised on use).
    pub direction: [f64; 3],
    /// Factor on this thruster's thrust, both ways, in [0, 2]: a worn or fouled propeller, a
    /// damaged blade, a weaker motor. Absent: 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gain: Option<f64>,
    /// This ESC's dead band half-width, µs (over `t200.dead_band_us`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dead_band_us: Option<f64>,
    /// This thruster's linear share of the curve, 0..1 (over `t200.linear_fraction`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub linear_fraction: Option<f64>,
    /// This thruster's lag, s, > 0 (over `t200.time_constant_s`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_constant_s: Option<f64>,
}

impl ThrusterGeometry {
    /// A thruster of the table at `position_m`, pushing along `direction`.
    pub const fn new(position_m: [f64; 3], direction: [f64; 3]) -> Self {
        ThrusterGeometry {
            position_m,
            direction,
            gain: None,
            dead_band_us: None,
            linear_fraction: None,
            time_constant_s: None,
        }
    }

    /// The table this thruster follows: `table` with its overrides.
    pub fn t200(&self, table: &T200Params) -> T200Params {
        T200Params {
            dead_band_us: self.dead_band_us.unwrap_or(table.dead_band_us),
            linear_fraction: self.linear_fraction.unwrap_or(table.linear_fraction),
            time_constant_s: self.time_constant_s.unwrap_or(table.time_constant_s),
            ..*table
        }
    }

    /// Its factor on the table's thrust (1 without a `gain`).
    pub fn gain(&self) -> f64 {
        self.gain.unwrap_or(1.0)
    }

    /// Whether it differs from the table at all.
    pub fn has_overrides(&self) -> bool {
        self.gain.is_some()
            || self.dead_band_us.is_some()
            || self.linear_fraction.is_some()
            || self.time_constant_s.is_some()
    }
}

/// Fixed-step integrator settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IntegratorParams {
    /// Physics rate, Hz (RK4 step = 1/rate). 400 Hz as ArduSub's main loop.
    pub rate_hz: f64,
}

impl Default for IntegratorParams {
    fn default() -> Self {
        Self { rate_hz: 400.0 }
    }
}

impl Default for RigidBodyParams {
    fn default() -> Self {
        Self {
            mass_kg: 11.5,
            inertia_kg_m2: [0.10, 0.20, 0.19],
            r_g_m: [0.0, 0.0, 0.0],
            r_b_m: [0.0, 0.0, -0.049],
            displaced_volume_m3: 0.011622,
            water_density_kg_m3: 1000.0,
            gravity_mps2: 9.81,
            height_m: 0.254,
            length_m: 0.457,
            width_m: 0.338,
        }
    }
}

impl Default for HydrodynamicParams {
    fn default() -> Self {
        Self {
            added_mass: [6.36, 7.12, 18.69, 0.072, 0.115, 0.113],
            linear_damping: [5.07, 6.2, 12.2, 0.8, 0.8, 0.8],
            quadratic_damping: [52.2, 80.3, 70.3, 1.19, 0.47, 1.5],
            munk_moment_factor: 0.25,
        }
    }
}

const S: f64 = std::f64::consts::FRAC_1_SQRT_2;

/// Standard BlueROV2 vectored frame: horizontals at ±45° (directions from the mixer's
/// forward/lateral factors), verticals pushing down for positive thrust.
pub const BLUEROV2_THRUSTERS: [ThrusterGeometry; 6] = [
    ThrusterGeometry::new([0.156, 0.111, 0.0], [-S, S, 0.0]),
    ThrusterGeometry::new([0.156, -0.111, 0.0], [-S, -S, 0.0]),
    ThrusterGeometry::new([-0.156, 0.111, 0.0], [S, S, 0.0]),
    ThrusterGeometry::new([-0.156, -0.111, 0.0], [S, -S, 0.0]),
    ThrusterGeometry::new([0.0, 0.109, -0.066], [0.0, 0.0, 1.0]),
    ThrusterGeometry::new([0.0, -0.109, -0.066], [0.0, 0.0, 1.0]),
];

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            rigid_body: RigidBodyParams::default(),
            hydrodynamics: HydrodynamicParams::default(),
            thrusters: BLUEROV2_THRUSTERS,
            t200: T200Params::default(),
            battery: None,
            mixer: MixerParams::default(),
            environment: EnvironmentParams::default(),
            integrator: IntegratorParams::default(),
            scanning_sonar: ScanningSonarParams::default(),
            echosounder: EchosounderParams::default(),
            navigation: NavigationSection::default(),
        }
    }
}

/// Why a parameter file was rejected; always names the file, and the key where known.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    #[error("cannot read vehicle parameters {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("invalid vehicle parameters {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("invalid vehicle parameters {path}: `{key}` {reason}")]
    Invalid {
        path: PathBuf,
        key: String,
        reason: String,
    },
}

/// Reads and validates a vehicle parameter file (TOML). Missing sections and keys take the
/// defaults; unknown keys are errors.
pub fn load(path: impl AsRef<Path>) -> Result<VehicleParams, ParamsError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| ParamsError::Io {
        path: path.to_owned(),
        source,
    })?;
    from_toml_str(&text, path)
}

/// Parses and validates TOML text; `origin` names it in errors.
pub fn from_toml_str(text: &str, origin: impl AsRef<Path>) -> Result<VehicleParams, ParamsError> {
    let path = origin.as_ref();
    let p: VehicleParams = toml::from_str(text).map_err(|e| ParamsError::Parse {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    p.validate().map_err(|(key, reason)| ParamsError::Invalid {
        path: path.to_owned(),
        key,
        reason,
    })?;
    Ok(p)
}

impl VehicleParams {
    /// Checks physical sense; returns the offending key and why.
    pub fn validate(&self) -> Result<(), (String, String)> {
        fn positive(key: &str, v: f64) -> Result<(), (String, String)> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((
                    key.to_owned(),
                    format!("must be a positive number, got {v}"),
                ))
            }
        }
        fn non_negative(key: &str, v: f64) -> Result<(), (String, String)> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err((key.to_owned(), format!("must be ≥ 0, got {v}")))
            }
        }
        fn finite(key: &str, v: &[f64]) -> Result<(), (String, String)> {
            if v.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err((key.to_owned(), format!("must be finite, got {v:?}")))
            }
        }
        let rb = &self.rigid_body;
        positive("rigid_body.mass_kg", rb.mass_kg)?;
        for (i, &v) in rb.inertia_kg_m2.iter().enumerate() {
            positive(&format!("rigid_body.inertia_kg_m2[{i}]"), v)?;
        }
        finite("rigid_body.r_g_m", &rb.r_g_m)?;
        finite("rigid_body.r_b_m", &rb.r_b_m)?;
        non_negative("rigid_body.displaced_volume_m3", rb.displaced_volume_m3)?;
        positive("rigid_body.water_density_kg_m3", rb.water_density_kg_m3)?;
        positive("rigid_body.gravity_mps2", rb.gravity_mps2)?;
        positive("rigid_body.height_m", rb.height_m)?;
        positive("rigid_body.length_m", rb.length_m)?;
        positive("rigid_body.width_m", rb.width_m)?;
        let h = &self.hydrodynamics;
        for (name, arr) in [
            ("added_mass", &h.added_mass),
            ("linear_damping", &h.linear_damping),
            ("quadratic_damping", &h.quadratic_damping),
        ] {
            for (i, &v) in arr.iter().enumerate() {
                non_negative(&format!("hydrodynamics.{name}[{i}]"), v)?;
            }
        }
        if !(0.0..=1.0).contains(&h.munk_moment_factor) {
            return Err((
                "hydrodynamics.munk_moment_factor".to_owned(),
                format!("must be in 0..1, got {}", h.munk_moment_factor),
            ));
        }
        for (i, t) in self.thrusters.iter().enumerate() {
            finite(&format!("thrusters[{i}].position_m"), &t.position_m)?;
            finite(&format!("thrusters[{i}].direction"), &t.direction)?;
            if let Some(g) = t.gain
                && !(g.is_finite() && (0.0..=2.0).contains(&g))
            {
                return Err((
                    format!("thrusters[{i}].gain"),
                    format!("must be in [0, 2], got {g}"),
                ));
            }
            if let Some(v) = t.dead_band_us {
                non_negative(&format!("thrusters[{i}].dead_band_us"), v)?;
            }
            if let Some(v) = t.time_constant_s {
                positive(&format!("thrusters[{i}].time_constant_s"), v)?;
            }
            if let Some(a) = t.linear_fraction
                && !(0.0..=1.0).contains(&a)
            {
                return Err((
                    format!("thrusters[{i}].linear_fraction"),
                    format!("must be in 0..1, got {a}"),
                ));
            }
            let n = t.direction.iter().map(|x| x * x).sum::<f64>().sqrt();
            if n < 1e-9 {
                return Err((
                    format!("thrusters[{i}].direction"),
                    "must be a non-zero vector".to_owned(),
                ));
            }
        }
        let t = &self.t200;
        positive("t200.time_constant_s", t.time_constant_s)?;
        non_negative("t200.dead_band_us", t.dead_band_us)?;
        non_negative("t200.max_forward_thrust_n", t.max_forward_thrust_n)?;
        non_negative("t200.max_reverse_thrust_n", t.max_reverse_thrust_n)?;
        if !(t.pwm_min_us < t.neutral_us && t.neutral_us < t.pwm_max_us) {
            return Err((
                "t200.neutral_us".to_owned(),
                format!(
                    "must lie strictly between pwm_min_us and pwm_max_us ({} < {} < {})",
                    t.pwm_min_us, t.neutral_us, t.pwm_max_us
                ),
            ));
        }
        if !(0.0..=1.0).contains(&t.linear_fraction) {
            return Err((
                "t200.linear_fraction".to_owned(),
                format!("must be in 0..1, got {}", t.linear_fraction),
            ));
        }
        if let Some(b) = &self.battery {
            b.validate()?;
        }
        for (i, m) in self.mixer.motors.iter().enumerate() {
            finite(
                &format!("mixer.motors[{i}]"),
                &[m.roll, m.pitch, m.yaw, m.throttle, m.forward, m.lateral],
            )?;
            if m.direction != 1.0 && m.direction != -1.0 {
                return Err((
                    format!("mixer.motors[{i}].direction"),
                    format!("must be 1 or -1, got {}", m.direction),
                ));
            }
        }
        non_negative("mixer.fv_coupling_k", self.mixer.fv_coupling_k)?;
        let e = &self.environment;
        finite("environment.current_ned_mps", &e.current_ned_mps)?;
        let speed = e.current_ned_mps.iter().map(|c| c * c).sum::<f64>().sqrt();
        if speed > MAX_CURRENT_MPS {
            return Err((
                "environment.current_ned_mps".to_owned(),
                format!(
                    "a current of {speed:.3} m/s is beyond what this model covers \
                     (at most {MAX_CURRENT_MPS} m/s; a BlueROV2 makes about 1.5 m/s)"
                ),
            ));
        }
        non_negative("environment.current_variation_mps", e.current_variation_mps)?;
        positive(
            "environment.variation_time_constant_s",
            e.variation_time_constant_s,
        )?;
        finite("environment.surface_z_m", &[e.surface_z_m])?;
        if !(e.floor_depth_m.is_finite() && e.floor_depth_m > e.surface_z_m) {
            return Err((
                "environment.floor_depth_m".to_owned(),
                format!(
                    "must be below the surface (> surface_z_m = {}), got {}",
                    e.surface_z_m, e.floor_depth_m
                ),
            ));
        }
        non_negative(
            "environment.odometry_pos_noise_std_m",
            e.odometry_pos_noise_std_m,
        )?;
        non_negative(
            "environment.odometry_vel_noise_std_mps",
            e.odometry_vel_noise_std_mps,
        )?;
        positive("integrator.rate_hz", self.integrator.rate_hz)?;
        self.scanning_sonar.validate()?;
        self.echosounder.validate()?;
        self.navigation.resolve()?;
        Ok(())
    }

    /// Weight in N.
    pub fn weight_n(&self) -> f64 {
        self.rigid_body.mass_kg * self.rigid_body.gravity_mps2
    }

    /// Buoyancy when fully submerged, N.
    pub fn buoyancy_n(&self) -> f64 {
        let rb = &self.rigid_body;
        rb.water_density_kg_m3 * rb.gravity_mps2 * rb.displaced_volume_m3
    }

    /// Physics step, s.
    pub fn dt_s(&self) -> f64 {
        1.0 / self.integrator.rate_hz
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped_file() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../params/vehicle/bluerov2.toml")
    }

    #[test]
    fn shipped_file_equals_defaults() {
        let p = load(shipped_file()).expect("bluerov2.toml loads");
        assert_eq!(p, VehicleParams::default());
        assert!(VehicleParams::default().validate().is_ok());
    }

    #[test]
    fn defaults_are_slightly_positively_buoyant_and_self_righting() {
        let p = VehicleParams::default();
        let net = p.buoyancy_n() - p.weight_n();
        assert!(net > 0.5 && net < 3.0, "net buoyancy {net} N");
        assert!(p.rigid_body.r_b_m[2] < p.rigid_body.r_g_m[2]);
    }

    #[test]
    fn empty_file_gives_defaults() {
        assert_eq!(
            from_toml_str("", "empty.toml").unwrap(),
            VehicleParams::default()
        );
    }

    #[test]
    fn unknown_key_is_named_with_the_file() {
        let err = from_toml_str("[rigid_body]\nmass_kgs = 12.0\n", "veh.toml").unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("veh.toml"), "{msg}");
        assert!(msg.contains("mass_kgs"), "{msg}");
    }

    #[test]
    fn bad_value_is_named_with_the_key() {
        let err = from_toml_str("[t200]\ntime_constant_s = 0.0\n", "veh.toml").unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("veh.toml") && msg.contains("t200.time_constant_s"),
            "{msg}"
        );
        let err = from_toml_str("[rigid_body]\nmass_kg = -1\n", "veh.toml").unwrap_err();
        assert!(err.to_string().contains("rigid_body.mass_kg"), "{err}");
        let err = from_toml_str(
            "[[thrusters]]\nposition_m=[0,0,0]\ndirection=[0,0,0]\n",
            "veh.toml",
        )
        .unwrap_err();
        // Five thrusters missing: a length error from the parser, naming the file.
        assert!(err.to_string().contains("veh.toml"), "{err}");
    }

    #[test]
    fn navigation_section_takes_a_preset_and_names_bad_keys_with_the_file() {
        use crate::model::navigation::{NavigationModel, Preset};
        let p = from_toml_str(
            "[environment]\nfloor_depth_m = 4.0\n[navigation]\npreset = \"dvl-a50+ugps\"\n\
             [navigation.dvl]\nmisalignment_deg = 2.0\n",
            "veh.toml",
        )
        .unwrap();
        assert_eq!(p.navigation.preset, Preset::DvlA50Ugps);
        let NavigationModel::Estimated(m) = p.navigation.resolve().unwrap() else {
            panic!("estimated")
        };
        assert_eq!(m.dvl.misalignment_deg, 2.0);
        assert!(m.fixes.enabled);
        let err = from_toml_str("[navigation.dvl]\nscale_factor_eror = 0.1\n", "veh.toml")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("veh.toml") && err.contains("scale_factor_eror"),
            "{err}"
        );
        let err = from_toml_str(
            "[navigation]\npreset = \"dvl-a50\"\n[navigation.fixes]\nrate_hz = 0.0\n",
            "veh.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("veh.toml") && err.contains("navigation.fixes.rate_hz"),
            "{err}"
        );
    }

    #[test]
    fn thruster_overrides_and_the_battery_are_optional_and_checked() {
        let text = "[[thrusters]]\nposition_m = [0.156, 0.111, 0.0]\n\
             direction = [-0.7071067811865476, 0.7071067811865476, 0.0]\ngain = 0.8\n\
             dead_band_us = 30.0\nlinear_fraction = 0.2\ntime_constant_s = 0.2\n";
        let mut five = String::new();
        for t in &BLUEROV2_THRUSTERS[1..] {
            five += &format!(
                "[[thrusters]]\nposition_m = {:?}\ndirection = {:?}\n",
                t.position_m, t.direction
            );
        }
        let p = from_toml_str(&format!("{text}{five}[battery]\n"), "veh.toml").unwrap();
        let t = p.thrusters[0];
        assert_eq!(t.gain(), 0.8);
        let table = t.t200(&p.t200);
        assert_eq!(
            (
                table.dead_band_us,
                table.linear_fraction,
                table.time_constant_s
            ),
            (30.0, 0.2, 0.2)
        );
        assert!(!p.thrusters[1].has_overrides());
        assert_eq!(p.thrusters[1].t200(&p.t200), p.t200);
        assert_eq!(p.battery, Some(BatteryParams::default()));
        let bad = format!("{}{five}", text.replace("gain = 0.8", "gain = 3.0"));
        let err = from_toml_str(&bad, "veh.toml").unwrap_err().to_string();
        assert!(
            err.contains("veh.toml") && err.contains("thrusters[0].gain"),
            "{err}"
        );
        let err = from_toml_str("[battery]\ninternal_resistance_ohm = -1\n", "veh.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("battery.internal_resistance_ohm"), "{err}");
        let err = from_toml_str("[battery]\nvoltage = 14\n", "veh.toml")
            .unwrap_err()
            .to_string();
        assert!(err.contains("voltage"), "{err}");
    }

    #[test]
    fn missing_file_is_named() {
        let err = load("/nonexistent/bluerov2.toml").unwrap_err();
        assert!(err.to_string().contains("/nonexistent/bluerov2.toml"));
    }
}
