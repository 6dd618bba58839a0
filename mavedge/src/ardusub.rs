//! ArduSub's wire conventions that both sides of the edge need: flight-mode numbers (HEARTBEAT `custom_mode`,
//! MAV_CMD_DO_SET_MODE param2) and the pulse widths of its outputs and RC channels. Matched here and nowhere
//! else, so the companion and the emulator cannot disagree.

/// ArduSub's flight modes with their wire numbers (`ArduSub/mode.h`, `enum class Mode::Number`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    Stabilize,
    Acro,
    AltHold,
    Auto,
    Guided,
    Circle,
    Surface,
    PosHold,
    Manual,
    MotorDetect,
    SurfTrak,
}

impl Mode {
    /// Every mode, in wire-number order.
    pub const ALL: [Mode; 11] = [
        Mode::Stabilize,
        Mode::Acro,
        Mode::AltHold,
        Mode::Auto,
        Mode::Guided,
        Mode::Circle,
        Mode::Surface,
        Mode::PosHold,
        Mode::Manual,
        Mode::MotorDetect,
        Mode::SurfTrak,
    ];

    /// The wire number.
    pub const fn number(self) -> u32 {
        match self {
            Mode::Stabilize => 0,
            Mode::Acro => 1,
            Mode::AltHold => 2,
            Mode::Auto => 3,
            Mode::Guided => 4,
            Mode::Circle => 7,
            Mode::Surface => 9,
            Mode::PosHold => 16,
            Mode::Manual => 19,
            Mode::MotorDetect => 20,
            Mode::SurfTrak => 21,
        }
    }

    /// The mode with this wire number, if ArduSub has one.
    pub fn from_number(n: u32) -> Option<Mode> {
        Mode::ALL.into_iter().find(|m| m.number() == n)
    }

    /// The name ArduSub and QGroundControl show.
    pub const fn name(self) -> &'static str {
        match self {
            Mode::Stabilize => "STABILIZE",
            Mode::Acro => "ACRO",
            Mode::AltHold => "ALT_HOLD",
            Mode::Auto => "AUTO",
            Mode::Guided => "GUIDED",
            Mode::Circle => "CIRCLE",
            Mode::Surface => "SURFACE",
            Mode::PosHold => "POSHOLD",
            Mode::Manual => "MANUAL",
            Mode::MotorDetect => "MOTOR_DETECT",
            Mode::SurfTrak => "SURFTRAK",
        }
    }
}

/// The name of a wire number, known or not ("mode 42").
pub fn mode_name(n: u32) -> String {
    Mode::from_number(n).map_or_else(|| format!("mode {n}"), |m| m.name().to_string())
}

/// Neutral pulse width of a motor output or RC channel, µs.
pub const PWM_NEUTRAL_US: u16 = 1500;
/// Half the output range: AP_Motors6DOF writes 1500 ± 400·out with the default 1100/1900 µs limits.
pub const PWM_HALF_RANGE_US: f64 = 400.0;
/// Lowest output pulse width (`MOT_PWM_MIN` default, ArduSub), µs.
pub const PWM_MIN_US: u16 = 1100;
/// Highest output pulse width (`MOT_PWM_MAX` default, ArduSub), µs.
pub const PWM_MAX_US: u16 = 1900;

/// ArduSub's pilot RC channels (1-based, `RCMAP_*` defaults of Sub): what RC_CHANNELS_OVERRIDE carries.
pub mod channel {
    pub const PITCH: usize = 1;
    pub const ROLL: usize = 2;
    pub const THROTTLE: usize = 3;
    pub const YAW: usize = 4;
    pub const FORWARD: usize = 5;
    pub const LATERAL: usize = 6;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wire_numbers_round_trip_and_unknown_ones_are_named() {
        for m in Mode::ALL {
            assert_eq!(Mode::from_number(m.number()), Some(m));
        }
        assert_eq!(Mode::from_number(5), None);
        assert_eq!(mode_name(21), "SURFTRAK");
        assert_eq!(mode_name(42), "mode 42");
        assert_eq!(PWM_NEUTRAL_US as f64 + PWM_HALF_RANGE_US, PWM_MAX_US as f64);
        assert_eq!(PWM_NEUTRAL_US as f64 - PWM_HALF_RANGE_US, PWM_MIN_US as f64);
    }
}
