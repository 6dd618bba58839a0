//! ArduSub's pilot-input and GCS-heartbeat failsafes (`ArduSub/failsafe.cpp`), timed by the
//! simulated clock.
//!
//! - Pilot input (`failsafe_pilot_input_check`, 50 Hz): no MANUAL_CONTROL or RC override
//!   from SYSID_MYGCS for FS_PILOT_TIMEOUT → "Lost manual control" (CRITICAL) once,
//!   neutral controls, and disarm when FS_PILOT_INPUT = 2. As in ArduSub, the timer runs
//!   from boot, so it also fires (and reports) on a vehicle that never had input.
//! - GCS (`failsafe_gcs_check`, 3 Hz): only after a GCS heartbeat has been seen; none for
//!   FS_GCS_TIMEOUT → "MYGCS: <id>, heartbeat lost" (WARNING, repeated every 30 s) and, if
//!   armed, the FS_GCS_ENABLE action once; "GCS Failsafe Cleared" when heartbeats return
//!   (as ArduSub 4.7 SITL reports it).

use crate::autopilot::param_table::{P, ParamTable};
use crate::autopilot::{Mode, Text};
use mavlink::dialects::ardupilotmega::MavSeverity;

/// Rate of the pilot-input check (ArduSub's 50 Hz scheduler slot).
pub const PILOT_CHECK_PERIOD_MS: u64 = 20;
/// Rate of the GCS check (ArduSub's three_hz_loop): with it the failsafe fires 5.0–5.33 s
/// after the last heartbeat, as observed (5.2 s).
pub const GCS_CHECK_PERIOD_MS: u64 = 333;
const GCS_WARN_PERIOD_MS: u64 = 30_000;

/// What the vehicle must do because a failsafe fired.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FailsafeAction {
    /// `set_neutral_controls`: every channel back to 1500.
    NeutralControls,
    Disarm,
    SetMode(Mode),
}

/// Failsafe timers and flags.
#[derive(Debug, Clone, Default)]
pub struct Failsafe {
    last_pilot_input_ms: u64,
    /// The pilot-input failsafe is active (cleared by the next input).
    pub pilot_input: bool,
    gcs_last_seen_ms: Option<u64>,
    /// The GCS failsafe acted and has not been cleared.
    pub gcs: bool,
    last_gcs_warn_ms: Option<u64>,
}

impl Failsafe {
    pub fn new() -> Self {
        Self::default()
    }

    /// An accepted MANUAL_CONTROL or RC_CHANNELS_OVERRIDE.
    pub fn pilot_input_seen(&mut self, now_ms: u64) {
        self.last_pilot_input_ms = now_ms;
    }

    /// A HEARTBEAT (or MANUAL_CONTROL) from SYSID_MYGCS.
    pub fn gcs_seen(&mut self, now_ms: u64) {
        self.gcs_last_seen_ms = Some(now_ms);
    }

    pub fn gcs_ever_seen(&self) -> bool {
        self.gcs_last_seen_ms.is_some()
    }

    pub fn last_pilot_input_ms(&self) -> u64 {
        self.last_pilot_input_ms
    }

    /// Any failsafe active (HEARTBEAT system_status CRITICAL).
    pub fn any_active(&self) -> bool {
        self.pilot_input || self.gcs
    }

    /// `failsafe_pilot_input_check`.
    pub fn check_pilot_input(
        &mut self,
        now_ms: u64,
        params: &ParamTable,
        texts: &mut Vec<Text>,
    ) -> Vec<FailsafeAction> {
        let action = params.get(P::FsPilotInput) as i32;
        if action == 0 {
            self.pilot_input = false;
            return Vec::new();
        }
        let timeout_ms = (params.get(P::FsPilotTimeout) as f64 * 1000.0) as u64;
        if now_ms < self.last_pilot_input_ms + timeout_ms {
            self.pilot_input = false;
            return Vec::new();
        }
        if self.pilot_input {
            return Vec::new();
        }
        self.pilot_input = true;
        tracing::warn!(now_ms, last = self.last_pilot_input_ms, "pilot input lost");
        texts.push(Text::new(
            MavSeverity::MAV_SEVERITY_CRITICAL,
            "Lost manual control",
        ));
        let mut actions = vec![FailsafeAction::NeutralControls];
        if action == 2 {
            actions.push(FailsafeAction::Disarm);
        }
        actions
    }

    /// `failsafe_gcs_check`.
    pub fn check_gcs(
        &mut self,
        now_ms: u64,
        armed: bool,
        params: &ParamTable,
        texts: &mut Vec<Text>,
    ) -> Vec<FailsafeAction> {
        let enable = params.get(P::FsGcsEnable) as i32;
        if enable == 0 {
            return Vec::new();
        }
        let Some(last) = self.gcs_last_seen_ms else {
            // Never had a GCS: nothing to lose.
            return Vec::new();
        };
        let timeout_ms = (params.get(P::FsGcsTimeout) as f64 * 1000.0) as u64;
        if now_ms.saturating_sub(last) < timeout_ms {
            if self.gcs {
                texts.push(Text::new(
                    MavSeverity::MAV_SEVERITY_INFO,
                    "GCS Failsafe Cleared",
                ));
                tracing::info!(now_ms, "GCS failsafe cleared");
            }
            self.gcs = false;
            self.last_gcs_warn_ms = None;
            return Vec::new();
        }
        if self
            .last_gcs_warn_ms
            .is_none_or(|t| now_ms - t > GCS_WARN_PERIOD_MS)
        {
            self.last_gcs_warn_ms = Some(now_ms);
            texts.push(Text::new(
                MavSeverity::MAV_SEVERITY_WARNING,
                format!(
                    "MYGCS: {}, heartbeat lost",
                    params.get(P::SysidMygcs) as u32
                ),
            ));
        }
        if self.gcs || !armed {
            return Vec::new();
        }
        self.gcs = true;
        tracing::warn!(now_ms, last, "GCS heartbeat lost");
        match enable {
            2 => vec![FailsafeAction::Disarm],
            3 => vec![FailsafeAction::SetMode(Mode::AltHold)],
            4 => vec![FailsafeAction::SetMode(Mode::Surface)],
            _ => Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pilot_input_failsafe_fires_once_after_timeout() {
        let p = ParamTable::new(1);
        let mut fs = Failsafe::new();
        let mut t = Vec::new();
        fs.pilot_input_seen(10_000);
        assert!(fs.check_pilot_input(12_990, &p, &mut t).is_empty());
        assert_eq!(
            fs.check_pilot_input(13_000, &p, &mut t),
            vec![FailsafeAction::NeutralControls, FailsafeAction::Disarm]
        );
        assert_eq!(t.len(), 1);
        assert_eq!(t[0].text, "Lost manual control");
        assert_eq!(t[0].severity, MavSeverity::MAV_SEVERITY_CRITICAL);
        assert!(fs.any_active());
        assert!(fs.check_pilot_input(13_020, &p, &mut t).is_empty());
        assert_eq!(t.len(), 1, "acts only once");
        fs.pilot_input_seen(14_000);
        assert!(fs.check_pilot_input(14_020, &p, &mut t).is_empty());
        assert!(!fs.pilot_input, "input clears it");
    }

    #[test]
    fn pilot_input_failsafe_respects_parameters() {
        let mut p = ParamTable::new(1);
        let mut t = Vec::new();
        p.set_by_name("FS_PILOT_INPUT", 1.0).unwrap();
        let mut fs = Failsafe::new();
        assert_eq!(
            fs.check_pilot_input(3_000, &p, &mut t),
            vec![FailsafeAction::NeutralControls],
            "warn only: no disarm"
        );
        p.set_by_name("FS_PILOT_INPUT", 0.0).unwrap();
        let mut fs = Failsafe::new();
        assert!(fs.check_pilot_input(100_000, &p, &mut t).is_empty());
        p.set_by_name("FS_PILOT_INPUT", 2.0).unwrap();
        p.set_by_name("FS_PILOT_TIMEOUT", 1.0).unwrap();
        let mut fs = Failsafe::new();
        fs.pilot_input_seen(5_000);
        assert!(fs.check_pilot_input(5_990, &p, &mut t).is_empty());
        assert!(!fs.check_pilot_input(6_000, &p, &mut t).is_empty());
    }

    #[test]
    fn gcs_failsafe_needs_a_gcs_and_disarms_once() {
        let p = ParamTable::new(1);
        let mut fs = Failsafe::new();
        let mut t = Vec::new();
        assert!(fs.check_gcs(100_000, true, &p, &mut t).is_empty());
        assert!(t.is_empty(), "never saw a GCS: silent");
        fs.gcs_seen(1_000);
        assert!(fs.check_gcs(5_900, true, &p, &mut t).is_empty());
        assert_eq!(
            fs.check_gcs(6_000, true, &p, &mut t),
            vec![FailsafeAction::Disarm]
        );
        assert_eq!(t[0].text, "MYGCS: 255, heartbeat lost");
        assert!(fs.check_gcs(6_333, false, &p, &mut t).is_empty());
        assert_eq!(t.len(), 1, "warning repeats only every 30 s");
        fs.check_gcs(37_000, false, &p, &mut t);
        assert_eq!(t.len(), 2);
        fs.gcs_seen(40_000);
        fs.check_gcs(40_100, false, &p, &mut t);
        assert_eq!(t.last().unwrap().text, "GCS Failsafe Cleared");
        assert!(!fs.gcs);
    }

    #[test]
    fn gcs_failsafe_actions_follow_fs_gcs_enable() {
        let mut t = Vec::new();
        for (enable, want) in [
            (1.0, vec![]),
            (3.0, vec![FailsafeAction::SetMode(Mode::AltHold)]),
            (4.0, vec![FailsafeAction::SetMode(Mode::Surface)]),
        ] {
            let mut p = ParamTable::new(1);
            p.set_by_name("FS_GCS_ENABLE", enable).unwrap();
            let mut fs = Failsafe::new();
            fs.gcs_seen(0);
            assert_eq!(fs.check_gcs(5_000, true, &p, &mut t), want);
        }
        // Disarmed vehicle: warned, no action, and nothing to clear later.
        let p = ParamTable::new(1);
        let mut fs = Failsafe::new();
        fs.gcs_seen(0);
        assert!(fs.check_gcs(5_000, false, &p, &mut t).is_empty());
        assert!(!fs.gcs);
    }
}
