//! ArduSub's motor mixing for the vectored six-thruster BlueROV2 frame
//! (`AP_Motors6DOF::output_armed_stabilizing_vectored`, FRAME_CONFIG = 1).
//!
//! Autopilot and physics meet here: six normalised axis demands in, six normalised motor
//! outputs (and their PWMs) out. Each motor's output is the sum of the demands weighted by
//! its row of the factor table; there is no normalisation, only per-motor clipping to ±1,
//! after the forward/vertical decoupling that limits the "rear" vectored pair's forward
//! share while throttle is applied (MOT_FV_CPLNG_K).

use serde::{Deserialize, Serialize};

/// Pulse width sent to every motor while disarmed (and in ground idle), µs.
pub const PWM_DISARMED: u16 = mavedge::ardusub::PWM_NEUTRAL_US;

/// ArduSub's `forward_coupling_direction[]`: which motors form the "rear" pair whose
/// forward demand is limited while throttle is applied (−1: when moving backwards,
/// +1: when moving forwards, 0: never). Hard-coded in AP_Motors6DOF for the vectored frame.
pub const FORWARD_COUPLING_DIRECTION: [i8; 6] = [-1, -1, 1, 1, 0, 0];

/// Normalised axis demands, each −1..1, in ArduPilot's convention: +roll = right side down,
/// +pitch = nose up, +yaw = clockwise seen from above, +throttle = up, +forward, +lateral =
/// right.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct AxisDemand {
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
    pub throttle: f64,
    pub forward: f64,
    pub lateral: f64,
}

/// One motor's row of the factor table (`add_motor_raw_6dof`) and its MOT_n_DIRECTION.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotorFactors {
    pub roll: f64,
    pub pitch: f64,
    pub yaw: f64,
    pub throttle: f64,
    pub forward: f64,
    pub lateral: f64,
    /// MOT_n_DIRECTION: +1 normal, −1 reversed (compensates a thruster wired or propped
    /// the other way). Default +1.
    #[serde(default = "one")]
    pub direction: f64,
}

fn one() -> f64 {
    1.0
}

/// Mixer parameters. Default: SUB_FRAME_VECTORED from AP_Motors6DOF.cpp.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MixerParams {
    /// Factor table, motors 1..6 (SERVO1..6).
    pub motors: [MotorFactors; 6],
    /// MOT_FV_CPLNG_K: forward/vertical coupling factor; the rear pair's forward demand is
    /// limited to ±max(0, 1 − K·|throttle|). ArduSub default 1.0; 0 disables.
    pub fv_coupling_k: f64,
}

const fn row(roll: f64, yaw: f64, throttle: f64, forward: f64, lateral: f64) -> MotorFactors {
    MotorFactors {
        roll,
        pitch: 0.0,
        yaw,
        throttle,
        forward,
        lateral,
        direction: 1.0,
    }
}

impl Default for MixerParams {
    fn default() -> Self {
        Self {
            motors: [
                row(0.0, 1.0, 0.0, -1.0, 1.0),   // 1 front right
                row(0.0, -1.0, 0.0, -1.0, -1.0), // 2 front left
                row(0.0, -1.0, 0.0, 1.0, 1.0),   // 3 rear right
                row(0.0, 1.0, 0.0, 1.0, -1.0),   // 4 rear left
                row(1.0, 0.0, -1.0, 0.0, 0.0),   // 5 right vertical
                row(-1.0, 0.0, -1.0, 0.0, 0.0),  // 6 left vertical
            ],
            fv_coupling_k: 1.0,
        }
    }
}

/// Six normalised motor outputs (−1..1) for the demands, as ArduSub's vectored-frame mixer.
///
/// The throttle demand is clamped to ±1 (ArduSub's spool-ramp limit `_throttle_thrust_max`
/// is 1 once spooled up); the other demands are used as given and only the sums are clipped.
///
/// # Examples
/// ```
/// use vehicle_emu::model::mixer::{mix, output_to_pwm, AxisDemand, MixerParams};
/// let out = mix(&AxisDemand { forward: 0.25, ..Default::default() }, &MixerParams::default());
/// let pwm: Vec<u16> = out.iter().map(|&o| output_to_pwm(o)).collect();
/// assert_eq!(pwm, [1400, 1400, 1600, 1600, 1500, 1500]);
/// ```
pub fn mix(d: &AxisDemand, m: &MixerParams) -> [f64; 6] {
    let throttle = d.throttle.clamp(-1.0, 1.0);
    let coupling_limit = (1.0 - m.fv_coupling_k * throttle.abs()).max(0.0);
    let mut out = [0.0; 6];
    for (i, (o, f)) in out.iter_mut().zip(m.motors.iter()).enumerate() {
        let rpy = d.roll * f.roll + d.pitch * f.pitch + d.yaw * f.yaw;
        let cdir = FORWARD_COUPLING_DIRECTION[i];
        let forward = if d.forward != 0.0 && cdir != 0 && (d.forward < 0.0) == (cdir < 0) {
            d.forward.clamp(-coupling_limit, coupling_limit)
        } else {
            d.forward
        };
        let lin = throttle * f.throttle + forward * f.forward + d.lateral * f.lateral;
        *o = (f.direction * (rpy + lin)).clamp(-1.0, 1.0);
    }
    out
}

/// PWM for a normalised output, as `AP_Motors6DOF::calc_thrust_to_pwm` with the default
/// 1100/1900 µs output range: 1500 + 400·out, truncated like the C++ cast to int16.
pub fn output_to_pwm(out: f64) -> u16 {
    let out = if out.is_finite() {
        out.clamp(-1.0, 1.0)
    } else {
        0.0
    };
    // calc_thrust_to_pwm uses (PWM_MAX − 1500) up and (1500 − PWM_MIN) down; equal here.
    let range = mavedge::ardusub::PWM_HALF_RANGE_US;
    // C++ assigns a float to int16_t: truncation towards zero of the whole expression.
    (PWM_DISARMED as f64 + out * range).trunc() as u16
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pwm(d: AxisDemand) -> [u16; 6] {
        mix(&d, &MixerParams::default()).map(output_to_pwm)
    }

    /// The AP_Motors6DOF SUB_FRAME_VECTORED table (roll, pitch, yaw, throttle, forward,
    /// lateral), transcribed independently of the Default above.
    const AP_TABLE: [[f64; 6]; 6] = [
        [0.0, 0.0, 1.0, 0.0, -1.0, 1.0],
        [0.0, 0.0, -1.0, 0.0, -1.0, -1.0],
        [0.0, 0.0, -1.0, 0.0, 1.0, 1.0],
        [0.0, 0.0, 1.0, 0.0, 1.0, -1.0],
        [1.0, 0.0, 0.0, -1.0, 0.0, 0.0],
        [-1.0, 0.0, 0.0, -1.0, 0.0, 0.0],
    ];

    #[test]
    fn single_axis_demands_reproduce_the_factor_table() {
        let m = MixerParams::default();
        for axis in 0..6 {
            for &v in &[0.25, -0.6, 1.0] {
                let mut a = [0.0; 6];
                a[axis] = v;
                let d = AxisDemand {
                    roll: a[0],
                    pitch: a[1],
                    yaw: a[2],
                    throttle: a[3],
                    forward: a[4],
                    lateral: a[5],
                };
                let out = mix(&d, &m);
                for motor in 0..6 {
                    assert_eq!(
                        out[motor],
                        v * AP_TABLE[motor][axis],
                        "axis {axis} motor {motor}"
                    );
                }
            }
        }
    }

    #[test]
    fn sitl_observed_servo_outputs() {
        // ardusub-sitl-observed.md, MANUAL at JS_GAIN 0.5: x=500 → forward 0.25, etc.
        let d = |f: fn(&mut AxisDemand)| {
            let mut d = AxisDemand::default();
            f(&mut d);
            pwm(d)
        };
        assert_eq!(
            d(|d| d.forward = 0.25),
            [1400, 1400, 1600, 1600, 1500, 1500]
        );
        assert_eq!(d(|d| d.forward = 0.5), [1300, 1300, 1700, 1700, 1500, 1500]);
        assert_eq!(
            d(|d| d.forward = -0.25),
            [1600, 1600, 1400, 1400, 1500, 1500]
        );
        assert_eq!(
            d(|d| d.lateral = 0.25),
            [1600, 1400, 1600, 1400, 1500, 1500]
        );
        assert_eq!(d(|d| d.yaw = 0.25), [1600, 1400, 1400, 1600, 1500, 1500]);
        // z = 250 at gain 0.5 is throttle −0.25 (down): verticals push down.
        assert_eq!(
            d(|d| d.throttle = -0.25),
            [1500, 1500, 1500, 1500, 1600, 1600]
        );
    }

    #[test]
    fn per_motor_clipping_without_normalisation() {
        let out = mix(
            &AxisDemand {
                forward: 1.0,
                yaw: 1.0,
                ..Default::default()
            },
            &MixerParams {
                fv_coupling_k: 0.0,
                ..MixerParams::default()
            },
        );
        // Motor 1: yaw +1, forward −1 → 0; motor 2: −1 −1 → clipped −1; motor 3: −1 + 1 → 0;
        // motor 4: +1 + 1 → clipped +1. Unclipped motors keep their full value.
        assert_eq!(out, [0.0, -1.0, 0.0, 1.0, 0.0, 0.0]);
        for o in mix(
            &AxisDemand {
                roll: 0.9,
                yaw: 0.8,
                throttle: 0.9,
                forward: 0.7,
                lateral: -0.9,
                pitch: 0.3,
            },
            &MixerParams::default(),
        ) {
            assert!((-1.0..=1.0).contains(&o));
        }
    }

    #[test]
    fn forward_vertical_decoupling_limits_the_rear_pair() {
        let m = MixerParams::default();
        // Forward with half throttle: motors 3-4 (rear when moving forward) limited to 0.5.
        let out = mix(
            &AxisDemand {
                forward: 0.8,
                throttle: 0.5,
                ..Default::default()
            },
            &m,
        );
        assert_eq!(&out[..4], &[-0.8, -0.8, 0.5, 0.5]);
        assert_eq!(&out[4..], &[-0.5, -0.5]);
        // Backwards: motors 1-2 limited instead.
        let out = mix(
            &AxisDemand {
                forward: -0.8,
                throttle: -0.5,
                ..Default::default()
            },
            &m,
        );
        assert_eq!(&out[..4], &[0.5, 0.5, -0.8, -0.8]);
        // Full throttle removes the rear pair's forward share entirely.
        let out = mix(
            &AxisDemand {
                forward: 0.8,
                throttle: 1.0,
                ..Default::default()
            },
            &m,
        );
        assert_eq!(&out[2..4], &[0.0, 0.0]);
    }

    #[test]
    fn motor_direction_reverses_one_output() {
        let mut m = MixerParams::default();
        m.motors[2].direction = -1.0;
        let out = mix(
            &AxisDemand {
                forward: 0.25,
                ..Default::default()
            },
            &m,
        );
        assert_eq!(out, [-0.25, -0.25, -0.25, 0.25, 0.0, 0.0]);
    }

    #[test]
    fn pwm_range_and_disarmed_value() {
        assert_eq!(output_to_pwm(0.0), PWM_DISARMED);
        assert_eq!(output_to_pwm(1.0), 1900);
        assert_eq!(output_to_pwm(-1.0), 1100);
        assert_eq!(output_to_pwm(5.0), 1900);
        assert_eq!(output_to_pwm(-5.0), 1100);
        assert_eq!(output_to_pwm(f64::NAN), 1500);
        assert_eq!(output_to_pwm(0.1075), 1543);
    }

    proptest::proptest! {
        #[test]
        fn outputs_stay_in_range_and_small_demands_mix_linearly(
            d in proptest::array::uniform6(-1.5f64..1.5),
            k in 0.0f64..2.0,
        ) {
            let m = MixerParams { fv_coupling_k: k, ..MixerParams::default() };
            let demand = AxisDemand {
                roll: d[0], pitch: d[1], yaw: d[2], throttle: d[3], forward: d[4], lateral: d[5],
            };
            for o in mix(&demand, &m) {
                proptest::prop_assert!((-1.0..=1.0).contains(&o));
                let pwm = output_to_pwm(o);
                proptest::prop_assert!((1100..=1900).contains(&pwm));
            }
            // Without throttle nothing is coupled, and demands whose sums stay inside ±1 are
            // mixed exactly by the table.
            let small = AxisDemand {
                roll: d[0] / 5.0, pitch: d[1] / 5.0, yaw: d[2] / 5.0, throttle: 0.0,
                forward: d[4] / 5.0, lateral: d[5] / 5.0,
            };
            let out = mix(&small, &m);
            let a = [small.roll, small.pitch, small.yaw, 0.0, small.forward, small.lateral];
            for (motor, o) in out.iter().enumerate() {
                let expected: f64 = (0..6).map(|axis| a[axis] * AP_TABLE[motor][axis]).sum();
                proptest::prop_assert!((o - expected).abs() < 1e-12);
            }
        }
    }
}
