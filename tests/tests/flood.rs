//! A flood at the `vehicle-emu` binary: its resident memory stays bounded, requests are not
//! amplified, strangers are ignored, and the peer is still answered afterwards.
//!
//! The GCS (locked peer) and a stranger send as fast as they can for `FLOOD_SECONDS`
//! (default 3): random junk, truncated frames, PARAM_REQUEST_LIST, PARAM_REQUEST_READ and
//! REQUEST_MESSAGE, MANUAL_CONTROL. The figures are printed; a longer run:
//!
//! ```text
//! FLOOD_SECONDS=20 cargo test --release -p subsweep-tests --test flood -- --nocapture
//! ```

mod common;

use common::{ChildGuard, bin, free_udp_port};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::*;
use serde_json::Value;
use std::io::Read;
use std::net::UdpSocket;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn vm_rss_kib(pid: u32) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("/proc status");
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .expect("VmRSS")
}

fn frame(m: &MavMessage) -> Vec<u8> {
    let mut b = Vec::new();
    let h = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    mavlink::write_v2_msg(&mut b, h, m).unwrap();
    b
}

#[test]
fn flood_keeps_memory_bounded_and_the_peer_answered() {
    let secs: f64 = std::env::var("FLOOD_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(3.0);
    let port = free_udp_port();
    let speedup = 5.0;
    // Long enough for boot, the flood and the check after it, with room for a loaded
    // machine (a slow start must not end the emulator before the check); then it prints
    // its summary.
    let duration = (secs + 14.0) * speedup;
    let mut emu = Command::new(bin("vehicle-emu"))
        .args(["--out", &format!("udpin:127.0.0.1:{port}")])
        .args(["--speedup", &speedup.to_string()])
        .args(["--duration", &duration.to_string()])
        .env("RUST_LOG", "error")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("start vehicle-emu");
    let mut emu_out = emu.stdout.take().unwrap();
    let pid = emu.id();
    let emu = ChildGuard(emu);
    let at = format!("127.0.0.1:{port}");
    let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    gcs.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let hb = frame(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
    // Take the lock, and see the emulator answer.
    let t0 = Instant::now();
    let mut buf = [0u8; 4096];
    loop {
        gcs.send_to(&hb, &at).unwrap();
        if gcs.recv_from(&mut buf).is_ok() {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "no answer from the emulator"
        );
    }
    std::thread::sleep(Duration::from_millis(500));
    let rss_before = vm_rss_kib(pid);
    gcs.set_nonblocking(true).unwrap();

    let list = frame(&MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    }));
    let read = frame(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: 0,
        target_system: 1,
        target_component: 1,
        param_id: "".into(),
    }));
    let request = frame(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
        param1: 148.0, // AUTOPILOT_VERSION
        target_system: 1,
        target_component: 1,
        ..Default::default()
    }));
    let manual = frame(&MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        z: 500,
        target: 1,
        ..Default::default()
    }));
    let truncated = list[..list.len() - 3].to_vec();
    let junk: Vec<u8> = (0..1400u32)
        .map(|i| (i.wrapping_mul(2654435761) >> 13) as u8)
        .collect();
    let kinds: [&[u8]; 6] = [&list, &read, &request, &manual, &truncated, &junk];
    let (mut sent, mut sent_bytes, mut sent_requests) = (0u64, 0u64, 0u64);
    let (mut got, mut got_bytes, mut param_values) = (0u64, 0u64, 0u64);
    let start = Instant::now();
    let mut rss_peak = rss_before;
    let mut k = 0usize;
    while start.elapsed().as_secs_f64() < secs {
        for _ in 0..64 {
            let kind = k % kinds.len();
            let from_stranger = k % 4 == 3;
            k += 1;
            let d = kinds[kind];
            let from = if from_stranger { &stranger } else { &gcs };
            if from.send_to(d, &at).is_ok() {
                sent += 1;
                sent_bytes += d.len() as u64;
                if kind <= 2 && !from_stranger {
                    sent_requests += 1;
                }
            }
        }
        while let Ok((n, _)) = gcs.recv_from(&mut buf) {
            got += 1;
            got_bytes += n as u64;
            if n > 10 && buf[0] == 0xFD && buf[7] == 22 && buf[8] == 0 {
                param_values += 1;
            }
        }
        if k % 65536 < 64 {
            rss_peak = rss_peak.max(vm_rss_kib(pid));
        }
    }
    let wall = start.elapsed().as_secs_f64();
    let rss_after = vm_rss_kib(pid);
    rss_peak = rss_peak.max(rss_after);
    // Afterwards the peer is still answered: a heartbeat and a parameter read.
    // Drop what queued up during the flood (for a bounded time: telemetry never stops).
    let drain_until = Instant::now() + Duration::from_millis(100);
    while Instant::now() < drain_until {
        let _ = gcs.recv_from(&mut buf);
    }
    gcs.set_nonblocking(false).unwrap();
    let mut answered = false;
    let t1 = Instant::now();
    while t1.elapsed() < Duration::from_secs(5) && !answered {
        gcs.send_to(&hb, &at).unwrap();
        gcs.send_to(&read, &at).unwrap();
        let until = Instant::now() + Duration::from_millis(200);
        while Instant::now() < until {
            if let Ok((n, _)) = gcs.recv_from(&mut buf)
                && n > 10
                && buf[0] == 0xFD
                && buf[7] == 22
            {
                answered = true;
                break;
            }
        }
    }
    let mut summary = String::new();
    emu_out.read_to_string(&mut summary).unwrap();
    let mut emu = emu;
    assert!(emu.0.wait().unwrap().success());
    let s: Value = serde_json::from_str(summary.trim()).expect("summary JSON");
    let t = &s["traffic"];
    eprintln!(
        "flood: {sent} datagrams in {wall:.1} s = {:.0} datagrams/s ({:.1} MB/s), \
         {got} datagrams back ({:.1} MB), {param_values} PARAM_VALUE; \
         VmRSS {rss_before} kB before, {rss_after} kB after, peak {rss_peak} kB; \
         emulator: datagrams_in {}, queue_dropped {}, foreign_peer {}, garbage {}, \
         messages_in {}; answered after: {answered}",
        sent as f64 / wall,
        sent_bytes as f64 / wall / 1e6,
        got_bytes as f64 / 1e6,
        t["datagrams_in"],
        t["queue_dropped"],
        t["foreign_peer"],
        t["garbage_datagrams"],
        t["messages_in"],
    );
    assert!(answered, "the peer is answered after the flood");
    assert!(
        rss_peak < rss_before + 32 * 1024,
        "resident memory {rss_before} → peak {rss_peak} kB"
    );
    assert!(t["foreign_peer"].as_u64().unwrap() > 0);
    // No amplification: the parameter list stream runs at 500 PARAM_VALUE per simulated
    // second at most, whatever the number of requests (reads add one per read, bounded
    // by 20 an instant), so the replies stay far below one table per request.
    let sim_s = wall * speedup;
    assert!(
        (param_values as f64) < sent_requests as f64 + 500.0 * sim_s + 100.0,
        "{param_values} PARAM_VALUE for {sent_requests} requests"
    );
}
