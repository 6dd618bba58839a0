//! The mission page's fixtures: a small plan, one HTTP/1.1 request, the SSE stream read
//! one update at a time, and the page's address from the companion's first line.

use super::{ChildGuard, bin, free_udp_port};
use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{ChildStdout, Command, Stdio};

/// A lockstep mission with its page: `vehicle-emu --lockstep --speedup S` and
/// `companion run --web` on [`small_plan`], the page's address and token read from the
/// companion's first line. The emulator and the folder live as long as this does.
pub struct PageMission {
    pub out: PathBuf,
    pub addr: SocketAddr,
    pub token: String,
    pub comp: ChildGuard,
    pub stdout: BufReader<ChildStdout>,
    _emu: ChildGuard,
    _dir: tempfile::TempDir,
}

/// Starts a [`PageMission`] with the emulator at `speedup`.
pub fn start_page_mission(speedup: &str) -> PageMission {
    let dir = tempfile::tempdir().unwrap();
    let plan = small_plan(dir.path());
    let out = dir.path().join("run");
    let port = free_udp_port();
    let emu = ChildGuard(
        Command::new(bin("vehicle-emu"))
            .args(["--out", &format!("udpout:127.0.0.1:{port}"), "--lockstep"])
            .args(["--speedup", speedup])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let mut comp = ChildGuard(
        Command::new(bin("companion"))
            .args(["run", "--plan"])
            .arg(&plan)
            .args(["--connect", &format!("udpin:127.0.0.1:{port}")])
            .args(["--web", "127.0.0.1:0", "--quiet", "--max-time", "600"])
            .arg("--out")
            .arg(&out)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let mut stdout = BufReader::new(comp.0.stdout.take().unwrap());
    let mut first = String::new();
    stdout.read_line(&mut first).unwrap();
    let (addr, token) = page_address(&first);
    assert_eq!(token.len(), 32, "{first:?}");
    PageMission {
        out,
        addr,
        token,
        comp,
        stdout,
        _emu: emu,
        _dir: dir,
    }
}

/// Three 6 m sweeps 1 m apart, as plan.json.
pub fn small_plan(dir: &Path) -> PathBuf {
    let path = [
        [0.5, 0.5],
        [6.5, 0.5],
        [6.5, 1.5],
        [0.5, 1.5],
        [0.5, 2.5],
        [6.5, 2.5],
    ];
    let plan = serde_json::json!({
        "workspace": {"name": "small", "footprint_m": 1.0,
            "boundary": [[0.0, 0.0], [7.0, 0.0], [7.0, 3.0], [0.0, 3.0]], "obstacles": []},
        "decomposition": "none", "transitions": "straight", "num_sweeps": 3, "num_turns": 2,
        "sweep_length_m": 18.0, "transition_length_m": 2.0, "path_length_m": 20.0,
        "path": path, "legs": [], "cells": [], "sweeps": [], "planned_coverage": 1.0,
        "transitions_leaving_free_water": 0, "closed": false, "timings_ms": {}
    });
    let p = dir.join("plan.json");
    std::fs::write(&p, serde_json::to_string(&plan).unwrap()).unwrap();
    p
}

/// One HTTP/1.1 request, `Connection: close`: (status, headers, body).
pub fn http(
    addr: SocketAddr,
    method: &str,
    path: &str,
    token: Option<&str>,
) -> (u16, String, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    let auth = token
        .map(|t| format!("Authorization: Bearer {t}\r\n"))
        .unwrap_or_default();
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\n{auth}Content-Length: 0\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut raw = String::new();
    s.read_to_string(&mut raw).unwrap();
    let (head, body) = raw.split_once("\r\n\r\n").unwrap_or((&raw, ""));
    let code = head.split(' ').nth(1).unwrap().parse().unwrap();
    (code, head.to_string(), body.to_string())
}

/// The page's SSE stream, one update (a `data:` line) at a time.
pub struct Events(BufReader<TcpStream>);

impl Events {
    pub fn open(addr: SocketAddr) -> Self {
        let mut s = TcpStream::connect(addr).unwrap();
        write!(
            s,
            "GET /api/events HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n\r\n"
        )
        .unwrap();
        Events(BufReader::new(s))
    }

    /// The next update; None when the server closed the stream.
    pub fn next(&mut self) -> Option<Value> {
        let mut line = String::new();
        loop {
            line.clear();
            if self.0.read_line(&mut line).ok()? == 0 {
                return None;
            }
            // Chunked transfer: the data lines are whole inside the chunks axum writes.
            if let Some(d) = line.trim_end().strip_prefix("data: ") {
                return serde_json::from_str(d).ok();
            }
        }
    }

    /// Updates until `f` holds (at most `n`), the track points as they came.
    pub fn until(&mut self, n: usize, track: &mut Vec<Value>, f: impl Fn(&Value) -> bool) -> Value {
        for _ in 0..n {
            let u = self.next().expect("the stream ended");
            let from = u["track_from"].as_u64().unwrap() as usize;
            assert_eq!(
                from,
                track.len(),
                "the stream sends each track point once, in order"
            );
            track.extend(u["track"].as_array().unwrap().iter().cloned());
            if f(&u) {
                return u;
            }
        }
        panic!("no such update in {n}");
    }
}

pub fn pose(u: &Value) -> [f64; 2] {
    [
        u["pose"][0].as_f64().unwrap(),
        u["pose"][1].as_f64().unwrap(),
    ]
}

/// The page's address and token from the companion's first line on stdout,
/// "mission page: http://ADDR:PORT/  token: HEX" (the token empty for a finished run's).
pub fn page_address(first: &str) -> (SocketAddr, String) {
    let addr: SocketAddr = first
        .split("http://")
        .nth(1)
        .and_then(|r| r.split('/').next())
        .unwrap_or_else(|| panic!("{first:?}"))
        .parse()
        .unwrap_or_else(|e| panic!("{first:?}: {e}"));
    let token = first
        .split_once("token: ")
        .map(|(_, t)| t.trim().to_string())
        .unwrap_or_default();
    (addr, token)
}
