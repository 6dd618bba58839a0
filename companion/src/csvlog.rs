//! control.csv: one row per control step, units in the column names, per-axis columns
//! `_surge`/`_sway` in the body frame; positions `x_m`, `y_m` in the vehicle's local NED
//! frame (x north, y east).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// Everything logged about one control step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ControlRecord {
    /// Vehicle time since the mission started, seconds.
    pub t_s: f64,
    pub time_boot_ms: u32,
    pub x_m: f64,
    pub y_m: f64,
    pub z_m: f64,
    pub vx_mps: f64,
    pub vy_mps: f64,
    pub yaw_rad: f64,
    pub target_x_m: f64,
    pub target_y_m: f64,
    pub target_vx_mps: f64,
    pub target_vy_mps: f64,
    pub waypoint_index: usize,
    pub funnel_reset: bool,
    /// Seconds since the funnel was last (re)initialised.
    pub t_funnel_s: f64,
    pub e_m: [f64; 2],
    pub rho_p_m: [f64; 2],
    pub rho_v_mps: [f64; 2],
    pub xi_p: [f64; 2],
    pub xi_v: [f64; 2],
    pub v_d_mps: [f64; 2],
    pub v_mod_mps: [f64; 2],
    pub tau: [f64; 2],
    pub tau_sat: [f64; 2],
    pub funnel_broken_p: [bool; 2],
    /// What the vehicle was sent (MANUAL_CONTROL x/y, or RC µs).
    pub sent: [i32; 2],
    pub pilot_gain: f64,
}

const HEADER: &str = "t_s,time_boot_ms,x_m,y_m,z_m,vx_mps,vy_mps,yaw_rad,target_x_m,target_y_m,\
target_vx_mps,target_vy_mps,waypoint_index,funnel_reset,t_funnel_s,\
e_surge_m,e_sway_m,rho_p_surge_m,rho_p_sway_m,rho_v_surge_mps,rho_v_sway_mps,\
xi_p_surge,xi_p_sway,xi_v_surge,xi_v_sway,v_d_surge_mps,v_d_sway_mps,\
v_mod_surge_mps,v_mod_sway_mps,tau_surge,tau_sway,tau_sat_surge,tau_sat_sway,\
funnel_broken_surge,funnel_broken_sway,sent_surge,sent_sway,pilot_gain";

pub struct ControlCsv {
    out: BufWriter<File>,
    rows: u64,
}

impl ControlCsv {
    pub fn create(path: &Path) -> std::io::Result<ControlCsv> {
        let mut out = BufWriter::new(File::create(path)?);
        writeln!(out, "{HEADER}")?;
        Ok(ControlCsv { out, rows: 0 })
    }

    pub fn header() -> &'static str {
        HEADER
    }

    pub fn write(&mut self, r: &ControlRecord) -> std::io::Result<()> {
        let b = |v: bool| if v { 1 } else { 0 };
        writeln!(
            self.out,
            "{:.3},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.5},{:.4},{:.4},{:.4},{:.4},{},{},{:.3},\
             {:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{:.6},{:.6},{:.6},{:.6},{:.5},{:.5},{:.5},{:.5},\
             {:.5},{:.5},{:.5},{:.5},{},{},{},{},{:.3}",
            r.t_s,
            r.time_boot_ms,
            r.x_m,
            r.y_m,
            r.z_m,
            r.vx_mps,
            r.vy_mps,
            r.yaw_rad,
            r.target_x_m,
            r.target_y_m,
            r.target_vx_mps,
            r.target_vy_mps,
            r.waypoint_index,
            b(r.funnel_reset),
            r.t_funnel_s,
            r.e_m[0],
            r.e_m[1],
            r.rho_p_m[0],
            r.rho_p_m[1],
            r.rho_v_mps[0],
            r.rho_v_mps[1],
            r.xi_p[0],
            r.xi_p[1],
            r.xi_v[0],
            r.xi_v[1],
            r.v_d_mps[0],
            r.v_d_mps[1],
            r.v_mod_mps[0],
            r.v_mod_mps[1],
            r.tau[0],
            r.tau[1],
            r.tau_sat[0],
            r.tau_sat[1],
            b(r.funnel_broken_p[0]),
            b(r.funnel_broken_p[1]),
            r.sent[0],
            r.sent[1],
            r.pilot_gain
        )?;
        self.rows += 1;
        Ok(())
    }

    pub fn rows(&self) -> u64 {
        self.rows
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.out.flush()
    }
}

impl Drop for ControlCsv {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_row_has_as_many_fields_as_the_header() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.csv");
        {
            let mut c = ControlCsv::create(&p).unwrap();
            c.write(&ControlRecord {
                x_m: 1.5,
                tau_sat: [0.3, -0.5],
                ..Default::default()
            })
            .unwrap();
        }
        let text = std::fs::read_to_string(&p).unwrap();
        let lines: Vec<_> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        let header: Vec<_> = lines[0].split(',').collect();
        let row: Vec<_> = lines[1].split(',').collect();
        assert_eq!(header.len(), row.len());
        assert!(header.contains(&"x_m") && header.contains(&"y_m"));
        let xi = header.iter().position(|h| *h == "x_m").unwrap();
        assert_eq!(row[xi].parse::<f64>().unwrap(), 1.5);
        let ti = header.iter().position(|h| *h == "tau_sat_sway").unwrap();
        assert_eq!(row[ti].parse::<f64>().unwrap(), -0.5);
    }
}
