//! The request protocol with the vehicle, sans I/O: a COMMAND_LONG answered by its
//! COMMAND_ACK, or a parameter read / set answered by PARAM_VALUE, each sent again (the
//! confirmation counter raised) when no answer comes within a wait, a few times, as
//! QGroundControl and MAVProxy do.
//!
//! [`Exchange`] is the protocol for one request on the caller's clock (seconds, any
//! monotonic base): it says when to send (again) and recognises the answer among the
//! messages the vehicle sends. The mission supervisor runs its exchanges on its own clock;
//! [`Link::command`] runs one on the wall clock for the tools that wait for an answer
//! inline (the EKF origin).

use crate::link::{Link, LinkError};
use mavedge::Transport;
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, MavCmd, MavMessage, MavParamType, MavResult, PARAM_REQUEST_READ_DATA,
    PARAM_SET_DATA,
};
use std::time::Duration;
use tokio::time::Instant;
use tracing::debug;

/// What we ask the vehicle for.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// COMMAND_LONG, answered by COMMAND_ACK.
    Command { command: MavCmd, params: [f32; 7] },
    /// PARAM_REQUEST_READ by name, answered by its PARAM_VALUE (a vehicle without it stays
    /// silent, as ArduPilot 4.5 does).
    ReadParam { name: String },
    /// PARAM_SET, answered by the PARAM_VALUE of the value now in force.
    SetParam {
        name: String,
        value: f32,
        param_type: MavParamType,
    },
}

/// How the vehicle answered a [`Request`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Answer {
    /// The COMMAND_ACK's result.
    Ack(MavResult),
    /// The parameter's value.
    Param(f32),
}

impl Request {
    /// MAV_CMD_DO_SET_MODE to an ArduSub mode (custom mode number).
    pub fn set_mode(custom_mode: u32) -> Request {
        Request::command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, custom_mode as f32])
    }

    /// MAV_CMD_COMPONENT_ARM_DISARM, arm.
    pub fn arm() -> Request {
        Request::command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0])
    }

    /// MAV_CMD_COMPONENT_ARM_DISARM, disarm.
    pub fn disarm() -> Request {
        Request::command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 0.0])
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL for message `msg_id` at `hz`.
    pub fn message_interval(msg_id: u32, hz: f64) -> Request {
        Request::command(
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [msg_id as f32, (1e6 / hz).round() as f32],
        )
    }

    pub fn read_param(name: &str) -> Request {
        Request::ReadParam { name: name.into() }
    }

    /// PARAM_SET of an integer parameter.
    pub fn set_param_int8(name: &str, value: f32) -> Request {
        Request::SetParam {
            name: name.into(),
            value,
            param_type: MavParamType::MAV_PARAM_TYPE_INT8,
        }
    }

    fn command(command: MavCmd, first: [f32; 2]) -> Request {
        Request::Command {
            command,
            params: [first[0], first[1], 0.0, 0.0, 0.0, 0.0, 0.0],
        }
    }

    /// Whether this arms (`Some(true)`), disarms (`Some(false)`) or neither.
    pub fn arming(&self) -> Option<bool> {
        match self {
            Request::Command {
                command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                params,
            } => Some(params[0] == 1.0),
            _ => None,
        }
    }

    /// The message of attempt `attempt` (0 first) to the vehicle `target` (system,
    /// component); retries of a command raise its confirmation counter.
    pub fn message(&self, attempt: u32, target: (u8, u8)) -> MavMessage {
        let (target_system, target_component) = target;
        match self {
            Request::Command { command, params } => MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: params[0],
                param2: params[1],
                param3: params[2],
                param4: params[3],
                param5: params[4],
                param6: params[5],
                param7: params[6],
                command: *command,
                target_system,
                target_component,
                confirmation: attempt.min(255) as u8,
            }),
            Request::ReadParam { name } => {
                MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                    param_index: -1,
                    target_system,
                    target_component,
                    param_id: name.as_str().into(),
                })
            }
            Request::SetParam {
                name,
                value,
                param_type,
            } => MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: *value,
                target_system,
                target_component,
                param_id: name.as_str().into(),
                param_type: *param_type,
            }),
        }
    }

    /// The answer in `msg` (a message from the vehicle), if it is one to this request.
    pub fn answer(&self, msg: &MavMessage) -> Option<Answer> {
        match (self, msg) {
            (Request::Command { command, .. }, MavMessage::COMMAND_ACK(ack))
                if ack.command == *command =>
            {
                Some(Answer::Ack(ack.result))
            }
            (
                Request::ReadParam { name } | Request::SetParam { name, .. },
                MavMessage::PARAM_VALUE(v),
            ) if v.param_id.to_str().map(str::trim) == Ok(name.as_str()) => {
                Some(Answer::Param(v.param_value))
            }
            _ => None,
        }
    }
}

/// What an [`Exchange`] wants now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Poll {
    /// Send attempt `n` (0 first) of the request now.
    Send(u32),
    /// Wait for the answer.
    Wait,
    /// Every attempt went unanswered.
    GaveUp,
}

/// One request with retries, on the caller's clock; see the module doc.
#[derive(Debug, Clone, PartialEq)]
pub struct Exchange {
    pub request: Request,
    attempts: u32,
    wait_each_s: f64,
    sent: u32,
    last_sent_s: Option<f64>,
}

impl Exchange {
    /// `request` sent up to `attempts` times, each waited for `wait_each_s`.
    pub fn new(request: Request, attempts: u32, wait_each_s: f64) -> Exchange {
        Exchange {
            request,
            attempts: attempts.max(1),
            wait_each_s,
            sent: 0,
            last_sent_s: None,
        }
    }

    /// At `now_s`: send (the first time, or again after a wait without answer), wait, or
    /// give up.
    pub fn poll(&mut self, now_s: f64) -> Poll {
        match self.last_sent_s {
            Some(t) if now_s - t < self.wait_each_s => Poll::Wait,
            _ if self.sent >= self.attempts => Poll::GaveUp,
            _ => {
                self.last_sent_s = Some(now_s);
                self.sent += 1;
                Poll::Send(self.sent - 1)
            }
        }
    }

    /// The answer in `msg`, if it is one (see [`Request::answer`]).
    pub fn answer(&self, msg: &MavMessage) -> Option<Answer> {
        self.request.answer(msg)
    }

    /// When the next attempt is due (or the exchange gives up), on the caller's clock.
    pub fn next_due_s(&self) -> Option<f64> {
        self.last_sent_s.map(|t| t + self.wait_each_s)
    }

    /// Attempts sent so far.
    pub fn attempts_sent(&self) -> u32 {
        self.sent
    }
}

impl<T: Transport> Link<T> {
    /// Sends COMMAND_LONG and waits (wall clock) for its COMMAND_ACK, retrying (with the
    /// confirmation counter raised) when none comes within `wait_each`.
    pub async fn command(
        &mut self,
        command: MavCmd,
        params: [f32; 7],
        attempts: u32,
        wait_each: Duration,
    ) -> Result<MavResult, LinkError> {
        let mut ex = Exchange::new(
            Request::Command { command, params },
            attempts,
            wait_each.as_secs_f64(),
        );
        let start = Instant::now();
        let target = self.target();
        loop {
            match ex.poll(start.elapsed().as_secs_f64()) {
                Poll::Send(attempt) => {
                    if attempt > 0 {
                        debug!(?command, attempt, "no COMMAND_ACK yet, retrying");
                    }
                    self.send(&ex.request.message(attempt, target)).await?;
                }
                Poll::Wait => {}
                Poll::GaveUp => return Err(LinkError::NoAck { command, attempts }),
            }
            let now = start.elapsed().as_secs_f64();
            let left = (ex.next_due_s().unwrap_or(now) - now).max(1e-3);
            if let Some((h, msg)) = self.recv(Duration::from_secs_f64(left)).await?
                && self.vehicle.is_vehicle(&h)
                && let Some(Answer::Ack(r)) = ex.answer(&msg)
            {
                return Ok(r);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testkit::msg::{ack, param};

    #[test]
    fn an_exchange_sends_again_after_each_wait_then_gives_up() {
        let mut ex = Exchange::new(Request::arm(), 3, 1.0);
        assert_eq!(ex.poll(10.0), Poll::Send(0));
        assert_eq!(ex.poll(10.5), Poll::Wait);
        assert_eq!(ex.poll(11.0), Poll::Send(1));
        assert_eq!(ex.poll(12.2), Poll::Send(2));
        assert_eq!(ex.poll(13.1), Poll::Wait);
        assert_eq!(ex.poll(13.2), Poll::GaveUp);
        assert_eq!(ex.attempts_sent(), 3);
        // The retry raises the confirmation counter; the target is the vehicle's.
        let MavMessage::COMMAND_LONG(c) = ex.request.message(2, (7, 1)) else {
            panic!()
        };
        assert_eq!(
            (c.confirmation, c.target_system, c.param1, c.command),
            (2, 7, 1.0, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM)
        );
    }

    #[test]
    fn answers_are_matched_by_command_and_parameter_name() {
        let arm = Request::arm();
        assert_eq!(arm.arming(), Some(true));
        assert_eq!(Request::disarm().arming(), Some(false));
        assert_eq!(Request::set_mode(2).arming(), None);
        assert_eq!(
            arm.answer(&ack(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                MavResult::MAV_RESULT_DENIED
            )),
            Some(Answer::Ack(MavResult::MAV_RESULT_DENIED))
        );
        assert_eq!(
            arm.answer(&ack(
                MavCmd::MAV_CMD_DO_SET_MODE,
                MavResult::MAV_RESULT_ACCEPTED
            )),
            None
        );
        let read = Request::read_param("SIM_LOCKSTEP");
        assert_eq!(
            read.answer(&param("SIM_LOCKSTEP", 1.0)),
            Some(Answer::Param(1.0))
        );
        assert_eq!(read.answer(&param("SIM_SPEEDUP", 1.0)), None);
        let MavMessage::PARAM_SET(s) =
            Request::set_param_int8("SIM_LOCKSTEP", 1.0).message(0, (1, 1))
        else {
            panic!()
        };
        assert_eq!(s.param_value, 1.0);
        let MavMessage::COMMAND_LONG(c) = Request::message_interval(32, 20.0).message(0, (1, 1))
        else {
            panic!()
        };
        assert_eq!((c.param1, c.param2), (32.0, 50_000.0));
    }
}
