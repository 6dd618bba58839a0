//! GTSPLIB reader: a TSPLIB file with `GTSP_SETS` and a `GTSP_SET_SECTION`.
//!
//! Distances follow TSPLIB's rounding exactly (checked by re-scoring the known optimal
//! tours): EUC_2D `(int)(√(dx²+dy²) + 0.5)`, CEIL_2D `⌈√(dx²+dy²)⌉`, ATT the pseudo-Euclidean
//! rule, GEO with truncated degrees, `PI = 3.141592` and `RRR = 6378.388`, and EXPLICIT
//! matrices in the usual row/column/diagonal layouts. Tolerated quirks of the distributed
//! files: `KEY VALUE` without a colon, `KEY: VALUE`, trailing text after the type,
//! `EDGE_WEIGHT_FORMAT: FUNCTION` with a coordinate type, and numbers spread over lines.

use super::GtspInstance;
use std::path::Path;

/// A malformed file: what is wrong and on which line (1-based).
#[derive(Debug, thiserror::Error)]
pub enum TsplibError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("line {line}: {msg}")]
    Parse { line: usize, msg: String },
    /// Not a `source` of the error: its text is already in this one's, and `{:#}` would
    /// print it twice.
    #[error("{path}: {inner}")]
    InFile {
        path: String,
        inner: Box<TsplibError>,
    },
}

fn err<T>(line: usize, msg: impl Into<String>) -> Result<T, TsplibError> {
    Err(TsplibError::Parse {
        line,
        msg: msg.into(),
    })
}

/// Reads a GTSPLIB file; errors name the file and line.
pub fn read(path: &Path) -> Result<GtspInstance, TsplibError> {
    let text = std::fs::read_to_string(path).map_err(|source| TsplibError::Io {
        path: path.display().to_string(),
        source,
    })?;
    parse(&text).map_err(|e| TsplibError::InFile {
        path: path.display().to_string(),
        inner: Box::new(e),
    })
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum WeightType {
    Euc2d,
    Ceil2d,
    Att,
    Geo,
    Man2d,
    Max2d,
    Explicit,
}

/// Matrix layouts of EXPLICIT weights.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Format {
    Full,
    /// Entries (i, j) row by row, for j > i (`diag`: j ≥ i).
    Upper {
        diag: bool,
    },
    /// Entries (i, j) row by row, for j < i (`diag`: j ≤ i).
    Lower {
        diag: bool,
    },
}

/// Numbers of a data section, read across line breaks.
struct Tokens<'a> {
    lines: &'a [&'a str],
    /// Index of the next line to read.
    next_line: usize,
    current: std::str::SplitWhitespace<'a>,
    current_line: usize,
}

impl<'a> Tokens<'a> {
    fn new(lines: &'a [&'a str], first: usize) -> Self {
        Self {
            lines,
            next_line: first,
            current: "".split_whitespace(),
            current_line: first,
        }
    }

    /// Next token and its 1-based line; `what` names the expected item for errors.
    fn next(&mut self, what: &str) -> Result<(&'a str, usize), TsplibError> {
        loop {
            if let Some(t) = self.current.next() {
                return Ok((t, self.current_line + 1));
            }
            if self.next_line >= self.lines.len() {
                return err(
                    self.lines.len(),
                    format!("end of file while reading {what}"),
                );
            }
            let l = self.lines[self.next_line];
            if is_keyword_line(l) {
                return err(
                    self.next_line + 1,
                    format!("expected {what}, found `{}`", l.trim()),
                );
            }
            self.current = l.split_whitespace();
            self.current_line = self.next_line;
            self.next_line += 1;
        }
    }

    fn number(&mut self, what: &str) -> Result<f64, TsplibError> {
        let (t, line) = self.next(what)?;
        t.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .map_or_else(|| err(line, format!("expected {what}, found `{t}`")), Ok)
    }

    fn int(&mut self, what: &str) -> Result<(i64, usize), TsplibError> {
        let (t, line) = self.next(what)?;
        match t.parse::<i64>() {
            Ok(v) => Ok((v, line)),
            Err(_) => err(line, format!("expected {what} (an integer), found `{t}`")),
        }
    }

    /// Line index to continue header parsing from; rejects leftovers on the last line.
    fn finish(mut self) -> Result<usize, TsplibError> {
        if let Some(t) = self.current.next() {
            return err(
                self.current_line + 1,
                format!("unexpected `{t}` after the section's data"),
            );
        }
        Ok(self.next_line)
    }
}

/// True for a line that starts with a letter (a header key or a section name).
fn is_keyword_line(l: &str) -> bool {
    l.trim_start()
        .chars()
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic())
}

/// Splits `KEY : VALUE`, `KEY: VALUE`, `KEY VALUE` and `KEY`.
fn split_key(l: &str) -> (String, &str) {
    let l = l.trim();
    let end = l
        .find(|c: char| c == ':' || c.is_whitespace())
        .unwrap_or(l.len());
    let key = l[..end].to_ascii_uppercase();
    let rest = l[end..].trim_start();
    let rest = rest.strip_prefix(':').unwrap_or(rest).trim();
    (key, rest)
}

/// Parses the text of a GTSPLIB file.
pub fn parse(text: &str) -> Result<GtspInstance, TsplibError> {
    let lines: Vec<&str> = text.lines().collect();
    let mut name = String::new();
    let mut dim: Option<usize> = None;
    let mut sets: Option<usize> = None;
    let mut wtype: Option<(WeightType, usize)> = None;
    let mut format: Option<(Format, usize)> = None;
    let mut coords: Option<Vec<(f64, f64)>> = None;
    let mut weights: Option<Vec<f64>> = None;
    let mut clusters: Option<Vec<Vec<usize>>> = None;
    let mut i = 0;
    let need = |v: Option<usize>, key: &str, line: usize| -> Result<usize, TsplibError> {
        v.map_or_else(
            || err(line, format!("{key} must come before this section")),
            Ok,
        )
    };
    while i < lines.len() {
        let line = i + 1;
        let l = lines[i];
        i += 1;
        if l.trim().is_empty() {
            continue;
        }
        let (key, value) = split_key(l);
        match key.as_str() {
            "NAME" => name = value.to_string(),
            "COMMENT" | "NODE_COORD_TYPE" | "DISPLAY_DATA_TYPE" | "CAPACITY" => {}
            "TYPE" => {
                let t = value.split_whitespace().next().unwrap_or("");
                if !matches!(t, "GTSP" | "AGTSP") {
                    return err(line, format!("TYPE `{t}` is not GTSP or AGTSP"));
                }
            }
            "DIMENSION" => {
                let n = parse_count(value, "DIMENSION", line)?;
                if n > MAX_DIMENSION {
                    return err(
                        line,
                        format!(
                            "DIMENSION {n} is too large: its distance matrix would need {:.3e} bytes; \
                             at most {MAX_DIMENSION} nodes ({:.1} GiB)",
                            (n as f64).powi(2) * 8.0,
                            (MAX_DIMENSION as f64).powi(2) * 8.0 / (1u64 << 30) as f64
                        ),
                    );
                }
                dim = Some(n);
            }
            "GTSP_SETS" => {
                let m = parse_count(value, "GTSP_SETS", line)?;
                if let Some(n) = dim.filter(|&n| m > n) {
                    return err(
                        line,
                        format!("GTSP_SETS {m} exceeds DIMENSION {n}: a set needs a node"),
                    );
                }
                sets = Some(m);
            }
            "EDGE_WEIGHT_TYPE" => {
                let t = match value {
                    "EUC_2D" => WeightType::Euc2d,
                    "CEIL_2D" => WeightType::Ceil2d,
                    "ATT" => WeightType::Att,
                    "GEO" => WeightType::Geo,
                    "MAN_2D" => WeightType::Man2d,
                    "MAX_2D" => WeightType::Max2d,
                    "EXPLICIT" => WeightType::Explicit,
                    other => return err(line, format!("unsupported EDGE_WEIGHT_TYPE `{other}`")),
                };
                wtype = Some((t, line));
            }
            "EDGE_WEIGHT_FORMAT" => {
                let f = match value {
                    "FULL_MATRIX" => Some(Format::Full),
                    "UPPER_ROW" | "LOWER_COL" => Some(Format::Upper { diag: false }),
                    "UPPER_DIAG_ROW" | "LOWER_DIAG_COL" => Some(Format::Upper { diag: true }),
                    "LOWER_ROW" | "UPPER_COL" => Some(Format::Lower { diag: false }),
                    "LOWER_DIAG_ROW" | "UPPER_DIAG_COL" => Some(Format::Lower { diag: true }),
                    // Weights computed from coordinates (87gr431 says this with GEO).
                    "FUNCTION" => None,
                    other => {
                        return err(line, format!("unsupported EDGE_WEIGHT_FORMAT `{other}`"));
                    }
                };
                if let Some(f) = f {
                    format = Some((f, line));
                }
            }
            "NODE_COORD_SECTION" => {
                let n = need(dim, "DIMENSION", line)?;
                let mut toks = Tokens::new(&lines, i);
                let mut c = vec![None; n];
                for _ in 0..n {
                    let (id, at) = toks.int("a node id")?;
                    if id < 1 || id as usize > n {
                        return err(at, format!("node id {id} outside 1..={n}"));
                    }
                    let x = toks.number("an x coordinate")?;
                    let y = toks.number("a y coordinate")?;
                    if c[id as usize - 1].replace((x, y)).is_some() {
                        return err(at, format!("node {id} given twice"));
                    }
                }
                i = toks.finish()?;
                coords = Some(c.into_iter().map(|p| p.expect("all n ids seen")).collect());
            }
            "EDGE_WEIGHT_SECTION" => {
                let n = need(dim, "DIMENSION", line)?;
                let Some((f, _)) = format else {
                    return err(line, "EDGE_WEIGHT_SECTION without an EDGE_WEIGHT_FORMAT");
                };
                let mut toks = Tokens::new(&lines, i);
                let mut w = matrix(n, line)?;
                for a in 0..n {
                    let range = match f {
                        Format::Full => 0..n,
                        Format::Upper { diag } => (if diag { a } else { a + 1 })..n,
                        Format::Lower { diag } => 0..(if diag { a + 1 } else { a }),
                    };
                    for b in range {
                        let x = toks.number("an edge weight")?;
                        w[a * n + b] = x;
                        if f != Format::Full {
                            w[b * n + a] = x;
                        }
                    }
                }
                i = toks.finish()?;
                weights = Some(w);
            }
            "GTSP_SET_SECTION" => {
                let n = need(dim, "DIMENSION", line)?;
                let m = need(sets, "GTSP_SETS", line)?;
                let mut toks = Tokens::new(&lines, i);
                let mut cs: Vec<Option<Vec<usize>>> = vec![None; m];
                let mut owner = vec![0usize; n];
                for _ in 0..m {
                    let (id, at) = toks.int("a set id")?;
                    if id < 1 || id as usize > m {
                        return err(at, format!("set id {id} outside 1..={m}"));
                    }
                    let mut nodes = Vec::new();
                    loop {
                        let (v, vat) = toks.int("a node id or -1")?;
                        if v == -1 {
                            break;
                        }
                        if v < 1 || v as usize > n {
                            return err(vat, format!("node id {v} in set {id} outside 1..={n}"));
                        }
                        let v = v as usize;
                        if owner[v - 1] != 0 {
                            return err(
                                vat,
                                format!("node {v} is in set {} and in set {id}", owner[v - 1]),
                            );
                        }
                        owner[v - 1] = id as usize;
                        nodes.push(v - 1);
                    }
                    if nodes.is_empty() {
                        return err(at, format!("set {id} is empty"));
                    }
                    if cs[id as usize - 1].replace(nodes).is_some() {
                        return err(at, format!("set {id} given twice"));
                    }
                }
                i = toks.finish()?;
                clusters = Some(cs.into_iter().map(|c| c.expect("all m ids seen")).collect());
            }
            "DISPLAY_DATA_SECTION" => {
                // Drawing coordinates only: skip the numeric lines.
                while i < lines.len() && !is_keyword_line(lines[i]) {
                    i += 1;
                }
            }
            "EOF" => break,
            _ => return err(line, format!("unknown keyword `{key}`")),
        }
    }
    let last = lines.len();
    let Some(n) = dim else {
        return err(last, "no DIMENSION");
    };
    let Some(clusters) = clusters else {
        return err(last, "no GTSP_SET_SECTION");
    };
    let Some((wt, wline)) = wtype else {
        return err(last, "no EDGE_WEIGHT_TYPE");
    };
    let dist = if wt == WeightType::Explicit {
        weights.map_or_else(
            || err(wline, "EXPLICIT weights but no EDGE_WEIGHT_SECTION"),
            Ok,
        )?
    } else {
        let Some(c) = coords else {
            return err(wline, "coordinate weights but no NODE_COORD_SECTION");
        };
        let mut d = matrix(n, wline)?;
        for a in 0..n {
            for b in 0..n {
                if a != b {
                    d[a * n + b] = distance(wt, c[a], c[b]);
                }
            }
        }
        d
    };
    if name.is_empty() {
        name = "unnamed".into();
    }
    GtspInstance::new(name, n, clusters, dist).map_err(|e| TsplibError::Parse {
        line: last,
        msg: e.to_string(),
    })
}

/// The largest DIMENSION read: its dense n × n matrix of f64 is 3.0 GiB. Larger instances
/// are refused with an error instead of an allocation failure (an abort, not a panic).
pub const MAX_DIMENSION: usize = 20_000;

/// A zeroed n × n matrix, or an error naming the line if memory cannot be had.
fn matrix(n: usize, line: usize) -> Result<Vec<f64>, TsplibError> {
    let len = n.checked_mul(n).filter(|_| n <= MAX_DIMENSION);
    let mut v = Vec::new();
    match len.map(|len| v.try_reserve_exact(len).map(|_| len)) {
        Some(Ok(len)) => {
            v.resize(len, 0.0);
            Ok(v)
        }
        _ => err(
            line,
            format!("cannot allocate the {n} × {n} distance matrix"),
        ),
    }
}

fn parse_count(value: &str, key: &str, line: usize) -> Result<usize, TsplibError> {
    match value.split_whitespace().next().map(str::parse::<usize>) {
        Some(Ok(v)) if v > 0 => Ok(v),
        _ => err(line, format!("{key} `{value}` is not a positive integer")),
    }
}

/// TSPLIB's distance functions, with its rounding.
fn distance(t: WeightType, a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (a.0 - b.0, a.1 - b.1);
    match t {
        WeightType::Euc2d => ((dx * dx + dy * dy).sqrt() + 0.5).floor(),
        WeightType::Ceil2d => (dx * dx + dy * dy).sqrt().ceil(),
        WeightType::Man2d => (dx.abs() + dy.abs() + 0.5).floor(),
        WeightType::Max2d => (dx.abs().max(dy.abs()) + 0.5).floor(),
        WeightType::Att => {
            let r = ((dx * dx + dy * dy) / 10.0).sqrt();
            let t = (r + 0.5).floor();
            if t < r { t + 1.0 } else { t }
        }
        WeightType::Geo => {
            // TSPLIB's truncated π, not std's: the optima depend on it.
            #[allow(clippy::approx_constant)]
            const PI: f64 = 3.141592;
            const RRR: f64 = 6378.388;
            let rad = |x: f64| {
                let deg = x.trunc();
                PI * (deg + 5.0 * (x - deg) / 3.0) / 180.0
            };
            let (lat_a, lon_a, lat_b, lon_b) = (rad(a.0), rad(a.1), rad(b.0), rad(b.1));
            let q1 = (lon_a - lon_b).cos();
            let q2 = (lat_a - lat_b).cos();
            let q3 = (lat_a + lat_b).cos();
            (RRR * (0.5 * ((1.0 + q1) * q2 - (1.0 - q1) * q3)).acos() + 1.0).floor()
        }
        WeightType::Explicit => unreachable!("explicit weights are read, not computed"),
    }
}

/// Reads a TSPLIB TOUR file's node sequence (0-based ids).
pub fn parse_tour(text: &str) -> Result<Vec<usize>, TsplibError> {
    let lines: Vec<&str> = text.lines().collect();
    let start = lines
        .iter()
        .position(|l| split_key(l).0 == "TOUR_SECTION")
        .map_or_else(|| err(lines.len(), "no TOUR_SECTION"), Ok)?;
    let mut toks = Tokens::new(&lines, start + 1);
    let mut tour = Vec::new();
    loop {
        let (v, line) = toks.int("a node id or -1")?;
        if v == -1 {
            return Ok(tour);
        }
        if v < 1 {
            return err(line, format!("node id {v} is not positive"));
        }
        tour.push(v as usize - 1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn gtsplib_dir() -> Option<PathBuf> {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        root.ancestors()
            .map(|a| a.join("shared/gtsplib"))
            .find(|p| p.join("optima.tsv").is_file())
    }

    /// Re-scores every known optimal tour with our distance functions: the cost must equal
    /// the value in the tour's file name, and the tour must visit every cluster once.
    #[test]
    fn known_tours_rescore_to_their_optima() {
        let Some(dir) = gtsplib_dir() else {
            panic!("GTSPLIB folder ../shared/gtsplib not found");
        };
        let mut checked = 0;
        for entry in std::fs::read_dir(dir.join("tours")).unwrap() {
            let path = entry.unwrap().path();
            let file = path.file_name().unwrap().to_string_lossy().to_string();
            let mut parts = file.split('.');
            let (Some(name), Some(value)) = (parts.next(), parts.next()) else {
                continue;
            };
            let want: f64 = value.parse().unwrap();
            let inst = read(&dir.join(format!("{name}.gtsp"))).unwrap();
            let tour = parse_tour(&std::fs::read_to_string(&path).unwrap()).unwrap();
            inst.check_tour(&tour)
                .unwrap_or_else(|e| panic!("{file}: {e}"));
            assert_eq!(inst.tour_cost(&tour), want, "{file}");
            checked += 1;
        }
        assert_eq!(checked, 33);
    }

    #[test]
    fn absurd_sizes_are_refused_not_allocated() {
        let huge = "NAME: x\nTYPE: GTSP\nDIMENSION: 99999999999\nGTSP_SETS: 2\n";
        let e = parse(huge).unwrap_err().to_string();
        assert!(
            e.contains("DIMENSION 99999999999 is too large") && e.contains("line 3"),
            "{e}"
        );
        let sets = "NAME: x\nTYPE: GTSP\nDIMENSION: 3\nGTSP_SETS: 4\n";
        let e = parse(sets).unwrap_err().to_string();
        assert!(e.contains("GTSP_SETS 4 exceeds DIMENSION 3"), "{e}");
        // Just below the cap the header is accepted (the matrix is only made for a section).
        let ok = format!("NAME: x\nTYPE: GTSP\nDIMENSION: {MAX_DIMENSION}\nGTSP_SETS: 2\n");
        let e = parse(&ok).unwrap_err().to_string();
        assert!(!e.contains("too large"), "{e}");
    }

    #[test]
    fn tolerates_the_header_quirks() {
        let text = "NAME: q\nTYPE  AGTSP\nCOMMENT : x\nDIMENSION:  3\nGTSP_SETS:  2 \n\
                    EDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_FORMAT : FULL_MATRIX \n\
                    EDGE_WEIGHT_SECTION\n 0 1 2\n 3 0 4 5\n 6 0\nGTSP_SET_SECTION\n1 1 -1\n2 2 3\n -1\nEOF\n";
        let inst = parse(text).unwrap();
        assert_eq!(inst.n, 3);
        assert_eq!(inst.clusters, vec![vec![0], vec![1, 2]]);
        assert_eq!(inst.d(1, 2), 4.0);
        assert_eq!(inst.d(2, 0), 5.0);
        let text = "NAME : t\nTYPE : GTSP (someone)\nDIMENSION : 3\nGTSP_SETS : 1\n\
                    EDGE_WEIGHT_TYPE : EXPLICIT\nEDGE_WEIGHT_FORMAT: LOWER_DIAG_ROW\n\
                    EDGE_WEIGHT_SECTION\n0\n1 0\n2 3 0\nGTSP_SET_SECTION\n1 1 2 3 -1\nEOF";
        let inst = parse(text).unwrap();
        assert_eq!((inst.d(0, 2), inst.d(2, 1), inst.d(1, 2)), (2.0, 3.0, 3.0));
    }

    #[test]
    fn malformed_files_name_the_line() {
        let base = "NAME : t\nTYPE : GTSP\nDIMENSION : 2\nGTSP_SETS : 1\nEDGE_WEIGHT_TYPE : EUC_2D\n\
                    NODE_COORD_SECTION\n1 0 0\n2 3 x\nGTSP_SET_SECTION\n1 1 2 -1\nEOF\n";
        let e = parse(base).unwrap_err().to_string();
        assert!(e.contains("line 8") && e.contains("`x`"), "{e}");
        let e = parse(
            &base
                .replace("2 3 x", "2 3 4")
                .replace("1 1 2 -1", "1 1 3 -1"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("line 10") && e.contains("node id 3"), "{e}");
        let e = parse(&base.replace("2 3 x\n", "")).unwrap_err().to_string();
        assert!(
            e.contains("line 8") && e.contains("GTSP_SET_SECTION"),
            "{e}"
        );
        let e = parse(&base.replace("EUC_2D", "XRAY_3D"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 5") && e.contains("XRAY_3D"), "{e}");
        let ok = parse(&base.replace("2 3 x", "2 3 4")).unwrap();
        assert_eq!(ok.d(0, 1), 5.0);
    }
}
