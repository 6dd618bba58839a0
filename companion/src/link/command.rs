//! The command protocol over the link: COMMAND_LONG with COMMAND_ACK and retries (the
//! confirmation counter raised on each), parameter reads, message intervals, mode changes
//! and arming, each waiting for the vehicle's HEARTBEAT to show the result.

use crate::link::vehicle::mode;
use crate::link::{Link, LinkError};
use mavedge::Transport;
use mavlink::dialects::ardupilotmega::{
    COMMAND_LONG_DATA, MavCmd, MavMessage, MavResult, PARAM_REQUEST_READ_DATA,
};
use std::time::Duration;
use tokio::time::Instant;
use tracing::{debug, info, warn};

impl<T: Transport> Link<T> {
    /// Sends COMMAND_LONG and waits for its COMMAND_ACK, retrying (with the confirmation
    /// counter raised) when none comes within `wait_each`.
    pub async fn command(
        &mut self,
        command: MavCmd,
        params: [f32; 7],
        attempts: u32,
        wait_each: Duration,
    ) -> Result<MavResult, LinkError> {
        self.vehicle.forget_acks(command);
        for attempt in 0..attempts {
            let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: params[0],
                param2: params[1],
                param3: params[2],
                param4: params[3],
                param5: params[4],
                param6: params[5],
                param7: params[6],
                command,
                target_system: self.vehicle.sysid.unwrap_or(1),
                target_component: self.vehicle.compid.unwrap_or(1),
                confirmation: attempt.min(255) as u8,
            });
            self.send(&msg).await?;
            let end = Instant::now() + wait_each;
            loop {
                if let Some(ack) = self.vehicle.take_ack(command) {
                    return Ok(ack.result);
                }
                let left = end.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    break;
                }
                self.recv(left).await?;
            }
            debug!(?command, attempt, "no COMMAND_ACK yet, retrying");
        }
        Err(LinkError::NoAck { command, attempts })
    }

    /// Reads one vehicle parameter by name (PARAM_REQUEST_READ, twice within `timeout`);
    /// `None` when the vehicle does not answer, as ArduPilot does for a name it lacks.
    pub async fn read_param(
        &mut self,
        name: &str,
        timeout: Duration,
    ) -> Result<Option<f32>, LinkError> {
        let msg = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: self.vehicle.sysid.unwrap_or(1),
            target_component: self.vehicle.compid.unwrap_or(1),
            param_id: name.into(),
        });
        for _ in 0..2 {
            self.send(&msg).await?;
            let end = Instant::now() + timeout / 2;
            loop {
                let left = end.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    break;
                }
                if let Some((h, MavMessage::PARAM_VALUE(v))) = self.recv(left).await?
                    && self.vehicle.is_vehicle(&h)
                    && v.param_id.to_str().is_ok_and(|id| id == name)
                {
                    return Ok(Some(v.param_value));
                }
            }
        }
        Ok(None)
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL for one message id at `hz`.
    pub async fn set_message_interval(&mut self, msg_id: u32, hz: f64) -> Result<(), LinkError> {
        let interval_us = (1e6 / hz).round() as f32;
        let r = self
            .command(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [msg_id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
                3,
                Duration::from_secs(1),
            )
            .await?;
        if r != MavResult::MAV_RESULT_ACCEPTED {
            return Err(LinkError::Refused(format!(
                "vehicle answered {r:?} to SET_MESSAGE_INTERVAL for message {msg_id} at {hz} Hz"
            )));
        }
        info!(msg_id, hz, "message interval accepted");
        Ok(())
    }

    /// Sets an ArduSub mode (MAV_CMD_DO_SET_MODE, custom mode) and waits for a HEARTBEAT
    /// that shows it.
    pub async fn set_mode(&mut self, custom_mode: u32, timeout: Duration) -> Result<(), LinkError> {
        let start = Instant::now();
        let mut last = None;
        while start.elapsed() < timeout {
            let r = self
                .command(
                    MavCmd::MAV_CMD_DO_SET_MODE,
                    [1.0, custom_mode as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
                    3,
                    Duration::from_secs(1),
                )
                .await;
            match r {
                Ok(MavResult::MAV_RESULT_ACCEPTED) => {
                    let seen_at = Instant::now();
                    while seen_at.elapsed() < Duration::from_secs(3) {
                        if self.vehicle.custom_mode == Some(custom_mode) {
                            info!(mode = %mode::name(custom_mode), "mode set");
                            return Ok(());
                        }
                        self.recv(Duration::from_millis(100)).await?;
                    }
                    last = Some("accepted, but no HEARTBEAT showed the mode".to_string());
                }
                Ok(other) => {
                    last = Some(format!("{other:?}"));
                    self.pump_for(Duration::from_millis(500)).await?;
                }
                Err(LinkError::NoAck { .. }) => last = Some("no COMMAND_ACK".into()),
                Err(e) => return Err(e),
            }
        }
        Err(LinkError::Refused(format!(
            "vehicle did not enter {} within {:.0} s (last answer: {})",
            mode::name(custom_mode),
            timeout.as_secs_f64(),
            last.unwrap_or_else(|| "none".into())
        )))
    }

    /// Arms (MAV_CMD_COMPONENT_ARM_DISARM), retrying while the vehicle refuses (ArduSub
    /// refuses in its first seconds), until a HEARTBEAT shows it armed or `timeout` passes.
    pub async fn arm(&mut self, timeout: Duration) -> Result<(), LinkError> {
        let start = Instant::now();
        let mut last = String::from("none");
        while start.elapsed() < timeout {
            if self.vehicle.armed {
                return Ok(());
            }
            let n_text = self.vehicle.statustexts.len();
            match self
                .command(
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    3,
                    Duration::from_secs(1),
                )
                .await
            {
                Ok(MavResult::MAV_RESULT_ACCEPTED) => {
                    let t = Instant::now();
                    while t.elapsed() < Duration::from_secs(3) {
                        if self.vehicle.armed {
                            info!("armed");
                            return Ok(());
                        }
                        self.recv(Duration::from_millis(100)).await?;
                    }
                    last = "accepted, but no HEARTBEAT showed it armed".into();
                }
                Ok(r) => {
                    self.pump_for(Duration::from_millis(300)).await?;
                    let why = self.vehicle.statustexts
                        [n_text.min(self.vehicle.statustexts.len())..]
                        .iter()
                        .map(|s| s.text.clone())
                        .collect::<Vec<_>>()
                        .join("; ");
                    last = if why.is_empty() {
                        format!("{r:?}")
                    } else {
                        format!("{r:?} ({why})")
                    };
                    info!("arming refused: {last}; retrying");
                    self.pump_for(Duration::from_millis(700)).await?;
                }
                Err(LinkError::NoAck { .. }) => last = "no COMMAND_ACK".into(),
                Err(e) => return Err(e),
            }
        }
        Err(LinkError::Refused(format!(
            "vehicle refused to arm for {:.0} s (last answer: {last})",
            timeout.as_secs_f64()
        )))
    }

    /// Disarms; returns whether the vehicle acknowledged.
    pub async fn disarm(&mut self) -> Result<bool, LinkError> {
        match self
            .command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [0.0; 7],
                3,
                Duration::from_millis(700),
            )
            .await
        {
            Ok(MavResult::MAV_RESULT_ACCEPTED) => Ok(true),
            Ok(r) => {
                warn!("disarm answered {r:?}");
                Ok(false)
            }
            Err(LinkError::NoAck { .. }) => Ok(false),
            Err(e) => Err(e),
        }
    }
}
