//! How a mission ended and what it measured: one [`Ending`] for every driver (the flight
//! over a link, the in-process one, `tune --verify`), with serde derives: report.json
//! writes it and `companion report` reads it back.
//!
//! report.json's `ending` keeps a sentence for people and the cause for machines:
//! `{"kind": "aborted", "reason": "stalled at waypoint 3 of 40 (…)", "cause": {"cause":
//! "stalled", "waypoint": 3, "total": 40, "for_s": 120.0}}`.

use crate::config::controller::ControllerConfig;
use crate::control::{FlightMetrics, LatencyMetrics};
use crate::link::timesync::TimeSyncStats;
use crate::link::{LinkStats, StatusText};
use crate::mission::latency::LatencySummary;
use crate::mission::tune::FunnelCheck;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Why a flight was aborted once the vehicle was armed: one variant per cause, so that the
/// wind-down and the exit status are decided on the cause, not on its wording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cause", rename_all = "snake_case")]
pub enum AbortReason {
    /// Nothing from the vehicle for `after_s` (wall clock): the link is gone.
    LinkLost { after_s: f64 },
    /// The vehicle disarmed on a healthy link (the pilot); its last STATUSTEXT.
    Disarmed { last_text: Option<String> },
    /// The vehicle's failsafe disarmed it across a link gap and `[failsafe]` says abort,
    /// or resuming failed or was used up.
    FailsafeDisarm {
        failsafe_text: Option<String>,
        resumes: u32,
        max_resumes: u32,
        resume_error: Option<String>,
    },
    /// The vehicle left ALT_HOLD: the pilot (or another GCS) took over.
    ModeChanged { mode: String },
    /// No progress along the path for `for_s` vehicle seconds.
    Stalled {
        waypoint: usize,
        total: usize,
        for_s: f64,
    },
    /// The mission's time limit (vehicle time) passed.
    TimeLimit { limit_s: f64 },
    /// The wall-clock limit of `--max-time` passed.
    WallTimeLimit { limit_s: f64 },
    /// The dive to the survey depth failed.
    Dive { error: String },
    /// Sending or receiving failed.
    LinkError { error: String },
    /// Something inside the supervisor or the control step panicked; the wind-down still ran.
    Panic { message: String },
    /// An operator asked to abort (COMMAND_LONG to the companion, the mission page).
    Operator { by: String },
    /// A resume after a pause or a takeover failed (ALT_HOLD, the dive).
    ResumeFailed { error: String },
    /// The hull touched something: the emulator's "SIM: contact …" STATUSTEXT (a real
    /// ArduSub says nothing). A contact is a failed survey.
    Contact { text: String },
    /// The rest of the survey could not be replanned around a discovered obstacle.
    ReplanFailed { error: String },
    /// The run stopped without writing its report (a crash, a kill): what `companion report`
    /// concludes from control.csv alone.
    Unreported {
        last_step_s: f64,
        waypoint: usize,
        total: usize,
    },
}

impl std::fmt::Display for AbortReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AbortReason::LinkLost { after_s } => {
                write!(f, "nothing from the vehicle for {after_s:.0} s: link lost")
            }
            AbortReason::Disarmed { last_text } => {
                write!(f, "the vehicle disarmed (pilot or vehicle failsafe)")?;
                if let Some(t) = last_text {
                    write!(f, " (last vehicle message: \"{t}\")")?;
                }
                Ok(())
            }
            AbortReason::FailsafeDisarm {
                failsafe_text,
                resumes,
                max_resumes,
                resume_error,
            } => {
                write!(f, "the vehicle's failsafe disarmed it across a link gap")?;
                if let Some(t) = failsafe_text {
                    write!(f, " (\"{t}\")")?;
                }
                match resume_error {
                    Some(e) => write!(f, "; resuming failed: {e}"),
                    None if resumes >= max_resumes && *max_resumes > 0 => {
                        write!(f, "; already resumed {resumes} times")
                    }
                    None => write!(f, "; after_failsafe_disarm = abort"),
                }
            }
            AbortReason::ModeChanged { mode } => {
                write!(
                    f,
                    "the vehicle left ALT_HOLD (now {mode}): the pilot took over"
                )
            }
            AbortReason::Stalled {
                waypoint,
                total,
                for_s,
            } => write!(
                f,
                "stalled at waypoint {waypoint} of {total} (no progress along the path for {for_s:.0} s of vehicle time)"
            ),
            AbortReason::TimeLimit { limit_s } => {
                write!(
                    f,
                    "mission time limit of {limit_s:.0} s (vehicle time) reached"
                )
            }
            AbortReason::WallTimeLimit { limit_s } => {
                write!(f, "mission took longer than {limit_s:.0} s (wall clock)")
            }
            AbortReason::Dive { error } => write!(f, "dive: {error}"),
            AbortReason::Operator { by } => write!(f, "aborted by the operator ({by})"),
            AbortReason::ResumeFailed { error } => {
                write!(f, "resuming after a pause or takeover failed: {error}")
            }
            AbortReason::LinkError { error } => write!(f, "link error: {error}"),
            AbortReason::Panic { message } => {
                write!(f, "internal error in the control loop: {message}")
            }
            AbortReason::Contact { text } => {
                write!(f, "CONTACT: the vehicle hit something (\"{text}\")")
            }
            AbortReason::ReplanFailed { error } => {
                write!(f, "replanning around a discovered obstacle failed: {error}")
            }
            AbortReason::Unreported {
                last_step_s,
                waypoint,
                total,
            } => write!(
                f,
                "stopped without a report (rebuilt from control.csv): last step at t = \
                 {last_step_s:.1} s, waypoint {waypoint} of {total}"
            ),
        }
    }
}

impl AbortReason {
    /// Whether the vehicle can still be told to disarm.
    pub fn link_alive(&self) -> bool {
        !matches!(
            self,
            AbortReason::LinkLost { .. } | AbortReason::LinkError { .. }
        )
    }
}

/// Why a mission never flew: the vehicle, its position estimate or its arming was not
/// there in time (exit 1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cause", rename_all = "snake_case")]
pub enum StartFailure {
    /// No vehicle HEARTBEAT on `endpoint` within `waited_s`; `hint` says what the link saw
    /// instead (` (…)`, or empty). The driver fills both in: the supervisor knows no link.
    NoVehicle {
        waited_s: f64,
        endpoint: String,
        hint: String,
    },
    /// No LOCAL_POSITION_NED (or ATTITUDE) within `waited_s`.
    NoPosition { waited_s: f64, missing: String },
    /// Nothing from the vehicle for `after_s` before it was armed.
    LinkLost { after_s: f64 },
    /// The vehicle did not enter the mode.
    ModeRefused {
        mode: String,
        waited_s: f64,
        last: String,
    },
    /// The vehicle did not arm.
    ArmRefused { waited_s: f64, last: String },
    /// The path cannot be flown (guidance refused it).
    Plan { error: String },
    /// Sending or receiving failed.
    LinkError { error: String },
}

impl std::fmt::Display for StartFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StartFailure::NoVehicle {
                waited_s,
                endpoint,
                hint,
            } => write!(
                f,
                "no vehicle HEARTBEAT on {endpoint} within {waited_s:.0} s{hint}"
            ),
            StartFailure::NoPosition { waited_s, missing } => {
                write!(f, "no {missing} within {waited_s:.0} s; refusing to start")
            }
            StartFailure::LinkLost { after_s } => {
                write!(f, "nothing from the vehicle for {after_s:.0} s: link lost")
            }
            StartFailure::ModeRefused {
                mode,
                waited_s,
                last,
            } => write!(
                f,
                "cannot set {mode}: the vehicle did not enter it within {waited_s:.0} s (last answer: {last})"
            ),
            StartFailure::ArmRefused { waited_s, last } => write!(
                f,
                "cannot arm: the vehicle refused to arm for {waited_s:.0} s (last answer: {last})"
            ),
            StartFailure::Plan { error } => write!(f, "invalid plan: {error}"),
            StartFailure::LinkError { error } => write!(f, "link error: {error}"),
        }
    }
}

/// How a mission ended.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(into = "EndingRecord", try_from = "EndingRecord")]
pub enum Ending {
    /// The last target was reached.
    Completed,
    /// Ctrl-C, SIGTERM or SIGHUP: neutral setpoints, disarmed.
    Interrupted,
    /// Aborted in flight.
    Aborted(AbortReason),
    /// Never flew.
    NotStarted(StartFailure),
}

impl Ending {
    /// The sentence of an abort's or a failed start's reason.
    pub fn reason(&self) -> Option<String> {
        match self {
            Ending::Aborted(r) => Some(r.to_string()),
            Ending::NotStarted(f) => Some(f.to_string()),
            _ => None,
        }
    }

    /// The process's exit status: 0 completed with the funnel held, 3 completed with it
    /// broken, 2 aborted in flight, 1 never started, 130 interrupted.
    pub fn exit_code(&self, funnel_held: bool) -> i32 {
        match self {
            Ending::Completed if funnel_held => 0,
            Ending::Completed => 3,
            Ending::Interrupted => 130,
            Ending::Aborted(_) => 2,
            Ending::NotStarted(_) => 1,
        }
    }
}

/// `Ending` as report.json writes it.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct EndingRecord {
    kind: EndingKind,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    reason: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    cause: Option<serde_json::Value>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
enum EndingKind {
    Completed,
    Interrupted,
    Aborted,
    NotStarted,
}

impl From<Ending> for EndingRecord {
    fn from(e: Ending) -> Self {
        let reason = e.reason();
        let (kind, cause) = match e {
            Ending::Completed => (EndingKind::Completed, None),
            Ending::Interrupted => (EndingKind::Interrupted, None),
            Ending::Aborted(r) => (EndingKind::Aborted, serde_json::to_value(r).ok()),
            Ending::NotStarted(f) => (EndingKind::NotStarted, serde_json::to_value(f).ok()),
        };
        EndingRecord {
            kind,
            reason,
            cause,
        }
    }
}

impl TryFrom<EndingRecord> for Ending {
    type Error = String;

    fn try_from(r: EndingRecord) -> Result<Self, Self::Error> {
        let cause = || {
            r.cause
                .clone()
                .ok_or_else(|| format!("{:?} without a cause", r.kind))
        };
        Ok(match r.kind {
            EndingKind::Completed => Ending::Completed,
            EndingKind::Interrupted => Ending::Interrupted,
            EndingKind::Aborted => {
                Ending::Aborted(serde_json::from_value(cause()?).map_err(|e| e.to_string())?)
            }
            EndingKind::NotStarted => {
                Ending::NotStarted(serde_json::from_value(cause()?).map_err(|e| e.to_string())?)
            }
        })
    }
}

/// Errors before the supervisor could start, for either driver: the plan, the socket, the
/// output folder.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Link(#[from] crate::link::LinkError),
    #[error("cannot write {path}: {source}")]
    Output {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Plan(StartFailure),
}

/// Whether the flight ran in lockstep with its vehicle, and why (report.json `lockstep`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LockstepUse {
    pub on: bool,
    pub why: String,
}

impl Default for LockstepUse {
    fn default() -> Self {
        LockstepUse {
            on: false,
            why: "not decided: the vehicle was never found".into(),
        }
    }
}

/// The delay the law predicted over, with the link's measured round trip (report.json
/// `latency`).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LatencyReport {
    #[serde(flatten)]
    pub law: LatencyMetrics,
    /// The TIMESYNC round trips of the link.
    pub timesync: Option<TimeSyncStats>,
}

/// control.csv as written: rows, and rows dropped because the writer fell behind the
/// flight (never in lockstep, where the flight waits for it).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct LogStats {
    pub rows: u64,
    pub dropped: u64,
}

/// The result of a flight: how it ended, what was measured, the link's counters.
#[derive(Debug, Clone)]
pub struct FlightOutcome {
    pub ending: Ending,
    /// Condition (10) as checked before flying.
    pub funnel: Option<FunnelCheck>,
    /// The controller parameters flown (the proposal, with auto-tune).
    pub controller: ControllerConfig,
    pub metrics: FlightMetrics,
    pub lockstep: LockstepUse,
    pub link: LinkStats,
    pub timesync: Option<TimeSyncStats>,
    /// From each odometry sample's arrival to the setpoint that answered it.
    pub control_latency: Option<LatencySummary>,
    pub log: LogStats,
    pub statustexts: Vec<StatusText>,
    /// The replans flown around discovered obstacles (issue 18).
    pub replans: crate::mission::replanning::ReplanLog,
    pub tlog_path: PathBuf,
    pub csv_path: PathBuf,
    /// Control taken by someone else (report.json `takeovers`).
    pub takeovers: Vec<TakeoverRecord>,
    /// Pauses an operator asked for (report.json `pauses`).
    pub pauses: Vec<PauseRecord>,
}

/// Someone else took control in flight: report.json's `takeovers`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TakeoverRecord {
    /// Vehicle time when the companion saw it and went silent, s.
    pub at_vehicle_s: Option<f64>,
    /// What showed it, in words (the message and its sender, or the mode).
    pub by: String,
    /// The other source's system and component id, where a message showed them (a mode
    /// change alone does not say who: ArduSub's HEARTBEAT carries no author).
    pub by_sysid: Option<u8>,
    pub by_compid: Option<u8>,
    /// The supervisor's phase when it happened.
    pub phase: String,
    /// Vehicle time of the other source's latest pilot input, s.
    pub last_input_vehicle_s: Option<f64>,
    /// How long the other source sent pilot input: latest input − detection, s (vehicle time).
    pub duration_s: Option<f64>,
    /// Vehicle time the mission resumed (or was aborted), s; `None`: it ended paused.
    pub resumed_at_vehicle_s: Option<f64>,
}

/// An operator's pause: report.json's `pauses`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PauseRecord {
    /// Vehicle time of the pause, s.
    pub at_vehicle_s: Option<f64>,
    /// Who asked.
    pub by: String,
    /// Vehicle time the mission resumed (or was aborted), s.
    pub resumed_at_vehicle_s: Option<f64>,
}

impl FlightOutcome {
    /// report.json's `latency`.
    pub fn latency_report(&self) -> LatencyReport {
        LatencyReport {
            law: self.metrics.latency.clone(),
            timesync: self.timesync.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endings_keep_a_sentence_and_round_trip_through_json() {
        let stalled = Ending::Aborted(AbortReason::Stalled {
            waypoint: 3,
            total: 40,
            for_s: 120.0,
        });
        let v = serde_json::to_value(&stalled).unwrap();
        assert_eq!(v["kind"], "aborted");
        assert!(
            v["reason"]
                .as_str()
                .unwrap()
                .starts_with("stalled at waypoint 3 of 40"),
            "{v}"
        );
        assert_eq!(v["cause"]["cause"], "stalled");
        assert_eq!(v["cause"]["total"], 40);
        let back: Ending = serde_json::from_value(v).unwrap();
        assert_eq!(back, stalled);
        for e in [
            Ending::Completed,
            Ending::Interrupted,
            Ending::Aborted(AbortReason::Dive {
                error: "did not reach 2 m".into(),
            }),
            Ending::NotStarted(StartFailure::ArmRefused {
                waited_s: 60.0,
                last: "DENIED".into(),
            }),
        ] {
            let text = serde_json::to_string(&e).unwrap();
            assert_eq!(serde_json::from_str::<Ending>(&text).unwrap(), e, "{text}");
        }
        assert_eq!(
            serde_json::to_value(Ending::Completed).unwrap(),
            serde_json::json!({"kind": "completed"})
        );
        // An abort without its cause is not an ending we can read back.
        assert!(serde_json::from_str::<Ending>(r#"{"kind": "aborted", "reason": "x"}"#).is_err());
        assert!(serde_json::from_str::<Ending>(r#"{"kind": "lost"}"#).is_err());
    }

    #[test]
    fn exit_codes_and_wording_follow_the_ending() {
        assert_eq!(Ending::Completed.exit_code(true), 0);
        assert_eq!(Ending::Completed.exit_code(false), 3);
        assert_eq!(Ending::Interrupted.exit_code(true), 130);
        let fs = AbortReason::FailsafeDisarm {
            failsafe_text: Some("Lost manual control".into()),
            resumes: 0,
            max_resumes: 3,
            resume_error: None,
        };
        assert!(fs.link_alive());
        assert_eq!(
            fs.to_string(),
            "the vehicle's failsafe disarmed it across a link gap (\"Lost manual control\"); after_failsafe_disarm = abort"
        );
        assert_eq!(Ending::Aborted(fs).exit_code(true), 2);
        assert!(!AbortReason::LinkLost { after_s: 5.0 }.link_alive());
        let no = Ending::NotStarted(StartFailure::NoVehicle {
            waited_s: 2.0,
            endpoint: "udpin:127.0.0.1:14550".into(),
            hint: " (nothing was received)".into(),
        });
        assert_eq!(no.exit_code(true), 1);
        assert!(
            no.reason()
                .unwrap()
                .starts_with("no vehicle HEARTBEAT on udpin")
        );
    }
}
