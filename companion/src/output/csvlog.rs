//! control.csv: one row per control step, units in the column names, per-axis columns
//! `_surge`/`_sway` in the body frame; positions `x_m`, `y_m` in the vehicle's local NED
//! frame (x north, y east).
//!
//! The writer flushes at least once a second of wall time and every [`FLUSH_ROWS`] rows,
//! and on drop (every ending, a panic's unwinding included), so a crash loses at most
//! the last second; [`read`] takes the file back (a torn last line is dropped), so that
//! `companion report RUN_DIR` can rebuild the report from it.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::{Duration, Instant};

/// Rows between flushes at most (10 s of vehicle time at 20 Hz).
pub const FLUSH_ROWS: u64 = 200;
/// Wall time between flushes at most.
pub const FLUSH_PERIOD: Duration = Duration::from_secs(1);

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
    unflushed_rows: u64,
    last_flush: Instant,
}

impl ControlCsv {
    pub fn create(path: &Path) -> std::io::Result<ControlCsv> {
        let mut out = BufWriter::new(File::create(path)?);
        writeln!(out, "{HEADER}")?;
        out.flush()?;
        Ok(ControlCsv {
            out,
            rows: 0,
            unflushed_rows: 0,
            last_flush: Instant::now(),
        })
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
        self.unflushed_rows += 1;
        if self.unflushed_rows >= FLUSH_ROWS || self.last_flush.elapsed() >= FLUSH_PERIOD {
            self.flush()?;
        }
        Ok(())
    }

    pub fn rows(&self) -> u64 {
        self.rows
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.unflushed_rows = 0;
        self.last_flush = Instant::now();
        self.out.flush()
    }
}

impl Drop for ControlCsv {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}

/// Why control.csv could not be read back.
#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: std::path::PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: no header line")]
    Empty { path: std::path::PathBuf },
    #[error("{path}: the header has no column {column}")]
    MissingColumn {
        path: std::path::PathBuf,
        column: &'static str,
    },
    #[error("{path}:{line}: {reason}")]
    Row {
        path: std::path::PathBuf,
        line: usize,
        reason: String,
    },
}

/// Reads control.csv back, by column name (so a file with more columns still reads).
/// The last line is dropped if it is torn (no newline: a crash mid-row); any other
/// malformed line is an error.
pub fn read(path: &Path) -> Result<Vec<ControlRecord>, ReadError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text, path)
}

fn parse(text: &str, path: &Path) -> Result<Vec<ControlRecord>, ReadError> {
    let mut lines = text.split_inclusive('\n').enumerate();
    let header = lines
        .next()
        .map(|(_, l)| l.trim_end())
        .filter(|l| !l.is_empty())
        .ok_or_else(|| ReadError::Empty {
            path: path.to_path_buf(),
        })?;
    let names: Vec<&str> = header.split(',').collect();
    let col = |c: &'static str| {
        names
            .iter()
            .position(|n| *n == c)
            .ok_or(ReadError::MissingColumn {
                path: path.to_path_buf(),
                column: c,
            })
    };
    let mut idx = [0usize; COLUMNS.len()];
    for (i, c) in COLUMNS.iter().enumerate() {
        idx[i] = col(c)?;
    }
    let mut rows = Vec::new();
    let mut lines = lines.peekable();
    while let Some((n, raw)) = lines.next() {
        // Every row is written whole with its newline: a last line without one is what
        // a crash (or a buffer flushed mid-row) left, and is dropped.
        if lines.peek().is_none() && !raw.ends_with('\n') {
            break;
        }
        let line = raw.trim_end();
        if line.is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        let parsed = if fields.len() < names.len() {
            Err(format!(
                "{} fields, the header has {}",
                fields.len(),
                names.len()
            ))
        } else {
            record(&fields, &idx)
        };
        rows.push(parsed.map_err(|reason| ReadError::Row {
            path: path.to_path_buf(),
            line: n + 1,
            reason,
        })?);
    }
    Ok(rows)
}

/// The columns [`read`] needs, in the order [`record`] takes them.
const COLUMNS: [&str; 38] = [
    "t_s",
    "time_boot_ms",
    "x_m",
    "y_m",
    "z_m",
    "vx_mps",
    "vy_mps",
    "yaw_rad",
    "target_x_m",
    "target_y_m",
    "target_vx_mps",
    "target_vy_mps",
    "waypoint_index",
    "funnel_reset",
    "t_funnel_s",
    "e_surge_m",
    "e_sway_m",
    "rho_p_surge_m",
    "rho_p_sway_m",
    "rho_v_surge_mps",
    "rho_v_sway_mps",
    "xi_p_surge",
    "xi_p_sway",
    "xi_v_surge",
    "xi_v_sway",
    "v_d_surge_mps",
    "v_d_sway_mps",
    "v_mod_surge_mps",
    "v_mod_sway_mps",
    "tau_surge",
    "tau_sway",
    "tau_sat_surge",
    "tau_sat_sway",
    "funnel_broken_surge",
    "funnel_broken_sway",
    "sent_surge",
    "sent_sway",
    "pilot_gain",
];

/// The fields of one row, taken in [`COLUMNS`] order.
struct Cursor<'a> {
    fields: &'a [&'a str],
    idx: &'a [usize; COLUMNS.len()],
    k: usize,
}

impl Cursor<'_> {
    fn parse<T: std::str::FromStr>(&mut self) -> Result<T, String>
    where
        T::Err: std::fmt::Display,
    {
        let (c, v) = (COLUMNS[self.k], self.fields[self.idx[self.k]]);
        self.k += 1;
        v.parse::<T>().map_err(|e| format!("{c} = {v:?}: {e}"))
    }
    fn pair(&mut self) -> Result<[f64; 2], String> {
        Ok([self.parse()?, self.parse()?])
    }
    fn flag(&mut self) -> Result<bool, String> {
        Ok(self.parse::<u8>()? != 0)
    }
    fn flags(&mut self) -> Result<[bool; 2], String> {
        Ok([self.flag()?, self.flag()?])
    }
}

fn record(fields: &[&str], idx: &[usize; COLUMNS.len()]) -> Result<ControlRecord, String> {
    let mut c = Cursor { fields, idx, k: 0 };
    // Struct fields are evaluated in the order written: the order of COLUMNS.
    Ok(ControlRecord {
        t_s: c.parse()?,
        time_boot_ms: c.parse()?,
        x_m: c.parse()?,
        y_m: c.parse()?,
        z_m: c.parse()?,
        vx_mps: c.parse()?,
        vy_mps: c.parse()?,
        yaw_rad: c.parse()?,
        target_x_m: c.parse()?,
        target_y_m: c.parse()?,
        target_vx_mps: c.parse()?,
        target_vy_mps: c.parse()?,
        waypoint_index: c.parse()?,
        funnel_reset: c.flag()?,
        t_funnel_s: c.parse()?,
        e_m: c.pair()?,
        rho_p_m: c.pair()?,
        rho_v_mps: c.pair()?,
        xi_p: c.pair()?,
        xi_v: c.pair()?,
        v_d_mps: c.pair()?,
        v_mod_mps: c.pair()?,
        tau: c.pair()?,
        tau_sat: c.pair()?,
        funnel_broken_p: c.flags()?,
        sent: [c.parse()?, c.parse()?],
        pilot_gain: c.parse()?,
    })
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

    /// What was written reads back (to the written precision), in any column order
    /// and with extra columns; a torn last line is dropped, a torn middle line is not.
    #[test]
    fn rows_read_back_and_a_torn_last_line_is_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.csv");
        let rec = |k: usize| ControlRecord {
            t_s: 0.25 * k as f64,
            time_boot_ms: 1000 + 50 * k as u32,
            x_m: 1.25,
            y_m: -3.5,
            waypoint_index: k / 3,
            funnel_reset: k == 0,
            e_m: [0.01, -0.02],
            rho_p_m: [0.5, 0.25],
            tau: [0.7, -0.1],
            tau_sat: [0.5, -0.1],
            funnel_broken_p: [false, k == 2],
            sent: [312, -25],
            pilot_gain: 0.5,
            ..Default::default()
        };
        {
            let mut c = ControlCsv::create(&p).unwrap();
            for k in 0..5 {
                c.write(&rec(k)).unwrap();
            }
        }
        let rows = read(&p).unwrap();
        assert_eq!(rows.len(), 5);
        for (k, r) in rows.iter().enumerate() {
            assert_eq!(*r, rec(k), "row {k}");
        }
        // A crash mid-write: the last line cut short.
        let text = std::fs::read_to_string(&p).unwrap();
        let torn = &text[..text.len() - 20];
        std::fs::write(&p, torn).unwrap();
        assert_eq!(read(&p).unwrap().len(), 4);
        // Cut inside a middle line: an error that names the line.
        let mut lines: Vec<&str> = text.lines().collect();
        let short = &lines[2][..10];
        lines[2] = short;
        std::fs::write(&p, lines.join("\n") + "\n").unwrap();
        let err = read(&p).unwrap_err().to_string();
        assert!(err.contains(":3:"), "{err}");
        // Columns reordered, one more column: read by name.
        let rows: Vec<Vec<&str>> = text.lines().map(|l| l.split(',').collect()).collect();
        let mut out = String::new();
        for r in &rows {
            let mut v: Vec<&str> = r.iter().rev().copied().collect();
            v.push(if out.is_empty() { "extra" } else { "7" });
            out.push_str(&v.join(","));
            out.push('\n');
        }
        std::fs::write(&p, out).unwrap();
        let back = read(&p).unwrap();
        assert_eq!(back.len(), 5);
        assert_eq!(back[2], rec(2));
    }

    /// Rows reach the file while the writer is still open: at most FLUSH_ROWS are held.
    #[test]
    fn rows_are_flushed_while_flying() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.csv");
        let mut c = ControlCsv::create(&p).unwrap();
        for _ in 0..(FLUSH_ROWS + 10) {
            c.write(&ControlRecord::default()).unwrap();
        }
        let on_disk = read(&p).unwrap().len() as u64;
        assert!(on_disk >= FLUSH_ROWS, "{on_disk} rows on disk");
        std::mem::forget(c); // as kill -9 would: no drop, no final flush
        assert!(read(&p).unwrap().len() as u64 >= FLUSH_ROWS);
    }
}
