//! ArduSub's vehicle behaviour above the mixer: flight modes, arming, the joystick
//! (MANUAL_CONTROL → RC channels, pilot gain, buttons) and the stabilising controllers.
//!
//! Inputs are RC channel PWMs in ArduSub's channel map (1 pitch, 2 roll, 3 throttle, 4 yaw,
//! 5 forward, 6 lateral); the output is an [`AxisDemand`] for the mixer. Everything is timed
//! by the simulated clock passed in (`now_ms`), never the wall clock.
//!
//! Sources: ArduSub `joystick.cpp` (scaling, buttons, gain), `mode_manual.cpp`,
//! `mode_stabilize.cpp`, `mode_althold.cpp` (250 ms yaw settle, depth hold inside THR_DZ),
//! `Attitude.cpp` (`get_pilot_desired_climb_rate`), `AP_Arming`, `GCS_MAVLink_Sub.cpp`.

pub mod failsafe;
pub mod mode_auto;
pub mod param_table;
pub mod pos_control;
pub mod text;
pub mod wpnav;

use crate::autopilot::mode_auto::{Event as AutoEvent, Item, ModeAuto, NavInput};
use crate::autopilot::param_table::{P, ParamTable};
use crate::autopilot::pos_control::{PosControlParams, PosControlXy};
use crate::autopilot::wpnav::WpNavParams;
use crate::model::mixer::AxisDemand;
use mavlink::dialects::ardupilotmega::MavSeverity;

/// ArduSub's flight modes; their wire numbers are `mavedge::ardusub`'s, shared with the companion.
pub use mavedge::ardusub::Mode;

/// The mode with wire number `n` if the emulator flies it: ArduSub refuses a mode whose init fails, and
/// a number it has no mode for.
pub fn mode_from_number(n: u32) -> Result<Mode, ModeRefusal> {
    match Mode::from_number(n) {
        Some(
            m @ (Mode::Stabilize
            | Mode::AltHold
            | Mode::Surface
            | Mode::Manual
            | Mode::Auto
            | Mode::Guided),
        ) => Ok(m),
        Some(_) => Err(ModeRefusal::NotEmulated(n)),
        None => Err(ModeRefusal::Unknown(n)),
    }
}

/// Why a mode change was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeRefusal {
    /// An ArduSub mode this emulator does not fly.
    NotEmulated(u32),
    /// No ArduSub mode has this number.
    Unknown(u32),
    /// The mode's `init` failed (AUTO: no position estimate, or no mission).
    InitFailed(u32),
}

pub use text::Text;

/// What the AHRS would report: the truth state seen through ArduSub's frames.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Estimate {
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
    /// Body rates p, q, r.
    pub rates_radps: [f64; 3],
    /// Depth of the depth sensor, positive down.
    pub depth_m: f64,
    /// Vertical speed, positive down.
    pub vel_down_mps: f64,
}

/// RC channel indices in ArduSub's fixed map (0-based: channel n is `n-1`; `mavedge::ardusub::channel`).
pub mod ch {
    use mavedge::ardusub::channel;
    pub const PITCH: usize = channel::PITCH - 1;
    pub const ROLL: usize = channel::ROLL - 1;
    pub const THROTTLE: usize = channel::THROTTLE - 1;
    pub const YAW: usize = channel::YAW - 1;
    pub const FORWARD: usize = channel::FORWARD - 1;
    pub const LATERAL: usize = channel::LATERAL - 1;
}

/// Number of RC channels the emulator reads.
pub const N_CHANNELS: usize = 6;
pub use mavedge::ardusub::{
    PWM_MAX_US as PWM_MAX, PWM_MIN_US as PWM_MIN, PWM_NEUTRAL_US as PWM_TRIM,
};
/// All channels centred: what `set_neutral_controls` writes.
pub const NEUTRAL_CHANNELS: [u16; N_CHANNELS] = [PWM_TRIM; N_CHANNELS];

/// `RC_Channel::norm_input`: PWM about the 1500 trim to −1..1 over 1100..1900.
pub fn norm_input(pwm: u16) -> f64 {
    let p = pwm.clamp(PWM_MIN, PWM_MAX) as f64;
    (p - PWM_TRIM as f64) / (PWM_MAX - PWM_TRIM) as f64
}

/// `RC_Channel::pwm_to_angle_dz_trim`: ±4500 with a dead zone about the trim.
fn pwm_to_angle_dz(pwm: u16, dead_zone: f64) -> f64 {
    let p = pwm.clamp(PWM_MIN, PWM_MAX) as f64 - PWM_TRIM as f64;
    let span = (PWM_MAX - PWM_TRIM) as f64 - dead_zone;
    if p > dead_zone {
        4500.0 * (p - dead_zone) / span
    } else if p < -dead_zone {
        4500.0 * (p + dead_zone) / span
    } else {
        0.0
    }
}

/// Throttle channel `control_in`, 0..1000 over 1100..1900.
fn throttle_control_in(pwm: u16) -> f64 {
    let p = pwm.clamp(PWM_MIN, PWM_MAX) as f64;
    (p - PWM_MIN as f64) / (PWM_MAX - PWM_MIN) as f64 * 1000.0
}

/// A joystick button function (ArduSub's `default_js_buttons`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ButtonAction {
    ModeManual,
    ModeDepthHold,
    ModeStabilize,
    Arm,
    Disarm,
    GainInc,
    GainDec,
}

/// One MANUAL_CONTROL: x forward, y lateral, r yaw in −1000..1000, z throttle 0..1000
/// (500 neutral), 16 buttons.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Sticks {
    pub x: i16,
    pub y: i16,
    pub z: i16,
    pub r: i16,
    pub buttons: u32,
}

impl Sticks {
    pub fn new(x: i16, y: i16, z: i16, r: i16, buttons: u32) -> Self {
        Sticks {
            x,
            y,
            z,
            r,
            buttons,
        }
    }
}

/// ArduSub's joystick: MANUAL_CONTROL to RC overrides, the pilot gain, buttons and trims.
#[derive(Debug, Clone)]
pub struct Joystick {
    /// Current pilot gain (0.1..1).
    pub gain: f64,
    buttons_prev: u32,
    last_button_ms: Option<u64>,
    pitch_trim: i32,
    roll_trim: i32,
}

/// Button index of ArduSub's default shift button.
const SHIFT_BUTTON: u32 = 5;

impl Joystick {
    /// `init_joystick`: the gain starts at JS_GAIN_DEFAULT when that lies within
    /// JS_GAIN_MIN..MAX (or there is one step), else in the middle of the steps.
    pub fn new(params: &ParamTable) -> Self {
        let (min, max) = (
            params.get(P::JsGainMin) as f64,
            params.get(P::JsGainMax) as f64,
        );
        let steps = params.get(P::JsGainSteps).max(1.0) as f64;
        let default = params.get(P::JsGainDefault) as f64;
        let gain = if steps == 1.0 || (default < max + 0.01 && default > min - 0.01) {
            default.clamp(min, max.max(min))
        } else {
            min + ((steps / 2.0).floor() - 1.0) * (max - min) / (steps - 1.0)
        };
        Joystick {
            gain: gain.clamp(0.1, 1.0),
            buttons_prev: 0,
            last_button_ms: None,
            pitch_trim: 0,
            roll_trim: 0,
        }
    }

    /// `transform_manual_control_to_rc_override`: channel = 1500 + x·0.4·gain (forward,
    /// lateral, yaw), throttle = z·0.8·gain·JS_THR_GAIN + 1500 − 500·that, truncated to
    /// integers and clamped to 1100..1900. Buttons act once per press (100 ms debounce);
    /// the actions to carry out are returned, with any STATUSTEXT in `texts`.
    pub fn transform(
        &mut self,
        sticks: Sticks,
        now_ms: u64,
        params: &ParamTable,
        texts: &mut Vec<Text>,
    ) -> ([u16; N_CHANNELS], Vec<ButtonAction>) {
        let Sticks {
            x,
            y,
            z,
            r,
            buttons,
        } = sticks;
        let rpy_scale = 0.4 * self.gain as f32;
        let throttle_scale = 0.8 * self.gain as f32 * params.get(P::JsThrGain);
        let trim = PWM_TRIM as f32;
        let throttle_base = (trim - 500.0 * throttle_scale) as i32;
        let mut actions = Vec::new();

        let debounced = self
            .last_button_ms
            .is_none_or(|t| now_ms.saturating_sub(t) > 100);
        if debounced {
            let shift = buttons & (1 << SHIFT_BUTTON) != 0;
            for i in 0..16u32 {
                if buttons & (1 << i) != 0 {
                    let held = self.buttons_prev & (1 << i) != 0;
                    if let Some(a) = self.press(i, shift, held, params, texts) {
                        actions.push(a);
                    }
                    self.last_button_ms = Some(now_ms);
                }
            }
            self.buttons_prev = buttons;
        }

        let clamp = |v: f32| (v as i32).clamp(PWM_MIN as i32, PWM_MAX as i32) as u16;
        let mut chans = [PWM_TRIM; N_CHANNELS];
        chans[ch::PITCH] = (PWM_TRIM as i32 + self.pitch_trim) as u16;
        chans[ch::ROLL] = (PWM_TRIM as i32 + self.roll_trim) as u16;
        chans[ch::THROTTLE] = clamp(z as f32 * throttle_scale + throttle_base as f32);
        chans[ch::YAW] = clamp(r as f32 * rpy_scale + trim);
        chans[ch::FORWARD] = clamp(x as f32 * rpy_scale + trim);
        chans[ch::LATERAL] = clamp(y as f32 * rpy_scale + trim);
        (chans, actions)
    }

    /// `handle_jsbutton_press` for ArduSub's default button functions.
    fn press(
        &mut self,
        button: u32,
        shift: bool,
        held: bool,
        params: &ParamTable,
        texts: &mut Vec<Text>,
    ) -> Option<ButtonAction> {
        match (button, shift) {
            (1, false) => Some(ButtonAction::ModeManual),
            (2, false) => Some(ButtonAction::ModeDepthHold),
            (3, false) => Some(ButtonAction::ModeStabilize),
            (4, false) => Some(ButtonAction::Disarm),
            (6, false) => Some(ButtonAction::Arm),
            (11, false) | (12, false) if !held => {
                let up = button == 11;
                let min = (params.get(P::JsGainMin) as f64).clamp(0.1, 0.8);
                let max = (params.get(P::JsGainMax) as f64).clamp(min, 1.0);
                let steps = params.get(P::JsGainSteps).clamp(1.0, 10.0) as f64;
                self.gain = if steps == 1.0 {
                    (params.get(P::JsGainDefault) as f64).clamp(min, max)
                } else {
                    let step = (max - min) / (steps - 1.0);
                    (self.gain + if up { step } else { -step }).clamp(min, max)
                };
                texts.push(Text::new(
                    MavSeverity::MAV_SEVERITY_INFO,
                    format!("#Gain is {:2.0}%", self.gain * 100.0),
                ));
                Some(if up {
                    ButtonAction::GainInc
                } else {
                    ButtonAction::GainDec
                })
            }
            (11, true) => {
                self.pitch_trim = (self.pitch_trim - 10).clamp(-200, 200);
                None
            }
            (12, true) => {
                self.pitch_trim = (self.pitch_trim + 10).clamp(-200, 200);
                None
            }
            (13, true) => {
                self.roll_trim = (self.roll_trim - 10).clamp(-200, 200);
                None
            }
            (14, true) => {
                self.roll_trim = (self.roll_trim + 10).clamp(-200, 200);
                None
            }
            _ => None,
        }
    }
}

/// Attitude and depth controller gains. ArduSub's cascaded P-angle / PID-rate and
/// P-position / PI-velocity structure, with gains tuned for the emulated BlueROV2
/// (demands are normalised thruster outputs).
#[derive(Debug, Clone, Copy)]
pub struct ControlGains {
    /// 1/s: angle error → desired rate (ArduPilot ATC_ANG_*_P, 4.5–6).
    pub angle_p: f64,
    /// demand per rad/s of roll/pitch rate error.
    pub rate_rp_p: f64,
    /// demand per rad/s of yaw rate error.
    pub rate_yaw_p: f64,
    /// demand per rad/s of desired yaw rate (feed-forward).
    pub rate_yaw_ff: f64,
    /// rad/s: cap on the heading-hold correction rate.
    pub yaw_rate_max: f64,
    /// 1/s: depth error → desired vertical speed (PSC_POSZ_P).
    pub pos_z_p: f64,
    /// demand per m/s of vertical speed error (PSC_VELZ_P).
    pub vel_z_p: f64,
    /// demand per m of integrated vertical speed error (PSC_VELZ_I).
    pub vel_z_i: f64,
    /// m: how far the depth target may lead the vehicle while climbing/descending.
    pub depth_leash_m: f64,
}

impl Default for ControlGains {
    fn default() -> Self {
        ControlGains {
            angle_p: 4.5,
            rate_rp_p: 0.4,
            rate_yaw_p: 0.4,
            rate_yaw_ff: 0.35,
            yaw_rate_max: 1.5,
            pos_z_p: 1.5,
            vel_z_p: 1.2,
            vel_z_i: 1.5,
            depth_leash_m: 0.5,
        }
    }
}

/// ArduSub's ACRO_YAW_P: deg/s of yaw rate per 45° of stick "angle" (ArduSub 4.5).
const ACRO_YAW_P: f64 = 4.5;
/// RC dead zone of the yaw channel, µs (scaled by the gain in ALT_HOLD).
const YAW_DEAD_ZONE: f64 = 40.0;
/// RC dead zone of roll and pitch channels, µs.
const RP_DEAD_ZONE: f64 = 30.0;
/// ANGLE_MAX, centi-degrees: the largest lean the pilot may ask for.
const ANGLE_MAX_CD: f64 = 4500.0;
/// ArduSub holds the heading only this long after the yaw stick returns to neutral.
const YAW_SETTLE_MS: u64 = 250;
/// Below this depth the vehicle is "at the surface" (SURFACE_DEPTH −10 cm).
const SURFACE_DEPTH_M: f64 = 0.10;

/// Time after boot before the battery monitor reports healthy (observed in ArduSub SITL:
/// arming refused at 2.0 s with "Arm: Battery 1 unhealthy", accepted at 3.0 s).
pub const BATTERY_HEALTHY_AFTER_MS: u64 = 2500;
/// ARMING_CHECK bits: all, battery, RC.
const ARMING_CHECK_ALL: i32 = 1;
const ARMING_CHECK_BATTERY: i32 = 256;
const ARMING_CHECK_RC: i32 = 64;
/// COMMAND_LONG ARM_DISARM param2 that skips the checks.
pub const FORCE_ARM_MAGIC: f32 = 21196.0;

/// Why arming was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ArmRefusal {
    BatteryUnhealthy,
    NoGcs,
}

/// The autopilot: mode, arming and the controllers that turn channels into demands.
#[derive(Debug, Clone)]
pub struct Autopilot {
    pub mode: Mode,
    pub armed: bool,
    pub gains: ControlGains,
    heading_target_rad: f64,
    last_yaw_input_ms: u64,
    depth_target_m: f64,
    climbing: bool,
    vel_z_integral: f64,
    /// Last demand sent to the mixer (for telemetry).
    pub last_demand: AxisDemand,
    /// The navigation estimate the position modes fly on ([`Autopilot::set_navigation`]).
    nav: NavInput,
    /// The mission AUTO would fly, with the seq to resume from ([`Autopilot::load_mission`]).
    mission: (Vec<Item>, Option<u16>),
    /// AUTO while in AUTO.
    auto: Option<ModeAuto>,
    /// GUIDED's navigator and its velocity target while in GUIDED.
    guided: Option<Guided>,
    pos_xy: PosControlXy,
    /// What the position modes said and did since [`Autopilot::take_auto_output`].
    auto_texts: Vec<Text>,
    auto_events: Vec<AutoEvent>,
}

impl Autopilot {
    /// Boots in MANUAL, disarmed (ArduSub `init_joystick`).
    pub fn new() -> Self {
        Autopilot {
            mode: Mode::Manual,
            armed: false,
            gains: ControlGains::default(),
            heading_target_rad: 0.0,
            last_yaw_input_ms: 0,
            depth_target_m: 0.0,
            climbing: false,
            vel_z_integral: 0.0,
            last_demand: AxisDemand::default(),
            nav: NavInput::default(),
            mission: (Vec::new(), None),
            auto: None,
            guided: None,
            pos_xy: PosControlXy::default(),
            auto_texts: Vec::new(),
            auto_events: Vec::new(),
        }
    }

    /// The navigation estimate for this period (LOCAL_POSITION_NED's, before its noise).
    pub fn set_navigation(&mut self, nav: NavInput) {
        self.nav = nav;
    }

    /// The stored mission as AUTO reads it (without home) and MISSION_CURRENT's seq to resume
    /// from; taken by the next change to AUTO.
    pub fn load_mission(&mut self, items: Vec<Item>, resume_seq: Option<u16>) {
        self.mission = (items, resume_seq);
    }

    /// STATUSTEXTs and mission events of the position modes since the last call.
    pub fn take_auto_output(&mut self) -> (Vec<Text>, Vec<AutoEvent>) {
        (
            std::mem::take(&mut self.auto_texts),
            std::mem::take(&mut self.auto_events),
        )
    }

    /// AUTO's mission runner while in AUTO.
    pub fn auto(&self) -> Option<&ModeAuto> {
        self.auto.as_ref()
    }

    /// `set_mode`: the mode's init resets its controllers to the current state.
    pub fn set_mode(
        &mut self,
        number: u32,
        est: &Estimate,
        now_ms: u64,
        texts: &mut Vec<Text>,
    ) -> Result<Mode, ModeRefusal> {
        self.set_mode_with(number, est, now_ms, &ParamTable::new(1), texts)
    }

    /// [`Autopilot::set_mode`] with the parameters the position modes start from (WPNAV_*).
    pub fn set_mode_with(
        &mut self,
        number: u32,
        est: &Estimate,
        now_ms: u64,
        params: &ParamTable,
        texts: &mut Vec<Text>,
    ) -> Result<Mode, ModeRefusal> {
        let mode = match mode_from_number(number) {
            Ok(m) => m,
            Err(e) => {
                if let ModeRefusal::NotEmulated(_) = e {
                    texts.push(Text::new(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Flight mode change failed",
                    ));
                }
                return Err(e);
            }
        };
        if mode == Mode::Auto && self.mode != Mode::Auto {
            let (items, resume) = std::mem::take(&mut self.mission);
            match ModeAuto::start(
                items,
                resume,
                &self.nav,
                est.yaw_rad,
                WpNavParams::from_table(params),
                &mut self.auto_texts,
                &mut self.auto_events,
            ) {
                Ok(a) => self.auto = Some(a),
                Err(why) => {
                    tracing::warn!(?why, "AUTO refused");
                    texts.push(Text::new(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Flight mode change failed",
                    ));
                    return Err(ModeRefusal::InitFailed(number));
                }
            }
            self.pos_xy.reset();
        }
        if mode != Mode::Auto {
            self.auto = None;
        }
        if mode == Mode::Guided && self.mode != Mode::Guided {
            // ModeGuided::init: needs a position; starts holding the stopping point.
            if !self.nav.position_ok {
                texts.push(Text::new(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    "Flight mode change failed",
                ));
                return Err(ModeRefusal::InitFailed(number));
            }
            self.guided = Some(Guided::new(&self.nav, est.yaw_rad, params));
            self.pos_xy.reset();
        }
        if mode != Mode::Guided {
            self.guided = None;
        }
        if mode != self.mode {
            self.reset_controllers(est, now_ms);
            tracing::info!(from = self.mode.name(), to = mode.name(), "mode change");
            self.mode = mode;
        }
        Ok(mode)
    }

    fn reset_controllers(&mut self, est: &Estimate, now_ms: u64) {
        self.heading_target_rad = est.yaw_rad;
        self.last_yaw_input_ms = now_ms;
        self.depth_target_m = est.depth_m;
        self.climbing = false;
        self.vel_z_integral = 0.0;
    }

    /// `AP_Arming::arm`: pre-arm checks unless forced, then "Arming motors".
    pub fn arm(
        &mut self,
        now_ms: u64,
        check: bool,
        gcs_seen: bool,
        params: &ParamTable,
        est: &Estimate,
        texts: &mut Vec<Text>,
    ) -> Result<(), ArmRefusal> {
        if self.armed {
            return Ok(());
        }
        let checks = params.get(P::ArmingCheck) as i32;
        if check && checks != 0 {
            if checks & (ARMING_CHECK_ALL | ARMING_CHECK_BATTERY) != 0
                && now_ms < BATTERY_HEALTHY_AFTER_MS
            {
                texts.push(Text::new(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Arm: Battery 1 unhealthy",
                ));
                return Err(ArmRefusal::BatteryUnhealthy);
            }
            if checks & (ARMING_CHECK_ALL | ARMING_CHECK_RC) != 0 && !gcs_seen {
                texts.push(Text::new(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Arm: GCS heartbeat not seen",
                ));
                return Err(ArmRefusal::NoGcs);
            }
        }
        self.armed = true;
        self.reset_controllers(est, now_ms);
        if let Some(a) = self.auto.as_mut() {
            a.restart_leg(&self.nav, est.yaw_rad);
            self.pos_xy.reset();
        }
        texts.push(Text::new(MavSeverity::MAV_SEVERITY_INFO, "Arming motors"));
        tracing::info!(now_ms, "armed");
        Ok(())
    }

    /// `AP_Arming::disarm`; returns whether the vehicle was armed.
    pub fn disarm(&mut self, texts: &mut Vec<Text>) -> bool {
        if !self.armed {
            return false;
        }
        self.armed = false;
        texts.push(Text::new(
            MavSeverity::MAV_SEVERITY_INFO,
            "Disarming motors",
        ));
        tracing::info!("disarmed");
        true
    }

    /// One control period: channels (PWM, ArduSub map) and the estimate to a mixer demand.
    /// Disarmed, the controllers relax and the demand is zero.
    pub fn update(
        &mut self,
        now_ms: u64,
        chans: &[u16; N_CHANNELS],
        est: &Estimate,
        gain: f64,
        params: &ParamTable,
        dt_s: f64,
    ) -> AxisDemand {
        if !self.armed {
            self.reset_controllers(est, now_ms);
            self.last_demand = AxisDemand::default();
            return self.last_demand;
        }
        let forward = norm_input(chans[ch::FORWARD]);
        let lateral = norm_input(chans[ch::LATERAL]);
        let d = match self.mode {
            Mode::Manual => AxisDemand {
                roll: norm_input(chans[ch::ROLL]),
                pitch: norm_input(chans[ch::PITCH]),
                yaw: norm_input(chans[ch::YAW]),
                throttle: norm_input(chans[ch::THROTTLE]),
                forward,
                lateral,
            },
            Mode::Auto => self.auto_run(now_ms, est, gain, params, dt_s),
            Mode::Guided => self.guided_run(now_ms, est, gain, params, dt_s),
            // STABILIZE, ALT_HOLD, SURFACE: `mode_from_number` admits no other mode.
            _ => {
                let (roll, pitch, yaw) = self.attitude(now_ms, chans, est, gain);
                let throttle = match self.mode {
                    Mode::Stabilize => norm_input(chans[ch::THROTTLE]),
                    Mode::AltHold => {
                        let climb = pilot_climb_rate_mps(chans[ch::THROTTLE], gain, params);
                        self.depth(climb, est, params, dt_s)
                    }
                    _ => {
                        if est.depth_m <= SURFACE_DEPTH_M {
                            self.vel_z_integral = 0.0;
                            0.0
                        } else {
                            let up = params.get(P::PilotSpeedUp) as f64 / 100.0;
                            self.depth(up, est, params, dt_s)
                        }
                    }
                };
                let (forward, lateral) = if self.mode == Mode::Surface {
                    (0.0, 0.0)
                } else {
                    (forward, lateral)
                };
                AxisDemand {
                    roll,
                    pitch,
                    yaw,
                    throttle,
                    forward,
                    lateral,
                }
            }
        };
        self.last_demand = d;
        d
    }

    /// Roll and pitch to the pilot's lean angles (level with sticks centred); yaw at the
    /// pilot's rate, holding the heading once the stick has been neutral for 250 ms.
    fn attitude(
        &mut self,
        now_ms: u64,
        chans: &[u16; N_CHANNELS],
        est: &Estimate,
        gain: f64,
    ) -> (f64, f64, f64) {
        let g = self.gains;
        let lean = |pwm: u16| {
            (pwm_to_angle_dz(pwm, RP_DEAD_ZONE) * ANGLE_MAX_CD / 4500.0 / 100.0).to_radians()
        };
        let roll_target = lean(chans[ch::ROLL]);
        let pitch_target = lean(chans[ch::PITCH]);
        let roll_rate = g.angle_p * wrap_pi(roll_target - est.roll_rad);
        let pitch_rate = g.angle_p * wrap_pi(pitch_target - est.pitch_rad);
        let roll = (g.rate_rp_p * (roll_rate - est.rates_radps[0])).clamp(-1.0, 1.0);
        let pitch = (g.rate_rp_p * (pitch_rate - est.rates_radps[1])).clamp(-1.0, 1.0);

        let yaw_input = pwm_to_angle_dz(chans[ch::YAW], YAW_DEAD_ZONE * gain);
        let pilot_rate = (yaw_input / 100.0 * ACRO_YAW_P).to_radians();
        let yaw_rate_target = if pilot_rate != 0.0 {
            self.heading_target_rad = est.yaw_rad;
            self.last_yaw_input_ms = now_ms;
            pilot_rate
        } else if now_ms < self.last_yaw_input_ms + YAW_SETTLE_MS {
            // Let the turn decelerate before latching the heading, so it does not bounce back.
            self.heading_target_rad = est.yaw_rad;
            0.0
        } else {
            (g.angle_p * wrap_pi(self.heading_target_rad - est.yaw_rad))
                .clamp(-g.yaw_rate_max, g.yaw_rate_max)
        };
        let yaw = (g.rate_yaw_ff * yaw_rate_target
            + g.rate_yaw_p * (yaw_rate_target - est.rates_radps[2]))
            .clamp(-1.0, 1.0);
        (roll, pitch, yaw)
    }

    /// Depth controller: the target moves at the commanded climb rate (held when zero),
    /// position P → vertical speed, PI on speed → throttle (+ up).
    fn depth(&mut self, climb_mps: f64, est: &Estimate, params: &ParamTable, dt_s: f64) -> f64 {
        let g = self.gains;
        let up = params.get(P::PilotSpeedUp) as f64 / 100.0;
        let dn_param = params.get(P::PilotSpeedDn) as f64 / 100.0;
        let dn = if dn_param > 0.0 { dn_param } else { up };
        if climb_mps.abs() < 0.0005 {
            if self.climbing {
                // Pilot released the stick: hold where the vehicle is now.
                self.depth_target_m = est.depth_m;
                self.climbing = false;
            }
        } else {
            self.climbing = true;
            self.depth_target_m -= climb_mps * dt_s;
            self.depth_target_m = self
                .depth_target_m
                .clamp(est.depth_m - g.depth_leash_m, est.depth_m + g.depth_leash_m);
        }
        // The surface is as high as a depth target goes.
        self.depth_target_m = self.depth_target_m.max(0.0);
        let vel_down_target =
            (g.pos_z_p * (self.depth_target_m - est.depth_m) - climb_mps).clamp(-up, dn);
        let err = vel_down_target - est.vel_down_mps;
        self.vel_z_integral = (self.vel_z_integral + err * dt_s).clamp(-0.5, 0.5);
        (-(g.vel_z_p * err + g.vel_z_i * self.vel_z_integral)).clamp(-1.0, 1.0)
    }

    /// A position target (AUTO's or GUIDED's) to the axes: the position controller to
    /// forward/lateral (`translate_wpnav_rp`), the depth to the target's within the
    /// navigator's climb and descent limits, level, the heading asked for.
    #[allow(clippy::too_many_arguments)]
    fn toward(
        &mut self,
        target: &wpnav::Target,
        heading: f64,
        wp: &WpNavParams,
        now_ms: u64,
        est: &Estimate,
        gain: f64,
        params: &ParamTable,
        dt_s: f64,
    ) -> AxisDemand {
        let nav = self.nav;
        let pc = PosControlParams::from_table(params);
        let xy = self.pos_xy.update(
            target,
            nav.pos_ned_m,
            nav.vel_ned_mps,
            est.yaw_rad,
            &pc,
            dt_s,
        );
        let vel_down = (pc.pos_z_p * (target.pos_ned_m.z - est.depth_m) + target.vel_ned_mps.z)
            .clamp(-wp.speed_up_mps, wp.speed_dn_mps);
        let throttle = self.vel_down_to_throttle(vel_down, est, dt_s);
        self.depth_target_m = target.pos_ned_m.z;
        let (roll, pitch, _) = self.attitude(now_ms, &NEUTRAL_CHANNELS, est, gain);
        let yaw = self.yaw_to(heading, est);
        AxisDemand {
            roll,
            pitch,
            yaw,
            throttle,
            forward: xy.forward,
            lateral: xy.lateral,
        }
    }

    /// `auto_wp_run`: the mission's navigator, the position controller to forward/lateral
    /// (`translate_wpnav_rp`), the depth to the target's, level, heading from the mission.
    fn auto_run(
        &mut self,
        now_ms: u64,
        est: &Estimate,
        gain: f64,
        params: &ParamTable,
        dt_s: f64,
    ) -> AxisDemand {
        let Some(auto) = self.auto.as_mut() else {
            return AxisDemand::default();
        };
        let nav = self.nav;
        let (target, heading) = auto.update(
            now_ms,
            &nav,
            dt_s,
            &mut self.auto_texts,
            &mut self.auto_events,
        );
        let wp = auto.wpnav.params;
        self.toward(&target, heading, &wp, now_ms, est, gain, params, dt_s)
    }

    /// GUIDED: `guided_pos_control_run` on the navigator, or `guided_vel_control_run` (the
    /// velocity target dropped after [`GUIDED_VEL_TIMEOUT_MS`] without a new one).
    fn guided_run(
        &mut self,
        now_ms: u64,
        est: &Estimate,
        gain: f64,
        params: &ParamTable,
        dt_s: f64,
    ) -> AxisDemand {
        let Some(g) = self.guided.as_mut() else {
            return AxisDemand::default();
        };
        let nav = self.nav;
        let target = match g.velocity {
            Some((v, since_ms)) if now_ms.saturating_sub(since_ms) <= GUIDED_VEL_TIMEOUT_MS => {
                g.hold += v * dt_s;
                wpnav::Target {
                    pos_ned_m: g.hold,
                    vel_ned_mps: v,
                    ..Default::default()
                }
            }
            Some(_) => {
                // Timed out: stop where the target is.
                g.velocity = None;
                wpnav::Target {
                    pos_ned_m: g.hold,
                    ..Default::default()
                }
            }
            None if g.velocity_mode => wpnav::Target {
                pos_ned_m: g.hold,
                ..Default::default()
            },
            None => g.wpnav.update(nav.pos_ned_m, nav.vel_ned_mps, dt_s),
        };
        let heading = g.heading_rad;
        let wp = WpNavParams::from_table(params);
        self.toward(&target, heading, &wp, now_ms, est, gain, params, dt_s)
    }

    /// A position target for GUIDED (`guided_set_destination`, NED m; a velocity given with it
    /// is not used: the leg's own profile sets the speed). False when not in GUIDED.
    pub fn guided_set_destination(&mut self, pos_ned_m: [f64; 3]) -> bool {
        let Some(g) = self.guided.as_mut() else {
            return false;
        };
        let dest = nalgebra::Vector3::from(pos_ned_m);
        if g.velocity_mode || !g.wpnav.reached() {
            // From a velocity or an interrupted leg: start again from the stopping point.
            let stop = wpnav::WpNav::stopping_point(
                &g.wpnav.params,
                self.nav.pos_ned_m,
                self.nav.vel_ned_mps,
            );
            g.wpnav = wpnav::WpNav::new(g.wpnav.params, stop);
        }
        g.velocity = None;
        g.velocity_mode = false;
        g.wpnav.set_destination(dest, false);
        true
    }

    /// A velocity target for GUIDED (`guided_set_velocity`, NED m/s) at `now_ms`.
    pub fn guided_set_velocity(&mut self, vel_ned_mps: [f64; 3], now_ms: u64) -> bool {
        let Some(g) = self.guided.as_mut() else {
            return false;
        };
        if !g.velocity_mode {
            g.hold = g.wpnav.target().pos_ned_m;
        }
        g.velocity_mode = true;
        g.velocity = Some((nalgebra::Vector3::from(vel_ned_mps), now_ms));
        true
    }

    /// GUIDED's navigator while in GUIDED.
    pub fn guided(&self) -> Option<&Guided> {
        self.guided.as_ref()
    }

    /// The vertical speed loop of [`Autopilot::depth`] alone: PI on the speed error → throttle.
    fn vel_down_to_throttle(&mut self, vel_down_target: f64, est: &Estimate, dt_s: f64) -> f64 {
        let g = self.gains;
        let err = vel_down_target - est.vel_down_mps;
        self.vel_z_integral = (self.vel_z_integral + err * dt_s).clamp(-0.5, 0.5);
        (-(g.vel_z_p * err + g.vel_z_i * self.vel_z_integral)).clamp(-1.0, 1.0)
    }

    /// Yaw demand holding `heading_rad` (`input_euler_angle_roll_pitch_yaw`).
    fn yaw_to(&mut self, heading_rad: f64, est: &Estimate) -> f64 {
        let g = self.gains;
        self.heading_target_rad = heading_rad;
        let rate =
            (g.angle_p * wrap_pi(heading_rad - est.yaw_rad)).clamp(-g.yaw_rate_max, g.yaw_rate_max);
        (g.rate_yaw_ff * rate + g.rate_yaw_p * (rate - est.rates_radps[2])).clamp(-1.0, 1.0)
    }

    /// Depth being held (m, positive down), for tests and telemetry.
    pub fn depth_target_m(&self) -> f64 {
        self.depth_target_m
    }

    /// Heading being held (rad).
    pub fn heading_target_rad(&self) -> f64 {
        self.heading_target_rad
    }
}

impl Default for Autopilot {
    fn default() -> Self {
        Self::new()
    }
}

/// GUIDED_POSVEL_TIMEOUT_MS: a velocity target lasts this long without a new one.
pub const GUIDED_VEL_TIMEOUT_MS: u64 = 3000;

/// GUIDED's state: the navigator for position targets, or a velocity target and the point it
/// moves.
#[derive(Debug, Clone)]
pub struct Guided {
    pub wpnav: wpnav::WpNav,
    velocity_mode: bool,
    velocity: Option<(nalgebra::Vector3<f64>, u64)>,
    hold: nalgebra::Vector3<f64>,
    /// The heading held (the one GUIDED was entered with: yaw targets are not read).
    heading_rad: f64,
}

impl Guided {
    fn new(nav: &NavInput, yaw_rad: f64, params: &ParamTable) -> Self {
        let p = WpNavParams::from_table(params);
        let stop = wpnav::WpNav::stopping_point(&p, nav.pos_ned_m, nav.vel_ned_mps);
        Guided {
            wpnav: wpnav::WpNav::new(p, stop),
            velocity_mode: false,
            velocity: None,
            hold: stop,
            heading_rad: yaw_rad,
        }
    }
}

/// `get_pilot_desired_climb_rate` in m/s (+ up): zero inside THR_DZ·gain about mid stick,
/// then linear to PILOT_SPEED_UP / PILOT_SPEED_DN at the ends.
pub fn pilot_climb_rate_mps(throttle_pwm: u16, gain: f64, params: &ParamTable) -> f64 {
    let t = throttle_control_in(throttle_pwm);
    let dz = (params.get(P::ThrDz) as f64).clamp(0.0, 400.0);
    let up = params.get(P::PilotSpeedUp) as f64 / 100.0;
    let dn_param = params.get(P::PilotSpeedDn) as f64 / 100.0;
    let dn = if dn_param > 0.0 { dn_param } else { up };
    let mid = 500.0;
    let top = mid + dz * gain;
    let bottom = mid - dz * gain;
    if t < bottom {
        dn * (t - bottom) / bottom
    } else if t > top {
        up * (t - top) / (1000.0 - top)
    } else {
        0.0
    }
}

fn wrap_pi(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a < -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> ParamTable {
        ParamTable::new(1)
    }

    #[test]
    fn mode_numbers_round_trip() {
        for m in [Mode::Stabilize, Mode::AltHold, Mode::Surface, Mode::Manual] {
            assert_eq!(mode_from_number(m.number()), Ok(m));
        }
        assert_eq!(Mode::Manual.number(), 19);
        assert_eq!(Mode::AltHold.number(), 2);
        assert_eq!(mode_from_number(16), Err(ModeRefusal::NotEmulated(16)));
        assert_eq!(mode_from_number(3), Ok(Mode::Auto));
        assert_eq!(mode_from_number(4), Ok(Mode::Guided));
        assert_eq!(mode_from_number(99), Err(ModeRefusal::Unknown(99)));
    }

    #[test]
    fn manual_control_scaling_matches_ardusub_sitl() {
        // Observed in SITL at gain 0.5: x = 500 → 1600, x = 1000 → 1700, z = 500 → 1500,
        // z = 250 → 1400.
        let p = params();
        let mut js = Joystick::new(&p);
        assert_eq!(js.gain, 0.5);
        let mut t = Vec::new();
        let (c, _) = js.transform(Sticks::new(500, 0, 500, 0, 0), 0, &p, &mut t);
        assert_eq!(c, [1500, 1500, 1500, 1500, 1600, 1500]);
        let (c, _) = js.transform(Sticks::new(1000, -1000, 250, 500, 0), 0, &p, &mut t);
        assert_eq!(c, [1500, 1500, 1400, 1600, 1700, 1300]);
        let (c, _) = js.transform(Sticks::new(0, 0, 0, 0, 0), 0, &p, &mut t);
        assert_eq!(c[ch::THROTTLE], 1300);
        // Channels never leave 1100..1900 whatever the gain and input.
        js.gain = 1.0;
        let (c, _) = js.transform(
            Sticks::new(i16::MAX, i16::MIN, i16::MAX, i16::MIN, 0),
            0,
            &p,
            &mut t,
        );
        assert!(c.iter().all(|&v| (1100..=1900).contains(&v)), "{c:?}");
        assert_eq!(c[ch::FORWARD], 1900);
        assert_eq!(c[ch::LATERAL], 1100);
    }

    #[test]
    fn gain_buttons_step_on_press_edges_only() {
        let p = params();
        let mut js = Joystick::new(&p);
        let mut texts = Vec::new();
        let b11 = 1 << 11;
        // Held for many messages: one step only (0.5 → 0.75).
        for i in 0..10 {
            js.transform(Sticks::new(0, 0, 500, 0, b11), i * 200, &p, &mut texts);
        }
        assert!((js.gain - 0.75).abs() < 1e-9, "{}", js.gain);
        assert_eq!(texts.len(), 1);
        assert_eq!(texts[0].text, "#Gain is 75%");
        js.transform(Sticks::new(0, 0, 500, 0, 0), 3000, &p, &mut texts);
        js.transform(Sticks::new(0, 0, 500, 0, b11), 3200, &p, &mut texts);
        js.transform(Sticks::new(0, 0, 500, 0, 0), 3400, &p, &mut texts);
        js.transform(Sticks::new(0, 0, 500, 0, b11), 3600, &p, &mut texts);
        assert_eq!(js.gain, 1.0, "clamped at JS_GAIN_MAX");
        let b12 = 1 << 12;
        for k in 0..5 {
            js.transform(
                Sticks::new(0, 0, 500, 0, b12),
                4000 + k * 400,
                &p,
                &mut texts,
            );
            js.transform(Sticks::new(0, 0, 500, 0, 0), 4200 + k * 400, &p, &mut texts);
        }
        assert_eq!(js.gain, 0.25, "clamped at JS_GAIN_MIN");
        // Higher gain, larger channel offset.
        let (c, _) = js.transform(Sticks::new(1000, 0, 500, 0, 0), 9000, &p, &mut texts);
        assert_eq!(c[ch::FORWARD], 1600);
    }

    #[test]
    fn buttons_map_to_ardusub_defaults() {
        let p = params();
        let mut js = Joystick::new(&p);
        let mut t = Vec::new();
        let (_, a) = js.transform(Sticks::new(0, 0, 500, 0, 1 << 6), 0, &p, &mut t);
        assert_eq!(a, vec![ButtonAction::Arm]);
        // Within the 100 ms debounce: ignored.
        let (_, a) = js.transform(Sticks::new(0, 0, 500, 0, 1 << 4), 50, &p, &mut t);
        assert!(a.is_empty());
        let (_, a) = js.transform(Sticks::new(0, 0, 500, 0, 1 << 4), 200, &p, &mut t);
        assert_eq!(a, vec![ButtonAction::Disarm]);
        let (_, a) = js.transform(Sticks::new(0, 0, 500, 0, 1 << 2), 400, &p, &mut t);
        assert_eq!(a, vec![ButtonAction::ModeDepthHold]);
        // Shift + 11 trims pitch instead of changing the gain.
        let (c, a) = js.transform(
            Sticks::new(0, 0, 500, 0, (1 << 5) | (1 << 11)),
            600,
            &p,
            &mut t,
        );
        assert!(a.is_empty());
        assert_eq!(js.gain, 0.5);
        let (c2, _) = js.transform(Sticks::new(0, 0, 500, 0, 0), 800, &p, &mut t);
        assert_eq!(
            c[ch::PITCH],
            1490,
            "buttons act before the channels are built"
        );
        assert_eq!(c2[ch::PITCH], 1490, "and the trim stays");
    }

    #[test]
    fn climb_rate_has_gain_scaled_dead_zone() {
        let p = params();
        // Observed: z = 500 holds depth, z = 800 climbs, z = 300 descends.
        let js_throttle = |z: f64| (z * 0.4 + 1300.0) as u16;
        assert_eq!(pilot_climb_rate_mps(js_throttle(500.0), 0.5, &p), 0.0);
        assert_eq!(pilot_climb_rate_mps(js_throttle(560.0), 0.5, &p), 0.0);
        let up = pilot_climb_rate_mps(js_throttle(800.0), 0.5, &p);
        assert!((up - 2.0 * 100.0 / 450.0).abs() < 1e-9, "{up}");
        let dn = pilot_climb_rate_mps(js_throttle(300.0), 0.5, &p);
        assert!(dn < -0.2 && dn > -0.25, "{dn}");
        assert_eq!(pilot_climb_rate_mps(1900, 1.0, &p), 2.0);
        assert_eq!(pilot_climb_rate_mps(1100, 1.0, &p), -2.0);
    }

    #[test]
    fn arming_refused_at_boot_and_without_gcs() {
        let p = params();
        let mut ap = Autopilot::new();
        let est = Estimate::default();
        let mut t = Vec::new();
        assert_eq!(
            ap.arm(2000, true, true, &p, &est, &mut t),
            Err(ArmRefusal::BatteryUnhealthy)
        );
        assert_eq!(t.last().unwrap().text, "Arm: Battery 1 unhealthy");
        assert_eq!(
            ap.arm(3000, true, false, &p, &est, &mut t),
            Err(ArmRefusal::NoGcs)
        );
        assert!(!ap.armed);
        assert_eq!(ap.arm(3000, true, true, &p, &est, &mut t), Ok(()));
        assert!(ap.armed);
        assert_eq!(t.last().unwrap().text, "Arming motors");
        assert!(ap.disarm(&mut t));
        assert!(!ap.disarm(&mut t), "disarming twice reports nothing new");
        // Forced arming skips the checks.
        assert_eq!(ap.arm(100, false, false, &p, &est, &mut t), Ok(()));
    }

    #[test]
    fn disarmed_demand_is_zero_and_manual_passes_sticks() {
        let p = params();
        let mut ap = Autopilot::new();
        let est = Estimate::default();
        let chans = [1500, 1500, 1600, 1500, 1700, 1400];
        let d = ap.update(0, &chans, &est, 0.5, &p, 0.0025);
        assert_eq!(d, AxisDemand::default());
        ap.arm(5000, false, true, &p, &est, &mut Vec::new())
            .unwrap();
        let d = ap.update(5000, &chans, &est, 0.5, &p, 0.0025);
        assert!((d.forward - 0.5).abs() < 1e-12);
        assert!((d.lateral + 0.25).abs() < 1e-12);
        assert!((d.throttle - 0.25).abs() < 1e-12);
        assert_eq!(d.yaw, 0.0);
    }

    #[test]
    fn stabilize_levels_and_holds_heading_after_settle() {
        let p = params();
        let mut ap = Autopilot::new();
        let mut t = Vec::new();
        let est = Estimate {
            roll_rad: 0.2,
            yaw_rad: 1.0,
            ..Default::default()
        };
        ap.arm(5000, false, true, &p, &est, &mut t).unwrap();
        ap.set_mode(0, &est, 5000, &mut t).unwrap();
        let chans = NEUTRAL_CHANNELS;
        let d = ap.update(5001, &chans, &est, 0.5, &p, 0.0025);
        assert!(d.roll < 0.0, "rolled right → corrects left: {d:?}");
        // Pilot yaws: demand follows the stick.
        let mut yawing = chans;
        yawing[ch::YAW] = 1600;
        let d = ap.update(5100, &yawing, &est, 0.5, &p, 0.0025);
        assert!(d.yaw > 0.0);
        // Stick released at yaw 1.3; within 250 ms the heading target follows the vehicle.
        let est2 = Estimate {
            yaw_rad: 1.3,
            ..est
        };
        ap.update(5200, &chans, &est2, 0.5, &p, 0.0025);
        assert!((ap.heading_target_rad() - 1.3).abs() < 1e-12);
        // After 250 ms the target latches; drifting off it is corrected back.
        let est3 = Estimate {
            yaw_rad: 1.5,
            ..est
        };
        let d = ap.update(5400, &chans, &est3, 0.5, &p, 0.0025);
        assert!((ap.heading_target_rad() - 1.3).abs() < 1e-12);
        assert!(d.yaw < 0.0, "drifted clockwise → turns back: {d:?}");
    }

    #[test]
    fn alt_hold_pushes_back_towards_the_held_depth() {
        let p = params();
        let mut ap = Autopilot::new();
        let mut t = Vec::new();
        let est = Estimate {
            depth_m: 4.0,
            ..Default::default()
        };
        ap.arm(5000, false, true, &p, &est, &mut t).unwrap();
        ap.set_mode(2, &est, 5000, &mut t).unwrap();
        assert_eq!(ap.depth_target_m(), 4.0);
        let deeper = Estimate {
            depth_m: 4.5,
            ..est
        };
        let d = ap.update(5010, &NEUTRAL_CHANNELS, &deeper, 0.5, &p, 0.0025);
        assert!(d.throttle > 0.0, "too deep → thrust up: {d:?}");
        let shallower = Estimate {
            depth_m: 3.5,
            ..est
        };
        let d = ap.update(5020, &NEUTRAL_CHANNELS, &shallower, 0.5, &p, 0.0025);
        assert!(d.throttle < 0.0, "too shallow → thrust down: {d:?}");
        // Throttle stick down moves the target deeper.
        let mut down = NEUTRAL_CHANNELS;
        down[ch::THROTTLE] = 1300;
        for k in 0..400 {
            ap.update(5030 + k, &down, &est, 0.5, &p, 0.0025);
        }
        assert!(ap.depth_target_m() > 4.0);
        assert_eq!(ap.mode, Mode::AltHold);
        assert_eq!(
            ap.set_mode(16, &est, 6000, &mut t),
            Err(ModeRefusal::NotEmulated(16))
        );
        assert_eq!(t.last().unwrap().text, "Flight mode change failed");
        // AUTO and GUIDED need a position estimate (none given here): their init fails.
        assert_eq!(
            ap.set_mode(3, &est, 6000, &mut t),
            Err(ModeRefusal::InitFailed(3))
        );
        assert_eq!(
            ap.set_mode(4, &est, 6000, &mut t),
            Err(ModeRefusal::InitFailed(4))
        );
        assert_eq!(ap.mode, Mode::AltHold);
    }
}
