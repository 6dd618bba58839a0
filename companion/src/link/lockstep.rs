//! Lockstep with our emulator, announced in standard MAVLink.
//!
//! The emulator exposes its simulator settings as `SIM_*` parameters, as ArduPilot SITL
//! does (`SIM_SPEEDUP`, …); one of them, `SIM_LOCKSTEP`, stops simulated time at each
//! LOCAL_POSITION_NED it sends to its lockstep client until that client's setpoint for the
//! sample arrives. [`announce`] asks for the parameter with PARAM_REQUEST_READ; only if the
//! vehicle answers with its PARAM_VALUE does it PARAM_SET it to 1, which makes us the
//! client, and then the link answers every sample with exactly one setpoint
//! ([`crate::link::Link::set_lockstep`]). A real BlueROV2 or ArduSub SITL has no such
//! parameter and does not answer (ArduPilot 4.5 stays silent on an unknown name; newer
//! versions send PARAM_ERROR): the companion then flies as it always has.

use crate::link::{Link, LinkError, SetpointKind};
use mavlink::dialects::ardupilotmega::{
    MavMessage, MavParamType, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA, PARAM_VALUE_DATA,
};
use std::time::Duration;
use tokio::time::Instant;
use tracing::{debug, info};

/// The emulator's lockstep parameter (vehicle_emu::autopilot::param_table).
pub const PARAM: &str = "SIM_LOCKSTEP";

/// Requests sent before concluding that the vehicle has no such parameter, and the wall
/// time each waits: lockstep only exists on loopback, where the emulator answers in
/// microseconds, so a real vehicle costs half a second at start and no more.
const ATTEMPTS: u32 = 2;
const WAIT_EACH: Duration = Duration::from_millis(250);

/// Announces us as the lockstep client if the vehicle has `SIM_LOCKSTEP`, and switches the
/// link to answering each sample with a setpoint of `kind`. Returns whether lockstep is on.
/// Call once, after the vehicle's first HEARTBEAT and before asking for its streams.
pub async fn announce(link: &mut Link, kind: SetpointKind) -> Result<bool, LinkError> {
    let (target_system, target_component) = (
        link.vehicle.sysid.unwrap_or(1),
        link.vehicle.compid.unwrap_or(1),
    );
    let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system,
        target_component,
        param_id: PARAM.into(),
    });
    if exchange(link, &read, |_| true).await?.is_none() {
        debug!("the vehicle has no {PARAM} parameter: no lockstep");
        return Ok(false);
    }
    let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 1.0,
        target_system,
        target_component,
        param_id: PARAM.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_INT8,
    });
    match exchange(link, &set, |v| v.param_value == 1.0).await? {
        Some(_) => {
            link.set_lockstep(Some(kind));
            info!("lockstep with the emulator: its time advances with our setpoints");
            Ok(true)
        }
        None => {
            debug!("the vehicle did not accept {PARAM} = 1: no lockstep");
            Ok(false)
        }
    }
}

/// Sends `msg` until the vehicle answers with a PARAM_VALUE of [`PARAM`] that satisfies
/// `accept`, at most [`ATTEMPTS`] times.
async fn exchange(
    link: &mut Link,
    msg: &MavMessage,
    accept: impl Fn(&PARAM_VALUE_DATA) -> bool,
) -> Result<Option<PARAM_VALUE_DATA>, LinkError> {
    let vehicle = link.vehicle.sysid.map(u32::from);
    for _ in 0..ATTEMPTS {
        link.send(msg).await?;
        let end = Instant::now() + WAIT_EACH;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            if let Some((h, MavMessage::PARAM_VALUE(v))) = link.recv(left).await?
                && Some(h.system_id) == vehicle
                && v.param_id.to_str().map(str::trim) == Ok(PARAM)
                && accept(&v)
            {
                return Ok(Some(v));
            }
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::{Endpoint, LinkConfig};

    /// Against our emulator: the parameter answers, we become its client and the link
    /// answers samples. Against a vehicle without it (the fake ArduSub of the testkit has
    /// no SIM_LOCKSTEP), nothing changes.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn announces_to_the_emulator_and_not_to_a_vehicle_without_the_parameter() {
        let cfg = vehicle_emu::server::EmuConfig {
            endpoints: vec!["udpin:127.0.0.1:0".parse().unwrap()],
            speedup: f64::INFINITY,
            lockstep: true,
            unix_time_from_wall_clock: false,
            ..Default::default()
        };
        let emu = tokio::task::spawn_blocking(move || vehicle_emu::server::spawn(cfg))
            .await
            .unwrap()
            .unwrap();
        let mut link = Link::open(
            Endpoint::udpout(emu.local_addrs[0]),
            LinkConfig::default(),
            None,
        )
        .await
        .unwrap();
        link.wait_vehicle(Duration::from_secs(5)).await.unwrap();
        assert!(!link.in_lockstep());
        assert!(
            announce(&mut link, SetpointKind::ManualControl)
                .await
                .unwrap()
        );
        assert!(link.in_lockstep());
        // Time waits for us at boot no longer: it reaches the first position samples, each
        // held until the link's answer, and moves on.
        let t = Instant::now();
        while link.vehicle.odometry_count < 10 {
            assert!(t.elapsed() < Duration::from_secs(20), "no samples");
            link.recv(Duration::from_millis(100)).await.unwrap();
        }
        drop(link);
        let s = tokio::task::spawn_blocking(move || emu.stop())
            .await
            .unwrap()
            .unwrap();
        assert!(s.lockstep_holds >= 10, "{s:?}");

        let port = std::net::UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap();
        let v = crate::testkit::spawn(
            crate::testkit::FakeVehicleConfig {
                speedup: 10.0,
                ..Default::default()
            },
            port,
        )
        .await;
        let mut link = Link::open(Endpoint::udpin(port), LinkConfig::default(), None)
            .await
            .unwrap();
        link.wait_vehicle(Duration::from_secs(5)).await.unwrap();
        assert!(
            !announce(&mut link, SetpointKind::ManualControl)
                .await
                .unwrap()
        );
        assert!(!link.in_lockstep());
        v.stop.store(true, std::sync::atomic::Ordering::SeqCst);
    }
}
