//! control.csv: one row per control step, units in the column names, per-axis columns `_surge`/`_sway` in the
//! body frame; positions `x_m`, `y_m` in the vehicle's local NED frame (x north, y east).
//!
//! The columns are the fields of one row struct, [`Row`], written and read by the `csv` crate through serde
//! (the header is the field names, each value's precision its field's `serialize_with`); [`ControlRecord`] is
//! the same row with its per-axis pairs as arrays, as the control step fills it, and converts to and from
//! [`Row`]. Reading goes by column name, so a file with its columns in another order or with more of them
//! still reads.
//!
//! The writer flushes at least once a second of wall time and every [`FLUSH_ROWS`] rows, and on drop (every
//! ending, a panic's unwinding included), so a crash loses at most the last second; [`read`] takes the file
//! back (a torn last line is dropped), so that `companion report RUN_DIR` can rebuild the report from it.

use serde::{Deserialize, Serialize, Serializer};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Rows between flushes at most (10 s of vehicle time at 20 Hz).
pub const FLUSH_ROWS: u64 = 200;
/// Wall time between flushes at most.
pub const FLUSH_PERIOD: Duration = Duration::from_secs(1);

/// Everything logged about one control step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(into = "Row", from = "Row")]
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
    /// The funnels were (re)initialised at this step: by the guidance (a new waypoint, a corner) or after an
    /// odometry gap or a failsafe resume.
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
    /// The saturation level the law flew at this step: τ_max, or less where the setpoint message cannot carry
    /// it at the vehicle's pilot gain (report.json `tau_max_effective`), full precision.
    pub tau_max: [f64; 2],
    /// |τ| reached `tau_max` on the axis at this step (the law's own decision, not re-derived).
    pub saturated: [bool; 2],
    /// The modified velocity error left its funnel ρ_v on the axis.
    pub funnel_broken_v: [bool; 2],
    /// The setpoint message could not carry the demand (a stick beyond ±1000) and it was clipped.
    pub clipped: bool,
}

/// One line of control.csv: one field a column, in file order, each with the precision it is written at.
/// The first 38 columns are those of the earlier files; the last 7 came with the rebuild that equals the live
/// report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Row {
    #[serde(serialize_with = "dp3")]
    pub t_s: f64,
    pub time_boot_ms: u32,
    #[serde(serialize_with = "dp4")]
    pub x_m: f64,
    #[serde(serialize_with = "dp4")]
    pub y_m: f64,
    #[serde(serialize_with = "dp4")]
    pub z_m: f64,
    #[serde(serialize_with = "dp4")]
    pub vx_mps: f64,
    #[serde(serialize_with = "dp4")]
    pub vy_mps: f64,
    #[serde(serialize_with = "dp5")]
    pub yaw_rad: f64,
    #[serde(serialize_with = "dp4")]
    pub target_x_m: f64,
    #[serde(serialize_with = "dp4")]
    pub target_y_m: f64,
    #[serde(serialize_with = "dp4")]
    pub target_vx_mps: f64,
    #[serde(serialize_with = "dp4")]
    pub target_vy_mps: f64,
    pub waypoint_index: usize,
    pub funnel_reset: u8,
    #[serde(serialize_with = "dp3")]
    pub t_funnel_s: f64,
    #[serde(serialize_with = "dp5")]
    pub e_surge_m: f64,
    #[serde(serialize_with = "dp5")]
    pub e_sway_m: f64,
    #[serde(serialize_with = "dp5")]
    pub rho_p_surge_m: f64,
    #[serde(serialize_with = "dp5")]
    pub rho_p_sway_m: f64,
    #[serde(serialize_with = "dp5")]
    pub rho_v_surge_mps: f64,
    #[serde(serialize_with = "dp5")]
    pub rho_v_sway_mps: f64,
    #[serde(serialize_with = "dp6")]
    pub xi_p_surge: f64,
    #[serde(serialize_with = "dp6")]
    pub xi_p_sway: f64,
    #[serde(serialize_with = "dp6")]
    pub xi_v_surge: f64,
    #[serde(serialize_with = "dp6")]
    pub xi_v_sway: f64,
    #[serde(serialize_with = "dp5")]
    pub v_d_surge_mps: f64,
    #[serde(serialize_with = "dp5")]
    pub v_d_sway_mps: f64,
    #[serde(serialize_with = "dp5")]
    pub v_mod_surge_mps: f64,
    #[serde(serialize_with = "dp5")]
    pub v_mod_sway_mps: f64,
    #[serde(serialize_with = "dp5")]
    pub tau_surge: f64,
    #[serde(serialize_with = "dp5")]
    pub tau_sway: f64,
    #[serde(serialize_with = "dp5")]
    pub tau_sat_surge: f64,
    #[serde(serialize_with = "dp5")]
    pub tau_sat_sway: f64,
    pub funnel_broken_surge: u8,
    pub funnel_broken_sway: u8,
    pub sent_surge: i32,
    pub sent_sway: i32,
    #[serde(serialize_with = "dp3")]
    pub pilot_gain: f64,
    pub tau_max_surge: f64,
    pub tau_max_sway: f64,
    pub saturated_surge: u8,
    pub saturated_sway: u8,
    pub velocity_funnel_broken_surge: u8,
    pub velocity_funnel_broken_sway: u8,
    pub clipped: u8,
}

fn fixed<S: Serializer>(v: f64, decimals: usize, s: S) -> Result<S::Ok, S::Error> {
    s.collect_str(&format_args!("{v:.decimals$}"))
}
fn dp3<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    fixed(*v, 3, s)
}
fn dp4<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    fixed(*v, 4, s)
}
fn dp5<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    fixed(*v, 5, s)
}
fn dp6<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    fixed(*v, 6, s)
}

impl From<ControlRecord> for Row {
    fn from(r: ControlRecord) -> Row {
        let b = |v: bool| v as u8;
        Row {
            t_s: r.t_s,
            time_boot_ms: r.time_boot_ms,
            x_m: r.x_m,
            y_m: r.y_m,
            z_m: r.z_m,
            vx_mps: r.vx_mps,
            vy_mps: r.vy_mps,
            yaw_rad: r.yaw_rad,
            target_x_m: r.target_x_m,
            target_y_m: r.target_y_m,
            target_vx_mps: r.target_vx_mps,
            target_vy_mps: r.target_vy_mps,
            waypoint_index: r.waypoint_index,
            funnel_reset: b(r.funnel_reset),
            t_funnel_s: r.t_funnel_s,
            e_surge_m: r.e_m[0],
            e_sway_m: r.e_m[1],
            rho_p_surge_m: r.rho_p_m[0],
            rho_p_sway_m: r.rho_p_m[1],
            rho_v_surge_mps: r.rho_v_mps[0],
            rho_v_sway_mps: r.rho_v_mps[1],
            xi_p_surge: r.xi_p[0],
            xi_p_sway: r.xi_p[1],
            xi_v_surge: r.xi_v[0],
            xi_v_sway: r.xi_v[1],
            v_d_surge_mps: r.v_d_mps[0],
            v_d_sway_mps: r.v_d_mps[1],
            v_mod_surge_mps: r.v_mod_mps[0],
            v_mod_sway_mps: r.v_mod_mps[1],
            tau_surge: r.tau[0],
            tau_sway: r.tau[1],
            tau_sat_surge: r.tau_sat[0],
            tau_sat_sway: r.tau_sat[1],
            funnel_broken_surge: b(r.funnel_broken_p[0]),
            funnel_broken_sway: b(r.funnel_broken_p[1]),
            sent_surge: r.sent[0],
            sent_sway: r.sent[1],
            pilot_gain: r.pilot_gain,
            tau_max_surge: r.tau_max[0],
            tau_max_sway: r.tau_max[1],
            saturated_surge: b(r.saturated[0]),
            saturated_sway: b(r.saturated[1]),
            velocity_funnel_broken_surge: b(r.funnel_broken_v[0]),
            velocity_funnel_broken_sway: b(r.funnel_broken_v[1]),
            clipped: b(r.clipped),
        }
    }
}

impl From<Row> for ControlRecord {
    fn from(r: Row) -> ControlRecord {
        let b = |v: u8| v != 0;
        ControlRecord {
            t_s: r.t_s,
            time_boot_ms: r.time_boot_ms,
            x_m: r.x_m,
            y_m: r.y_m,
            z_m: r.z_m,
            vx_mps: r.vx_mps,
            vy_mps: r.vy_mps,
            yaw_rad: r.yaw_rad,
            target_x_m: r.target_x_m,
            target_y_m: r.target_y_m,
            target_vx_mps: r.target_vx_mps,
            target_vy_mps: r.target_vy_mps,
            waypoint_index: r.waypoint_index,
            funnel_reset: b(r.funnel_reset),
            t_funnel_s: r.t_funnel_s,
            e_m: [r.e_surge_m, r.e_sway_m],
            rho_p_m: [r.rho_p_surge_m, r.rho_p_sway_m],
            rho_v_mps: [r.rho_v_surge_mps, r.rho_v_sway_mps],
            xi_p: [r.xi_p_surge, r.xi_p_sway],
            xi_v: [r.xi_v_surge, r.xi_v_sway],
            v_d_mps: [r.v_d_surge_mps, r.v_d_sway_mps],
            v_mod_mps: [r.v_mod_surge_mps, r.v_mod_sway_mps],
            tau: [r.tau_surge, r.tau_sway],
            tau_sat: [r.tau_sat_surge, r.tau_sat_sway],
            funnel_broken_p: [b(r.funnel_broken_surge), b(r.funnel_broken_sway)],
            sent: [r.sent_surge, r.sent_sway],
            pilot_gain: r.pilot_gain,
            tau_max: [r.tau_max_surge, r.tau_max_sway],
            saturated: [b(r.saturated_surge), b(r.saturated_sway)],
            funnel_broken_v: [
                b(r.velocity_funnel_broken_surge),
                b(r.velocity_funnel_broken_sway),
            ],
            clipped: b(r.clipped),
        }
    }
}

/// The column names, in file order: the header line.
pub fn columns() -> Vec<String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    // A header is written with the first record; the record itself is dropped below.
    let _ = w.serialize(Row::default());
    let bytes = w.into_inner().unwrap_or_default();
    let text = String::from_utf8_lossy(&bytes);
    text.lines()
        .next()
        .unwrap_or("")
        .split(',')
        .map(str::to_string)
        .collect()
}

/// The control.csv writer.
pub struct ControlCsv {
    out: csv::Writer<File>,
    rows: u64,
    unflushed_rows: u64,
    last_flush: Instant,
}

fn csv_io(e: csv::Error) -> std::io::Error {
    match e.into_kind() {
        csv::ErrorKind::Io(e) => e,
        other => std::io::Error::other(format!("{other:?}")),
    }
}

impl ControlCsv {
    /// Creates the file and writes its header at once (a run that never flies still has it).
    pub fn create(path: &Path) -> std::io::Result<ControlCsv> {
        let mut out = csv::WriterBuilder::new()
            .has_headers(false)
            .from_writer(File::create(path)?);
        out.write_record(columns()).map_err(csv_io)?;
        out.flush()?;
        Ok(ControlCsv {
            out,
            rows: 0,
            unflushed_rows: 0,
            last_flush: Instant::now(),
        })
    }

    pub fn write(&mut self, r: &ControlRecord) -> std::io::Result<()> {
        self.out.serialize(r).map_err(csv_io)?;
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
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: no header line")]
    Empty { path: PathBuf },
    #[error("{path}:{line}: {reason}")]
    Row {
        path: PathBuf,
        line: u64,
        reason: String,
    },
}

/// Reads control.csv back, by column name (so a file with more columns, or in another order, still reads).
/// The last line is dropped if it is torn (no newline: a crash mid-row); any other malformed line is an error
/// naming its line and column.
pub fn read(path: &Path) -> Result<Vec<ControlRecord>, ReadError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReadError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse(&text, path)
}

fn parse(text: &str, path: &Path) -> Result<Vec<ControlRecord>, ReadError> {
    // Every row is written whole with its newline: a last line without one is what a crash (or a buffer
    // flushed mid-row) left, and is dropped.
    let whole = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    if whole.trim().is_empty() {
        return Err(ReadError::Empty {
            path: path.to_path_buf(),
        });
    }
    let mut reader = csv::Reader::from_reader(whole.as_bytes());
    let mut rows = Vec::new();
    for r in reader.deserialize::<ControlRecord>() {
        rows.push(r.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line());
            ReadError::Row {
                path: path.to_path_buf(),
                line,
                reason: match e.kind() {
                    csv::ErrorKind::Deserialize { err, .. } => err.to_string(),
                    csv::ErrorKind::UnequalLengths {
                        expected_len, len, ..
                    } => format!("{len} fields, the header has {expected_len}"),
                    k => format!("{k:?}"),
                },
            }
        })?);
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(k: usize) -> ControlRecord {
        ControlRecord {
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
            tau_max: [0.291_234_567_8, 0.5],
            saturated: [true, false],
            funnel_broken_v: [k == 3, false],
            clipped: k == 4,
            ..Default::default()
        }
    }

    #[test]
    fn the_header_is_the_row_struct_and_every_row_has_as_many_fields() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.csv");
        {
            let mut c = ControlCsv::create(&p).unwrap();
            c.write(&rec(1)).unwrap();
        }
        let text = std::fs::read_to_string(&p).unwrap();
        let lines: Vec<_> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        let header: Vec<_> = lines[0].split(',').collect();
        let row: Vec<_> = lines[1].split(',').collect();
        assert_eq!(header.len(), 45);
        assert_eq!(header.len(), row.len());
        assert_eq!(header, columns());
        // The earlier files' 38 columns come first, in their order.
        assert_eq!(header[..3], ["t_s", "time_boot_ms", "x_m"]);
        assert_eq!(header[37], "pilot_gain");
        let at = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
        assert_eq!(at("x_m"), "1.2500");
        assert_eq!(at("tau_sat_sway"), "-0.10000");
        assert_eq!(at("funnel_reset"), "0");
        // The saturation level is kept whole: the rebuild compares τ with it.
        assert_eq!(at("tau_max_surge").parse::<f64>().unwrap(), 0.291_234_567_8);
    }

    /// What was written reads back (to the written precision), in any column order and with extra columns; a
    /// torn last line is dropped, a torn middle line is not.
    #[test]
    fn rows_read_back_and_a_torn_last_line_is_dropped() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.csv");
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
        assert!(err.contains(":3:") && err.contains("fields"), "{err}");
        // A value that is no number: named with its line.
        let bad = text.replacen("1.2500", "x", 1);
        std::fs::write(&p, bad).unwrap();
        let err = read(&p).unwrap_err().to_string();
        assert!(err.contains(":2:"), "{err}");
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
        // A column missing: named.
        let cut: String = text
            .lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string() + "\n")
            .collect();
        std::fs::write(&p, cut).unwrap();
        let err = read(&p).unwrap_err().to_string();
        assert!(err.contains("clipped"), "{err}");
        std::fs::write(&p, "").unwrap();
        assert!(matches!(read(&p), Err(ReadError::Empty { .. })));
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
