//! Commands, as ArduSub's `GCS_MAVLINK::handle_command_long/int` and `handle_set_mode` take them:
//! COMMAND_LONG, COMMAND_INT and the deprecated SET_MODE are decoded into a [`Command`] for the vehicle, and
//! answered with COMMAND_ACK (and the message a command asks for) on the link they came in on.
//!
//! Decoding and answering are here; carrying a command out (arming, a mode change, a stream interval) is the
//! sim's, which owns the autopilot and the streams: [`decode`] → the sim's result → [`answer`]. Which
//! messages a MAV_CMD_REQUEST_MESSAGE has already answered at an instant is kept by [`Commands`].

use crate::autopilot::FORCE_ARM_MAGIC;
use crate::protocol::outbox::{Addressee, Outbox, Sender};
use mavedge::TrafficCounters;
use mavlink::dialects::ardupilotmega::{
    COMMAND_ACK_DATA, MavCmd, MavMessage, MavModeFlag, MavResult,
};
use std::collections::HashMap;

/// What a command asks of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// MAV_CMD_COMPONENT_ARM_DISARM param1 = 1; `checks` false when param2 is the force magic (21196).
    Arm { checks: bool },
    /// MAV_CMD_COMPONENT_ARM_DISARM param1 = 0.
    Disarm,
    /// MAV_CMD_DO_SET_MODE (custom mode) or SET_MODE: an ArduSub mode number.
    SetMode(u32),
    /// MAV_CMD_SET_MESSAGE_INTERVAL: µs > 0 sets, −1 disables, 0 restores the stream's rate.
    SetMessageInterval { msg_id: u32, interval_us: i64 },
    /// MAV_CMD_GET_MESSAGE_INTERVAL: answered with MESSAGE_INTERVAL.
    GetMessageInterval(u32),
    /// MAV_CMD_REQUEST_MESSAGE: the message, once per link and instant.
    RequestMessage(u32),
    /// MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: AUTOPILOT_VERSION.
    RequestAutopilotCapabilities,
    /// Anything else, or a command whose parameters ask for something ArduSub does not do.
    Unsupported,
}

/// A decoded command: who sent it, the command its ACK names, and what it asks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandRequest {
    pub from: Sender,
    /// The COMMAND_ACK's `command` (MAV_CMD_DO_SET_MODE for SET_MODE).
    pub ack_as: MavCmd,
    pub command: Command,
}

/// COMMAND_ACK of `command` with `result`.
// `..Default::default()` stands for the MAVLink 2 extension fields where this mavlink build has them.
#[allow(clippy::needless_update)]
pub fn command_ack(command: MavCmd, result: MavResult) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        ..Default::default()
    })
}

/// ACCEPTED when `ok`, else FAILED.
pub fn accepted(ok: bool) -> MavResult {
    if ok {
        MavResult::MAV_RESULT_ACCEPTED
    } else {
        MavResult::MAV_RESULT_FAILED
    }
}

/// COMMAND_LONG, COMMAND_INT and SET_MODE addressed to `us`, decoded; None for any other message (and for
/// commands to another vehicle, counted as `wrong_target`). SET_MODE is deprecated in MAVLink, and
/// GET_MESSAGE_INTERVAL and REQUEST_AUTOPILOT_CAPABILITIES too, but GCSs still send them and ArduSub answers.
#[allow(deprecated)]
pub fn decode(
    from: Sender,
    msg: &MavMessage,
    us: Addressee,
    counters: &mut TrafficCounters,
) -> Option<CommandRequest> {
    let (cmd, p) = match msg {
        MavMessage::COMMAND_LONG(c) => {
            if !us.check(c.target_system, c.target_component, counters) {
                return None;
            }
            let p = [
                c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
            ];
            (c.command, p)
        }
        MavMessage::COMMAND_INT(c) => {
            if !us.check(c.target_system, c.target_component, counters) {
                return None;
            }
            let p = [
                c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
            ];
            (c.command, p)
        }
        MavMessage::SET_MODE(m) => {
            if !us.check(m.target_system, 0, counters) {
                return None;
            }
            let command = if m
                .base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
            {
                Command::SetMode(m.custom_mode)
            } else {
                Command::Unsupported
            };
            return Some(CommandRequest {
                from,
                ack_as: MavCmd::MAV_CMD_DO_SET_MODE,
                command,
            });
        }
        _ => return None,
    };
    let command = match cmd {
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
            if p[0] == 1.0 {
                Command::Arm {
                    checks: p[1] != FORCE_ARM_MAGIC,
                }
            } else if p[0] == 0.0 {
                Command::Disarm
            } else {
                counters.out_of_range += 1;
                Command::Unsupported
            }
        }
        MavCmd::MAV_CMD_DO_SET_MODE => {
            let base = p[0] as u32;
            if base & MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as u32 != 0
                && p[1] >= 0.0
            {
                Command::SetMode(p[1] as u32)
            } else {
                Command::Unsupported
            }
        }
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => Command::SetMessageInterval {
            msg_id: p[0] as u32,
            interval_us: p[1] as i64,
        },
        MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => Command::GetMessageInterval(p[0] as u32),
        MavCmd::MAV_CMD_REQUEST_MESSAGE => Command::RequestMessage(p[0] as u32),
        MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => Command::RequestAutopilotCapabilities,
        other => {
            tracing::debug!(command = ?other, "unsupported command");
            Command::Unsupported
        }
    };
    Some(CommandRequest {
        from,
        ack_as: cmd,
        command,
    })
}

/// The COMMAND_ACK with `result`, then `follow_up` (the message asked for), on the request's link.
pub fn answer(
    req: &CommandRequest,
    result: MavResult,
    follow_up: Option<MavMessage>,
    out: &mut Outbox,
) {
    out.reply(req.from.link, command_ack(req.ack_as, result));
    if let Some(m) = follow_up {
        out.reply(req.from.link, m);
    }
}

/// The command protocol's state: when each (link, message id) was last sent for a MAV_CMD_REQUEST_MESSAGE.
#[derive(Debug, Clone, Default)]
pub struct Commands {
    /// Requests for the same message at one instant get one message, as ArduPilot's deferred-message
    /// bitmask sends a pushed message once. Bounded: one entry per link and message id of the dialect.
    requested_at: HashMap<(usize, u32), u64>,
}

impl Commands {
    /// Whether message `msg_id` was already sent on `link` for a request at `now_us`.
    pub fn answered(&self, link: usize, msg_id: u32, now_us: u64) -> bool {
        self.requested_at.get(&(link, msg_id)) == Some(&now_us)
    }

    /// Message `msg_id` was sent on `link` for a request at `now_us`.
    pub fn record(&mut self, link: usize, msg_id: u32, now_us: u64) {
        self.requested_at.insert((link, msg_id), now_us);
    }

    /// Entries kept (the fuzz tests check the bound).
    pub fn len(&self) -> usize {
        self.requested_at.len()
    }

    pub fn is_empty(&self) -> bool {
        self.requested_at.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[allow(deprecated)]
    use mavlink::dialects::ardupilotmega::{COMMAND_INT_DATA, COMMAND_LONG_DATA, SET_MODE_DATA};

    const US: Addressee = Addressee {
        system_id: 1,
        component_id: 1,
    };
    const GCS: Sender = Sender {
        link: 2,
        system_id: 255,
        component_id: 190,
    };

    fn long(command: MavCmd, p1: f32, p2: f32) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command,
            param1: p1,
            param2: p2,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    }

    fn decoded(msg: &MavMessage, counters: &mut TrafficCounters) -> Option<Command> {
        decode(GCS, msg, US, counters).map(|r| r.command)
    }

    #[test]
    fn arming_modes_and_intervals_decode_as_ardusub_reads_them() {
        use MavCmd as C;
        let mut c = TrafficCounters::default();
        let arm = C::MAV_CMD_COMPONENT_ARM_DISARM;
        assert_eq!(
            decoded(&long(arm, 1.0, 0.0), &mut c),
            Some(Command::Arm { checks: true })
        );
        assert_eq!(
            decoded(&long(arm, 1.0, FORCE_ARM_MAGIC), &mut c),
            Some(Command::Arm { checks: false })
        );
        assert_eq!(decoded(&long(arm, 0.0, 0.0), &mut c), Some(Command::Disarm));
        assert_eq!(c.out_of_range, 0);
        assert_eq!(
            decoded(&long(arm, 0.5, 0.0), &mut c),
            Some(Command::Unsupported)
        );
        assert_eq!(c.out_of_range, 1);
        let mode = C::MAV_CMD_DO_SET_MODE;
        assert_eq!(
            decoded(&long(mode, 1.0, 2.0), &mut c),
            Some(Command::SetMode(2))
        );
        assert_eq!(
            decoded(&long(mode, 0.0, 2.0), &mut c),
            Some(Command::Unsupported)
        );
        assert_eq!(
            decoded(&long(mode, 1.0, -1.0), &mut c),
            Some(Command::Unsupported)
        );
        assert_eq!(
            decoded(
                &long(C::MAV_CMD_SET_MESSAGE_INTERVAL, 32.0, 50_000.0),
                &mut c
            ),
            Some(Command::SetMessageInterval {
                msg_id: 32,
                interval_us: 50_000
            })
        );
        assert_eq!(
            decoded(&long(C::MAV_CMD_NAV_WAYPOINT, 0.0, 0.0), &mut c),
            Some(Command::Unsupported)
        );
        // COMMAND_INT carries param5..7 as x, y, z.
        let int = MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            command: C::MAV_CMD_REQUEST_MESSAGE,
            param1: 148.0,
            target_system: 0,
            target_component: 0,
            ..Default::default()
        });
        assert_eq!(decoded(&int, &mut c), Some(Command::RequestMessage(148)));
    }

    #[test]
    #[allow(deprecated)]
    fn set_mode_is_acknowledged_as_do_set_mode_and_others_commands_are_not_ours() {
        let mut c = TrafficCounters::default();
        let sm = |target_system, base_mode| {
            MavMessage::SET_MODE(SET_MODE_DATA {
                custom_mode: 19,
                target_system,
                base_mode,
            })
        };
        let r = decode(
            GCS,
            &sm(1, MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            US,
            &mut c,
        )
        .unwrap();
        assert_eq!(
            (r.ack_as, r.command),
            (MavCmd::MAV_CMD_DO_SET_MODE, Command::SetMode(19))
        );
        assert_eq!(
            decoded(&sm(1, MavModeFlag::empty()), &mut c),
            Some(Command::Unsupported)
        );
        assert_eq!(
            decoded(
                &sm(9, MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
                &mut c
            ),
            None
        );
        let mut other = long(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0);
        if let MavMessage::COMMAND_LONG(m) = &mut other {
            m.target_component = 42;
        }
        assert_eq!(decoded(&other, &mut c), None);
        assert_eq!(c.wrong_target, 2);
        assert_eq!(
            decoded(&MavMessage::HEARTBEAT(Default::default()), &mut c),
            None
        );
    }

    #[test]
    fn the_ack_and_the_message_asked_for_go_back_on_the_requests_link() {
        let mut out = Outbox::default();
        let req = CommandRequest {
            from: GCS,
            ack_as: MavCmd::MAV_CMD_REQUEST_MESSAGE,
            command: Command::RequestMessage(0),
        };
        answer(
            &req,
            MavResult::MAV_RESULT_ACCEPTED,
            Some(MavMessage::HEARTBEAT(Default::default())),
            &mut out,
        );
        let got: Vec<_> = out.drain().collect();
        assert_eq!(got.len(), 2);
        assert!(got.iter().all(|o| o.link == Some(2)));
        assert_eq!(
            got[0].msg,
            command_ack(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                MavResult::MAV_RESULT_ACCEPTED
            )
        );
        let mut cmds = Commands::default();
        assert!(!cmds.answered(2, 0, 10));
        cmds.record(2, 0, 10);
        assert!(cmds.answered(2, 0, 10));
        assert!(!cmds.answered(2, 0, 11) && !cmds.answered(1, 0, 10));
        cmds.record(2, 0, 11);
        assert_eq!(cmds.len(), 1, "one entry per link and message");
    }
}
