//! `[emulator]` of a mission file: the embedded emulator `companion mission` starts when no vehicle endpoint
//! is given (`[vehicle] connect`, `--connect`). Ignored when flying a real vehicle.

use crate::config::check;
use serde::{Deserialize, Serialize};

/// `[emulator]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmulatorSection {
    /// Simulated seconds per wall second when not in lockstep (`--no-lockstep`), in (0, 1e6]. Default 1:
    /// real time, as a vehicle would be. In lockstep (the default) the emulator runs as fast as the machine
    /// allows unless `--speedup`/`--realtime` paces it.
    pub speedup: f64,
    /// Water current, m/s, [north, east], at most `vehicle_emu::model::params::MAX_CURRENT_MPS` in
    /// magnitude. Default [0, 0] (`--current N,E`).
    pub current_ned_mps: [f64; 2],
    /// Extra endpoint the emulator also streams to, e.g. `udpout:127.0.0.1:14560` for MAVProxy or pymavlink
    /// watching; absent = none (`--emu-out`).
    pub extra_out: Option<String>,
}

impl Default for EmulatorSection {
    fn default() -> Self {
        EmulatorSection {
            speedup: 1.0,
            current_ned_mps: [0.0, 0.0],
            extra_out: None,
        }
    }
}

impl EmulatorSection {
    /// Checks the ranges in the field docs; names the key.
    pub fn validate(&self) -> Result<(), String> {
        check::positive_at_most("emulator", "speedup", self.speedup, 1e6, "")?;
        let [n, e] = self.current_ned_mps;
        let max = vehicle_emu::model::params::MAX_CURRENT_MPS;
        if !(n.is_finite() && e.is_finite() && n.hypot(e) <= max) {
            return Err(format!(
                "emulator.current_ned_mps = [{n}, {e}]: the emulator models currents of at most {max} m/s"
            ));
        }
        if let Some(x) = &self.extra_out {
            x.parse::<mavedge::Endpoint>()
                .map_err(|err| format!("emulator.extra_out = {x:?}: {err}"))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_name_the_key() {
        assert!(EmulatorSection::default().validate().is_ok());
        for (text, key) in [
            ("speedup = 0.0", "emulator.speedup"),
            ("current_ned_mps = [9.0, 0.0]", "emulator.current_ned_mps"),
            ("extra_out = \"nowhere\"", "emulator.extra_out"),
        ] {
            let e: EmulatorSection = toml::from_str(text).unwrap();
            let err = e.validate().unwrap_err();
            assert!(err.contains(key), "{text}: {err}");
        }
    }
}
