//! Shared fixtures for the end-to-end tests: where the workspace's binaries and the
//! pymavlink venv are, and the repository paths of params/ and shared/.
#![allow(dead_code)]

pub mod cdp;
pub mod pyemu;
pub mod sitl_client;
pub mod web;

use std::path::{Path, PathBuf};
use std::process::Command;

/// Repository root (the workspace folder).
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// Path of `params/<rel>`.
pub fn params(rel: &str) -> PathBuf {
    repo_root().join("params").join(rel)
}

/// Path of `../shared/<rel>` beside the checkout.
pub fn shared(rel: &str) -> PathBuf {
    repo_root().parent().unwrap().join("shared").join(rel)
}

/// Path of a workspace binary (`planner`, `vehicle-emu`, `companion`) in the same target
/// profile as this test, built on demand so that `cargo test` alone is enough.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("current_exe");
    // target/<profile>/deps/<test>-<hash>
    let profile_dir = exe.parent().unwrap().parent().unwrap().to_path_buf();
    let path = profile_dir.join(name);
    if !path.exists() {
        // Each binary lives in the package of the same name, but the relay.
        let package = match name {
            "subsweep-relay" => "faultrelay",
            n => n,
        };
        let mut cmd = Command::new(env!("CARGO"));
        cmd.args(["build", "-p", package, "--bin", name]);
        if profile_dir.file_name().and_then(|s| s.to_str()) == Some("release") {
            cmd.arg("--release");
        }
        let status = cmd.current_dir(repo_root()).status().expect("cargo build");
        assert!(status.success(), "building {name} failed");
    }
    path
}

/// The Python with pymavlink: `$SUBSWEEP_PYTHON`, else `.venv/bin/python` (created by
/// `scripts/setup-python` if missing).
pub fn python() -> PathBuf {
    if let Ok(p) = std::env::var("SUBSWEEP_PYTHON") {
        return PathBuf::from(p);
    }
    let venv = repo_root().join(".venv/bin/python");
    if !venv.exists() {
        let status = Command::new(repo_root().join("scripts/setup-python"))
            .status()
            .expect("scripts/setup-python");
        assert!(status.success(), "scripts/setup-python failed");
    }
    venv
}

/// A free UDP port on loopback (bound then released).
pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Kills the child when dropped, so a failing test never leaves a process running.
pub struct ChildGuard(pub std::process::Child);

impl Drop for ChildGuard {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
