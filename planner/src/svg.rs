//! A small hand-written SVG writer for every planner picture (decomposition, plan) and the
//! companion's report: no dependency, deterministic output.
//!
//! Geometry is given in the workspace frame (metres, x north, y east) and drawn as a map:
//! east to the right, north up (SVG X = y, SVG Y = −x, then scaled to pixels). The view
//! box fits everything drawn plus a margin; a scale bar in metres, a north arrow, a title
//! and a legend of the layers present are added. [`chart`] draws time series (the
//! companion's funnel.svg) with the same conventions and helpers.
//!
//! ```
//! use geo::{polygon, Coord};
//! use planner::svg::{SvgCanvas, Style};
//! let ws = polygon![(x: 0.0, y: 0.0), (x: 0.0, y: 10.0), (x: 8.0, y: 10.0), (x: 8.0, y: 0.0)];
//! let svg = SvgCanvas::new(&ws)
//!     .title("example")
//!     .polyline(&[Coord { x: 1.0, y: 1.0 }, Coord { x: 7.0, y: 9.0 }], Style::trajectory())
//!     .marker(Coord { x: 1.0, y: 1.0 }, "O")
//!     .render();
//! assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
//! ```

pub mod chart;

use crate::types::{Cell, Point, Sweep};
use geo::{Centroid, LineString, Polygon};
use std::fmt::Write;

/// Stroke style of a polyline layer.
#[derive(Debug, Clone, PartialEq)]
pub struct Style {
    /// Any SVG colour.
    pub stroke: String,
    pub width_px: f64,
    /// SVG `stroke-dasharray`, pixels.
    pub dash: Option<String>,
    pub opacity: f64,
    /// Legend entry; none = not in the legend.
    pub label: Option<String>,
}

impl Style {
    pub fn new(stroke: &str, width_px: f64) -> Self {
        Self {
            stroke: stroke.to_string(),
            width_px,
            dash: None,
            opacity: 1.0,
            label: None,
        }
    }
    pub fn dashed(mut self, dash: &str) -> Self {
        self.dash = Some(dash.to_string());
        self
    }
    pub fn label(mut self, label: &str) -> Self {
        self.label = Some(label.to_string());
        self
    }
    pub fn opacity(mut self, opacity: f64) -> Self {
        self.opacity = opacity;
        self
    }
    /// The flown trajectory: a thin red line.
    pub fn trajectory() -> Self {
        Self::new("#d62728", 1.2).label("flown trajectory")
    }
    /// Sweeps: dark blue.
    pub fn sweep() -> Self {
        Self::new("#1f3b73", 1.5).label("sweeps")
    }
    /// Edge passes: teal.
    pub fn edge_pass() -> Self {
        Self::new("#138a7e", 1.5).label("edge passes")
    }
    /// Transitions: dashed orange.
    pub fn transition() -> Self {
        Self::new("#e07b00", 1.2).dashed("5 3").label("transitions")
    }
}

const WATER: &str = "#e8f2fb";
/// Legend layout below the drawing, pixels.
const LEGEND_COLUMN_PX: f64 = 205.0;
const LEGEND_ROW_PX: f64 = 16.0;
const OBSTACLE: &str = "#8c8c8c";
const COVERED: &str = "#2ca02c";

#[derive(Debug, Clone)]
enum Layer {
    Cells(Vec<Cell>),
    Sweeps(Vec<Sweep>, Style),
    Lines(Vec<Vec<Point>>, Style),
    Covered(Vec<Polygon<f64>>, f64),
    /// Filled polygons: fill colour, opacity, legend label.
    Areas(Vec<Polygon<f64>>, String, f64, String),
    Marker(Point, String),
}

/// Builder of one SVG picture. Layers are drawn in the order: workspace, covered area,
/// cells, sweeps and lines in the order added, markers, then scale bar, legend and title.
#[derive(Debug, Clone)]
pub struct SvgCanvas {
    workspace: Polygon<f64>,
    layers: Vec<Layer>,
    title: Option<String>,
    width_px: f64,
    margin_px: f64,
}

/// Maps the workspace frame to pixels: east right, north up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mapping {
    /// Pixels per metre.
    pub scale: f64,
    /// Smallest y (east) drawn, metres.
    pub y_min_m: f64,
    /// Largest x (north) drawn, metres.
    pub x_max_m: f64,
    pub margin_px: f64,
    /// Room above the drawing for the title, pixels.
    pub top_px: f64,
}

impl Mapping {
    /// Pixel position of a workspace point: SVG X grows east, SVG Y grows south.
    pub fn px(&self, p: Point) -> (f64, f64) {
        (
            self.margin_px + (p.y - self.y_min_m) * self.scale,
            self.top_px + self.margin_px + (self.x_max_m - p.x) * self.scale,
        )
    }
}

impl SvgCanvas {
    /// A canvas showing `workspace` (exterior = boundary, interiors = obstacles, filled).
    pub fn new(workspace: &Polygon<f64>) -> Self {
        Self {
            workspace: workspace.clone(),
            layers: Vec::new(),
            title: None,
            width_px: 900.0,
            margin_px: 40.0,
        }
    }
    /// Title written above the drawing.
    pub fn title(mut self, title: &str) -> Self {
        self.title = Some(title.to_string());
        self
    }
    /// Width of the picture in pixels (default 900); the height follows the aspect.
    pub fn width_px(mut self, w: f64) -> Self {
        self.width_px = w.max(100.0);
        self
    }
    /// Cells, outlined in distinct pale colours and labelled `#index · sweeps` (the sweep
    /// count from the sweep layers, by [`Sweep::cell`]).
    pub fn cells(mut self, cells: &[Cell]) -> Self {
        self.layers.push(Layer::Cells(cells.to_vec()));
        self
    }
    /// Sweep segments.
    pub fn sweeps(mut self, sweeps: &[Sweep]) -> Self {
        self.layers
            .push(Layer::Sweeps(sweeps.to_vec(), Style::sweep()));
        self
    }
    /// Edge passes (sweeps along the workspace's edges), drawn apart from the sweeps R.
    pub fn edge_passes(mut self, passes: &[Sweep]) -> Self {
        if !passes.is_empty() {
            let lines = passes.iter().map(|s| vec![s.a, s.b]).collect();
            self.layers.push(Layer::Lines(lines, Style::edge_pass()));
        }
        self
    }
    /// Transition paths between sweeps, dashed.
    pub fn transitions(mut self, paths: &[Vec<Point>]) -> Self {
        self.layers
            .push(Layer::Lines(paths.to_vec(), Style::transition()));
        self
    }
    /// An arbitrary polyline, e.g. the flown trajectory.
    pub fn polyline(mut self, pts: &[Point], style: Style) -> Self {
        self.layers.push(Layer::Lines(vec![pts.to_vec()], style));
        self
    }
    /// Covered area: polygons filled green with `opacity`.
    pub fn covered(mut self, polys: &[Polygon<f64>], opacity: f64) -> Self {
        self.layers.push(Layer::Covered(polys.to_vec(), opacity));
        self
    }
    /// Filled areas in their own colour with a legend entry, e.g. discovered obstacles or
    /// water that became unreachable (drawn over the covered area, under the cells).
    pub fn areas(mut self, polys: &[Polygon<f64>], fill: &str, opacity: f64, label: &str) -> Self {
        if !polys.is_empty() {
            self.layers.push(Layer::Areas(
                polys.to_vec(),
                fill.to_string(),
                opacity,
                label.to_string(),
            ));
        }
        self
    }
    /// A marker with a short label, e.g. "O" for entry and "X" for exit.
    pub fn marker(mut self, p: Point, label: &str) -> Self {
        self.layers.push(Layer::Marker(p, label.to_string()));
        self
    }

    /// Extent of everything drawn: (x_min, x_max, y_min, y_max), metres.
    fn bounds(&self) -> (f64, f64, f64, f64) {
        let (mut x0, mut x1, mut y0, mut y1) = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        let mut see = |p: &Point| {
            if p.x.is_finite() && p.y.is_finite() {
                x0 = x0.min(p.x);
                x1 = x1.max(p.x);
                y0 = y0.min(p.y);
                y1 = y1.max(p.y);
            }
        };
        self.workspace.exterior().0.iter().for_each(&mut see);
        for l in &self.layers {
            match l {
                Layer::Cells(c) => c
                    .iter()
                    .flat_map(|c| c.polygon.exterior().0.iter())
                    .for_each(&mut see),
                Layer::Sweeps(sw, _) => sw.iter().flat_map(|s| [s.a, s.b]).for_each(|p| see(&p)),
                Layer::Lines(ls, _) => ls.iter().flatten().for_each(&mut see),
                Layer::Covered(ps, _) | Layer::Areas(ps, ..) => ps
                    .iter()
                    .flat_map(|p| p.exterior().0.iter())
                    .for_each(&mut see),
                Layer::Marker(p, _) => see(p),
            }
        }
        if !x0.is_finite() {
            return (0.0, 1.0, 0.0, 1.0);
        }
        (x0, x1, y0, y1)
    }

    /// The mapping `render` uses: fits every point drawn into the picture.
    pub fn mapping(&self) -> Mapping {
        let (x0, x1, y0, y1) = self.bounds();
        // Very tall, thin drawings still get a sensible width.
        let span = (y1 - y0).max((x1 - x0) * 0.25).max(1e-6);
        Mapping {
            scale: (self.width_px - 2.0 * self.margin_px) / span,
            y_min_m: y0,
            x_max_m: x1,
            margin_px: self.margin_px,
            top_px: if self.title.is_some() { 30.0 } else { 0.0 },
        }
    }

    /// The SVG document.
    pub fn render(&self) -> String {
        let m = self.mapping();
        let (x_min, x_max, _, _) = self.bounds();
        let drawing_px = m.top_px + 2.0 * m.margin_px + (x_max - x_min).max(0.0) * m.scale;
        let width = self.width_px;
        let mut s = String::new();
        let mut legend: Vec<(String, String)> = Vec::new();

        // Workspace: water, then obstacles on top.
        let _ = writeln!(s, r#"<g id="workspace">"#);
        let _ = writeln!(
            s,
            r##"<path d="{}" fill="{WATER}" stroke="#204060" stroke-width="1.5" fill-rule="evenodd"/>"##,
            ring_path(&m, self.workspace.exterior())
        );
        for hole in self.workspace.interiors() {
            let _ = writeln!(
                s,
                r##"<path class="obstacle" d="{}" fill="{OBSTACLE}" stroke="#404040" stroke-width="1"/>"##,
                ring_path(&m, hole)
            );
        }
        let _ = writeln!(s, "</g>");
        legend.push((
            format!(r##"fill="{WATER}" stroke="#204060""##),
            "water".into(),
        ));
        if !self.workspace.interiors().is_empty() {
            legend.push((format!(r#"fill="{OBSTACLE}""#), "obstacles".into()));
        }

        let sweep_counts = self.sweep_counts();
        for l in &self.layers {
            if let Layer::Covered(polys, opacity) = l {
                let _ = writeln!(
                    s,
                    r#"<g id="covered" fill="{COVERED}" fill-opacity="{opacity:.2}" stroke="none">"#
                );
                for p in polys {
                    let mut d = ring_path(&m, p.exterior());
                    for h in p.interiors() {
                        d.push(' ');
                        d.push_str(&ring_path(&m, h));
                    }
                    let _ = writeln!(s, r#"<path d="{d}" fill-rule="evenodd"/>"#);
                }
                let _ = writeln!(s, "</g>");
                legend.push((
                    format!(r#"fill="{COVERED}" fill-opacity="{opacity:.2}""#),
                    "covered".into(),
                ));
            }
        }
        for l in &self.layers {
            if let Layer::Areas(polys, fill, opacity, label) = l {
                let _ = writeln!(
                    s,
                    r#"<g class="areas" fill="{fill}" fill-opacity="{opacity:.2}" stroke="none">"#
                );
                for p in polys {
                    let mut d = ring_path(&m, p.exterior());
                    for h in p.interiors() {
                        d.push(' ');
                        d.push_str(&ring_path(&m, h));
                    }
                    let _ = writeln!(s, r#"<path d="{d}" fill-rule="evenodd"/>"#);
                }
                let _ = writeln!(s, "</g>");
                legend.push((
                    format!(r#"fill="{fill}" fill-opacity="{opacity:.2}""#),
                    label.clone(),
                ));
            }
        }
        for l in &self.layers {
            if let Layer::Cells(cells) = l {
                let _ = writeln!(s, r#"<g id="cells">"#);
                for (i, c) in cells.iter().enumerate() {
                    let colour = pale_colour(i);
                    let mut d = ring_path(&m, c.polygon.exterior());
                    for h in c.polygon.interiors() {
                        d.push(' ');
                        d.push_str(&ring_path(&m, h));
                    }
                    let _ = writeln!(
                        s,
                        r##"<path class="cell" d="{d}" fill="{colour}" fill-opacity="0.6" stroke="#5a5a5a" stroke-width="1" fill-rule="evenodd"/>"##
                    );
                }
                let _ = writeln!(s, "</g>");
                legend.push((
                    format!(r##"fill="{}" stroke="#5a5a5a""##, pale_colour(0)),
                    "cells (#index · sweeps)".into(),
                ));
            }
        }
        for l in &self.layers {
            match l {
                Layer::Sweeps(sweeps, st) => {
                    let _ = writeln!(s, r#"<g id="sweeps" {}>"#, stroke_attrs(st));
                    for sw in sweeps {
                        let (ax, ay) = m.px(sw.a);
                        let (bx, by) = m.px(sw.b);
                        let _ = writeln!(
                            s,
                            r#"<line x1="{ax:.2}" y1="{ay:.2}" x2="{bx:.2}" y2="{by:.2}"/>"#
                        );
                    }
                    let _ = writeln!(s, "</g>");
                    push_line_legend(&mut legend, st);
                }
                Layer::Lines(lines, st) => {
                    let _ = writeln!(s, r#"<g class="lines" fill="none" {}>"#, stroke_attrs(st));
                    for pts in lines {
                        let coords: Vec<String> = pts
                            .iter()
                            .map(|p| {
                                let (x, y) = m.px(*p);
                                format!("{x:.2},{y:.2}")
                            })
                            .collect();
                        let _ = writeln!(s, r#"<polyline points="{}"/>"#, coords.join(" "));
                    }
                    let _ = writeln!(s, "</g>");
                    push_line_legend(&mut legend, st);
                }
                _ => {}
            }
        }
        // Cell labels above sweeps and lines, so they stay readable.
        for l in &self.layers {
            if let Layer::Cells(cells) = l {
                let _ = writeln!(s, r#"<g id="cell-labels">"#);
                for (i, c) in cells.iter().enumerate() {
                    if let Some(ctr) = c.polygon.centroid() {
                        let (x, y) = m.px(ctr.0);
                        let label = match sweep_counts.get(i) {
                            Some(n) => format!("#{i} · {n}"),
                            None => format!("#{i}"),
                        };
                        let _ = writeln!(
                            s,
                            // A white halo drawn first (renderers without `paint-order`
                            // would paint a stroke over the glyphs), then the label.
                            r##"<text x="{x:.1}" y="{y:.1}" text-anchor="middle" font-weight="bold" fill="#ffffff" stroke="#ffffff" stroke-width="3">{0}</text><text class="cell-label" x="{x:.1}" y="{y:.1}" text-anchor="middle" fill="#202020" font-weight="bold">{0}</text>"##,
                            escape(&label)
                        );
                    }
                }
                let _ = writeln!(s, "</g>");
            }
        }
        for l in &self.layers {
            if let Layer::Marker(p, label) = l {
                let (x, y) = m.px(*p);
                let _ = writeln!(
                    s,
                    r##"<g class="marker"><circle cx="{x:.2}" cy="{y:.2}" r="7" fill="white" stroke="#000000" stroke-width="1.5"/><text x="{x:.2}" y="{:.2}" text-anchor="middle" font-weight="bold" font-size="11">{}</text></g>"##,
                    y + 4.0,
                    escape(label)
                );
            }
        }
        // The legend in rows below the drawing, then the scale bar.
        let cols = ((width - 2.0 * m.margin_px) / LEGEND_COLUMN_PX)
            .floor()
            .max(1.0) as usize;
        let rows = legend.len().div_ceil(cols);
        let height = drawing_px + LEGEND_ROW_PX * rows as f64 + 40.0;
        self.scale_bar(&mut s, &m, height);
        Self::legend(
            &mut s,
            &legend,
            m.margin_px,
            drawing_px - m.margin_px + 8.0,
            cols,
        );
        if let Some(t) = &self.title {
            let _ = writeln!(
                s,
                r#"<text class="title" x="{:.1}" y="22" font-size="{:.1}" font-weight="bold">{}</text>"#,
                m.margin_px,
                // Bold sans glyphs average about 0.6 em: long titles shrink to fit.
                (16.0f64)
                    .min((width - 2.0 * m.margin_px) / (0.6 * t.chars().count().max(1) as f64)),
                escape(t)
            );
        }
        s.push_str("</svg>\n");
        let mut doc = String::with_capacity(s.len() + 300);
        let _ = writeln!(
            doc,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.0} {height:.0}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(
            doc,
            r#"<rect x="0" y="0" width="{width:.0}" height="{height:.0}" fill="white"/>"#
        );
        doc + &s
    }

    /// Sweeps per cell index over all sweep layers.
    fn sweep_counts(&self) -> Vec<usize> {
        let mut n: Vec<usize> = Vec::new();
        let mut any = false;
        for l in &self.layers {
            if let Layer::Sweeps(sw, _) = l {
                any = true;
                for s in sw {
                    if n.len() <= s.cell {
                        n.resize(s.cell + 1, 0);
                    }
                    n[s.cell] += 1;
                }
            }
        }
        if any {
            let cells = self
                .layers
                .iter()
                .map(|l| if let Layer::Cells(c) = l { c.len() } else { 0 })
                .max()
                .unwrap_or(0);
            if n.len() < cells {
                n.resize(cells, 0);
            }
        }
        n
    }

    /// A scale bar of a round length (1, 2 or 5 × 10^k m) about a fifth of the width, and
    /// a north arrow, below the drawing.
    fn scale_bar(&self, s: &mut String, m: &Mapping, height: f64) {
        let target_m = (self.width_px - 2.0 * m.margin_px) / m.scale / 5.0;
        let len_m = nice_length(target_m);
        let len_px = len_m * m.scale;
        let (x0, y0) = (m.margin_px, height - 18.0);
        let _ = writeln!(
            s,
            r##"<g id="scale-bar" stroke="#000000" stroke-width="2"><line x1="{x0:.1}" y1="{y0:.1}" x2="{:.1}" y2="{y0:.1}"/><line x1="{x0:.1}" y1="{:.1}" x2="{x0:.1}" y2="{:.1}"/><line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}"/><text x="{:.1}" y="{:.1}" stroke="none" fill="#000000">{} m</text></g>"##,
            x0 + len_px,
            y0 - 5.0,
            y0 + 5.0,
            x0 + len_px,
            y0 - 5.0,
            x0 + len_px,
            y0 + 5.0,
            x0 + len_px + 6.0,
            y0 + 4.0,
            fmt_len(len_m)
        );
        let ax = self.width_px - m.margin_px;
        let _ = writeln!(
            s,
            r##"<g id="north-arrow"><line x1="{ax:.1}" y1="{:.1}" x2="{ax:.1}" y2="{:.1}" stroke="#000000" stroke-width="2"/><polygon points="{:.1},{:.1} {:.1},{:.1} {:.1},{:.1}" fill="#000000"/><text x="{:.1}" y="{:.1}" text-anchor="middle">N</text></g>"##,
            y0 + 6.0,
            y0 - 14.0,
            ax - 4.0,
            y0 - 12.0,
            ax + 4.0,
            y0 - 12.0,
            ax,
            y0 - 20.0,
            ax - 12.0,
            y0 + 2.0
        );
    }

    /// Legend entries in `cols` columns from (`x0`, `y0`), row by row.
    fn legend(s: &mut String, entries: &[(String, String)], x0: f64, y0: f64, cols: usize) {
        let _ = writeln!(s, r#"<g id="legend" font-size="11">"#);
        for (i, (attrs, label)) in entries.iter().enumerate() {
            let x = x0 + LEGEND_COLUMN_PX * (i % cols) as f64;
            let y = y0 + LEGEND_ROW_PX * (i / cols) as f64;
            if attrs.starts_with("stroke=") {
                let _ = writeln!(
                    s,
                    r#"<line x1="{x:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" {attrs}/>"#,
                    y + 6.0,
                    x + 16.0,
                    y + 6.0
                );
            } else {
                let _ = writeln!(
                    s,
                    r#"<rect x="{x:.1}" y="{y:.1}" width="16" height="12" {attrs}/>"#
                );
            }
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}">{}</text>"#,
                x + 22.0,
                y + 10.0,
                escape(label)
            );
        }
        let _ = writeln!(s, "</g>");
    }
}

fn push_line_legend(legend: &mut Vec<(String, String)>, st: &Style) {
    if let Some(l) = &st.label
        && !legend.iter().any(|(_, x)| x == l)
    {
        // Wide strokes (a swath a footprint wide) get a sample the legend row can hold.
        let sample = Style {
            width_px: st.width_px.min(8.0),
            ..st.clone()
        };
        legend.push((stroke_attrs(&sample), l.clone()));
    }
}

fn stroke_attrs(st: &Style) -> String {
    let mut a = format!(
        r#"stroke="{}" stroke-width="{:.2}" stroke-linecap="round" stroke-linejoin="round""#,
        escape(&st.stroke),
        st.width_px
    );
    if st.opacity < 1.0 {
        let _ = write!(a, r#" stroke-opacity="{:.2}""#, st.opacity);
    }
    if let Some(d) = &st.dash {
        let _ = write!(a, r#" stroke-dasharray="{}""#, escape(d));
    }
    a
}

/// Path data of a closed ring.
fn ring_path(m: &Mapping, r: &LineString<f64>) -> String {
    let mut d = String::new();
    for (i, p) in r.0.iter().enumerate() {
        let (x, y) = m.px(*p);
        let _ = write!(d, "{}{x:.2},{y:.2} ", if i == 0 { "M" } else { "L" });
    }
    d.push('Z');
    d
}

/// Distinct pale colours: hues a golden angle apart (HSL 65 %, 82 %), as `#rrggbb`
/// because SVG 1.1 renderers need not understand `hsl()`.
pub fn pale_colour(i: usize) -> String {
    let h = (i as f64 * 137.507_764) % 360.0;
    let (s, l) = (0.65, 0.82);
    let c = (1.0 - (2.0 * l - 1.0_f64).abs()) * s;
    let x = c * (1.0 - ((h / 60.0) % 2.0 - 1.0).abs());
    let (r, g, b) = match (h / 60.0) as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = l - c / 2.0;
    let byte = |v: f64| ((v + m) * 255.0).round().clamp(0.0, 255.0) as u8;
    format!("#{:02x}{:02x}{:02x}", byte(r), byte(g), byte(b))
}

/// 1, 2 or 5 × 10^k, the largest not above `target`.
fn nice_length(target: f64) -> f64 {
    if !(target.is_finite() && target > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(target.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|k| k * p)
        .find(|&l| l <= target)
        .unwrap_or(p)
}

fn fmt_len(m: f64) -> String {
    if m >= 1.0 {
        format!("{m:.0}")
    } else {
        format!("{m}")
    }
}

/// Escapes text for XML content and attribute values.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

#[cfg(test)]
mod tests {
    use super::*;
    use geo::Coord;

    fn c(x: f64, y: f64) -> Point {
        Coord { x, y }
    }

    /// Checks that every tag is closed in order; returns the element names seen.
    pub(super) fn balanced(svg: &str) -> Vec<String> {
        let mut stack: Vec<String> = Vec::new();
        let mut seen = Vec::new();
        let mut rest = svg;
        while let Some(i) = rest.find('<') {
            let j = rest[i..].find('>').expect("unterminated tag") + i;
            let tag = &rest[i + 1..j];
            assert!(!tag.contains('<'), "'<' inside a tag: {tag}");
            if let Some(name) = tag.strip_prefix('/') {
                assert_eq!(
                    stack.pop().as_deref(),
                    Some(name.trim()),
                    "mismatched </{name}>"
                );
            } else {
                let name = tag
                    .split_whitespace()
                    .next()
                    .unwrap()
                    .trim_end_matches('/')
                    .to_string();
                seen.push(name.clone());
                if !tag.ends_with('/') {
                    stack.push(name);
                }
            }
            // Text between tags must not hold a raw '&' that is not an entity.
            let text_end = rest[j..].find('<').map(|k| k + j).unwrap_or(rest.len());
            let text = &rest[j + 1..text_end];
            for (k, _) in text.match_indices('&') {
                assert!(
                    ["&amp;", "&lt;", "&gt;", "&quot;"]
                        .iter()
                        .any(|e| text[k..].starts_with(e)),
                    "raw & in {text:?}"
                );
            }
            rest = &rest[j + 1..];
        }
        assert!(stack.is_empty(), "unclosed: {stack:?}");
        seen
    }

    fn attr(tag: &str, name: &str) -> f64 {
        let k = tag.find(&format!(" {name}=\"")).unwrap() + name.len() + 3;
        let e = tag[k..].find('"').unwrap() + k;
        tag[k..e].parse().unwrap()
    }

    fn square() -> Polygon<f64> {
        Polygon::new(
            LineString::from(vec![(0.0, 0.0), (0.0, 40.0), (20.0, 40.0), (20.0, 0.0)]),
            vec![LineString::from(vec![
                (5.0, 5.0),
                (8.0, 5.0),
                (8.0, 8.0),
                (5.0, 8.0),
            ])],
        )
    }

    #[test]
    fn full_picture_is_well_formed_and_has_every_layer() {
        let ws = square();
        let cells = vec![
            Cell {
                polygon: Polygon::new(
                    LineString::from(vec![(0.0, 0.0), (0.0, 20.0), (20.0, 20.0), (20.0, 0.0)]),
                    vec![],
                ),
                sweep_dir_rad: 0.0,
                min_width_m: 20.0,
            },
            Cell {
                polygon: Polygon::new(
                    LineString::from(vec![(0.0, 20.0), (0.0, 40.0), (20.0, 40.0), (20.0, 20.0)]),
                    vec![],
                ),
                sweep_dir_rad: 0.0,
                min_width_m: 20.0,
            },
        ];
        let sweeps: Vec<Sweep> = (0..5)
            .map(|k| Sweep {
                a: c(0.5, 0.5 + k as f64),
                b: c(19.5, 0.5 + k as f64),
                cell: if k < 3 { 0 } else { 1 },
            })
            .collect();
        let svg = SvgCanvas::new(&ws)
            .title("a <test> & more")
            .covered(&[cells[0].polygon.clone()], 0.3)
            .cells(&cells)
            .sweeps(&sweeps)
            .transitions(&[vec![c(19.5, 0.5), c(19.8, 1.0), c(19.5, 1.5)]])
            .polyline(
                &[c(1.0, 1.0), c(2.0, 3.0), c(4.0, 4.0)],
                Style::trajectory(),
            )
            .marker(c(0.5, 0.5), "O")
            .marker(c(19.5, 4.5), "X")
            .render();
        let names = balanced(&svg);
        assert_eq!(names[0], "svg");
        assert_eq!(names.iter().filter(|n| *n == "polyline").count(), 2);
        assert_eq!(svg.matches(r#"class="obstacle""#).count(), 1);
        assert_eq!(svg.matches(r#"class="cell""#).count(), 2);
        assert!(svg.contains(r#"<g id="sweeps""#));
        let sweep_group = &svg[svg.find(r#"<g id="sweeps""#).unwrap()..];
        let sweep_group = &sweep_group[..sweep_group.find("</g>").unwrap()];
        assert_eq!(sweep_group.matches("<line").count(), 5);
        assert!(
            svg.contains(r#"stroke-dasharray="5 3""#),
            "transitions dashed"
        );
        assert!(
            svg.contains(r#"fill-opacity="0.30""#),
            "covered area with opacity"
        );
        assert!(
            svg.contains("#0 · 3") && svg.contains("#1 · 2"),
            "cells labelled with index and sweeps"
        );
        assert!(svg.contains(">O</text>") && svg.contains(">X</text>"));
        assert!(svg.contains("a &lt;test&gt; &amp; more"), "title escaped");
        assert!(svg.contains(r#"<g id="scale-bar""#) && svg.contains(" m</text>"));
        for l in [
            "water",
            "obstacles",
            "covered",
            "cells (#index · sweeps)",
            "sweeps",
            "transitions",
            "flown trajectory",
        ] {
            assert!(
                svg.contains(&format!(">{}</text>", escape(l))),
                "legend lacks {l}"
            );
        }
        // Distinct pale colours for the cells: all channels light, no two alike.
        let colours: Vec<String> = (0..12).map(pale_colour).collect();
        for (i, c) in colours.iter().enumerate() {
            assert_eq!(c.len(), 7);
            let ch: Vec<u8> = (0..3)
                .map(|k| u8::from_str_radix(&c[1 + 2 * k..3 + 2 * k], 16).unwrap())
                .collect();
            assert!(ch.iter().all(|&v| v >= 150), "{c} is not pale");
            assert!(!colours[..i].contains(c));
        }
        // hsl(0, 65%, 82%) = rgb(239, 179, 179).
        assert_eq!(pale_colour(0), "#efb3b3", "hue 0 is a pale red");
    }

    #[test]
    fn east_is_right_and_north_is_up() {
        let ws = square();
        let canvas = SvgCanvas::new(&ws)
            .marker(c(20.0, 0.0), "N")
            .marker(c(0.0, 40.0), "E");
        let m = canvas.mapping();
        let (nx, ny) = m.px(c(20.0, 0.0)); // north-west corner
        let (ex, ey) = m.px(c(0.0, 40.0)); // south-east corner
        assert!(ex > nx, "east is to the right");
        assert!(ny < ey, "north is up (smaller SVG y)");
        // Metres scale equally on both axes.
        let (ox, oy) = m.px(c(0.0, 0.0));
        assert!(((ex - ox) / 40.0 - (oy - ny) / 20.0).abs() < 1e-9);
        // And the rendered circles sit where the mapping says, inside the view box.
        let svg = canvas.render();
        let circles: Vec<&str> = svg.split("<circle").skip(1).collect();
        assert_eq!(circles.len(), 2);
        assert!(
            (attr(circles[0], "cx") - nx).abs() < 0.01
                && (attr(circles[0], "cy") - ny).abs() < 0.01
        );
        let head = &svg[..svg.find('>').unwrap()];
        let (w, h) = (attr(head, "width"), attr(head, "height"));
        for t in circles {
            let (x, y) = (attr(t, "cx"), attr(t, "cy"));
            assert!(
                x > 0.0 && x < w && y > 0.0 && y < h,
                "({x}, {y}) outside {w} x {h}"
            );
        }
    }

    #[test]
    fn scale_bar_has_a_round_length_that_fits() {
        assert_eq!(nice_length(37.0), 20.0);
        assert_eq!(nice_length(7.0), 5.0);
        assert_eq!(nice_length(0.3), 0.2);
        assert_eq!(nice_length(100.0), 100.0);
        // A 400 m wide bay: about 80 m → a 50 m bar.
        let bay = Polygon::new(
            LineString::from(vec![(0.0, 0.0), (0.0, 400.0), (250.0, 400.0), (250.0, 0.0)]),
            vec![],
        );
        let svg = SvgCanvas::new(&bay).render();
        assert!(svg.contains(">50 m</text>"), "{svg}");
        balanced(&svg);
    }
}
