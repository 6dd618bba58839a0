//! Time-series figures in the style of the paper's results: panels stacked over one
//! shared time axis, each with symmetric envelopes (a funnel ±ρ(t), a limit ±τ_max),
//! lines, shaded stretches (e.g. "funnel broken", "saturated"), and event ticks on the
//! time axis (e.g. waypoints). Same conventions as the map canvas: no dependency,
//! deterministic output, a legend of what is drawn, escaped text.
//!
//! Data are drawn as given; [`min_max_decimate`] thins long series to a few points a
//! pixel column while keeping every extreme.
//!
//! ```
//! use planner::svg::Style;
//! use planner::svg::chart::{Chart, Panel};
//! let t: Vec<f64> = (0..100).map(|k| k as f64 * 0.1).collect();
//! let e: Vec<(f64, f64)> = t.iter().map(|&t| (t, 0.5 * (-t).exp())).collect();
//! let rho: Vec<(f64, f64)> = t.iter().map(|&t| (t, 1.0)).collect();
//! let svg = Chart::new(0.0, 10.0)
//!     .title("example")
//!     .panel(
//!         Panel::new("e (m)", -1.2, 1.2)
//!             .envelope(&rho, "#999999", 0.2, "±ρ")
//!             .line(&e, Style::new("#1f77b4", 1.0).label("e")),
//!     )
//!     .render();
//! assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
//! ```

use super::{Style, SvgCanvas, escape, stroke_attrs};
use std::fmt::Write;

/// Left margin (y tick labels), pixels.
const LEFT_PX: f64 = 64.0;
const RIGHT_PX: f64 = 16.0;
/// Room above each panel for its label, pixels.
const PANEL_LABEL_PX: f64 = 18.0;
/// Under the last panel: time tick labels, then event labels, then the axis label.
const AXIS_PX: f64 = 58.0;

#[derive(Debug, Clone)]
enum Item {
    /// Filled between −y(t) and +y(t), outlined.
    Envelope {
        pts: Vec<(f64, f64)>,
        colour: String,
        opacity: f64,
        label: String,
    },
    /// Full-height shaded intervals of t.
    Spans {
        spans: Vec<(f64, f64)>,
        colour: String,
        opacity: f64,
        label: String,
    },
    Line(Vec<(f64, f64)>, Style),
}

/// One panel: a y range, and what is drawn in it (in the order added).
#[derive(Debug, Clone)]
pub struct Panel {
    label: String,
    y_min: f64,
    y_max: f64,
    items: Vec<Item>,
}

impl Panel {
    /// A panel titled `label` (say what is plotted, with units) showing y in
    /// [`y_min`, `y_max`]; whatever leaves it is clipped.
    pub fn new(label: &str, y_min: f64, y_max: f64) -> Self {
        let (lo, hi) = if y_max > y_min && y_min.is_finite() && y_max.is_finite() {
            (y_min, y_max)
        } else {
            (y_min.min(-1.0), y_max.max(1.0))
        };
        Panel {
            label: label.to_string(),
            y_min: lo,
            y_max: hi,
            items: Vec::new(),
        }
    }
    /// The band between −y(t) and +y(t) (a funnel), filled with `colour` at `opacity`
    /// and outlined in it.
    pub fn envelope(mut self, pts: &[(f64, f64)], colour: &str, opacity: f64, label: &str) -> Self {
        self.items.push(Item::Envelope {
            pts: pts.to_vec(),
            colour: colour.into(),
            opacity,
            label: label.into(),
        });
        self
    }
    /// Intervals of t shaded over the panel's height; each at least one pixel wide, so
    /// that a single step stays visible.
    pub fn spans(mut self, spans: &[(f64, f64)], colour: &str, opacity: f64, label: &str) -> Self {
        self.items.push(Item::Spans {
            spans: spans.to_vec(),
            colour: colour.into(),
            opacity,
            label: label.into(),
        });
        self
    }
    /// A polyline (t, y).
    pub fn line(mut self, pts: &[(f64, f64)], style: Style) -> Self {
        self.items.push(Item::Line(pts.to_vec(), style));
        self
    }
}

/// Builder of a figure of stacked panels over a shared t axis.
#[derive(Debug, Clone)]
pub struct Chart {
    t_min: f64,
    t_max: f64,
    title: Option<String>,
    subtitle: Option<String>,
    t_label: String,
    events: Vec<(f64, String)>,
    events_label: Option<String>,
    panels: Vec<Panel>,
    width_px: f64,
    panel_px: f64,
}

impl Chart {
    /// A chart over t in [`t_min`, `t_max`] (seconds unless [`Chart::t_label`] says
    /// otherwise).
    pub fn new(t_min: f64, t_max: f64) -> Self {
        let t_max = if t_max > t_min { t_max } else { t_min + 1.0 };
        Chart {
            t_min,
            t_max,
            title: None,
            subtitle: None,
            t_label: "t (s)".into(),
            events: Vec::new(),
            events_label: None,
            panels: Vec::new(),
            width_px: 1100.0,
            panel_px: 150.0,
        }
    }
    pub fn title(mut self, t: &str) -> Self {
        self.title = Some(t.into());
        self
    }
    /// Smaller lines under the title, one per line of `t`.
    pub fn subtitle(mut self, t: &str) -> Self {
        self.subtitle = Some(t.into());
        self
    }
    pub fn t_label(mut self, l: &str) -> Self {
        self.t_label = l.into();
        self
    }
    /// Events on the time axis, drawn as ticks under every panel; their labels under the
    /// last one where they have room (at least 18 px apart). `label` names them in the
    /// legend.
    pub fn events(mut self, events: &[(f64, String)], label: &str) -> Self {
        self.events = events.to_vec();
        self.events_label = Some(label.into());
        self
    }
    pub fn panel(mut self, p: Panel) -> Self {
        self.panels.push(p);
        self
    }
    pub fn width_px(mut self, w: f64) -> Self {
        self.width_px = w.max(300.0);
        self
    }
    /// Height of each panel, pixels (default 150).
    pub fn panel_px(mut self, h: f64) -> Self {
        self.panel_px = h.max(40.0);
        self
    }
    /// Width of the plotting area, pixels: the resolution data need.
    pub fn plot_width_px(&self) -> f64 {
        self.width_px - LEFT_PX - RIGHT_PX
    }

    /// The SVG document.
    pub fn render(&self) -> String {
        let w = self.width_px;
        let pw = self.plot_width_px();
        let sub_lines: Vec<&str> = self
            .subtitle
            .as_deref()
            .map(|t| t.lines().collect())
            .unwrap_or_default();
        let top = match (&self.title, sub_lines.len()) {
            (_, n) if n > 0 => 40.0 + 16.0 * n as f64,
            (Some(_), _) => 36.0,
            _ => 8.0,
        };
        let tx = |t: f64| LEFT_PX + (t - self.t_min) / (self.t_max - self.t_min) * pw;
        let mut s = String::new();
        let mut legend: Vec<(String, String)> = Vec::new();
        let mut add_legend = |attrs: String, label: &str| {
            if !label.is_empty() && !legend.iter().any(|(_, l)| l == label) {
                legend.push((attrs, label.to_string()));
            }
        };
        let t_ticks = ticks(self.t_min, self.t_max, (pw / 90.0).max(2.0));
        let mut y0 = top;
        for (k, p) in self.panels.iter().enumerate() {
            let py = y0 + PANEL_LABEL_PX;
            let ph = self.panel_px;
            let ty = |y: f64| py + (p.y_max - y) / (p.y_max - p.y_min) * ph;
            let _ = writeln!(
                s,
                r#"<text class="panel-label" x="{LEFT_PX:.1}" y="{:.1}" font-weight="bold">{}</text>"#,
                py - 5.0,
                escape(&p.label)
            );
            let _ = writeln!(
                s,
                r#"<clipPath id="clip{k}"><rect x="{LEFT_PX:.1}" y="{py:.1}" width="{pw:.1}" height="{ph:.1}"/></clipPath>"#
            );
            // Grid: time ticks and y ticks, pale.
            let _ = writeln!(s, r##"<g stroke="#e4e4e4" stroke-width="1">"##);
            for &t in &t_ticks {
                let _ = writeln!(
                    s,
                    r#"<line x1="{0:.1}" y1="{py:.1}" x2="{0:.1}" y2="{1:.1}"/>"#,
                    tx(t),
                    py + ph
                );
            }
            let y_ticks = ticks(p.y_min, p.y_max, (ph / 35.0).max(2.0));
            for &y in &y_ticks {
                let _ = writeln!(
                    s,
                    r#"<line x1="{LEFT_PX:.1}" y1="{0:.1}" x2="{1:.1}" y2="{0:.1}"/>"#,
                    ty(y),
                    LEFT_PX + pw
                );
            }
            let _ = writeln!(s, "</g>");
            let _ = writeln!(s, r#"<g clip-path="url(#clip{k})">"#);
            for it in &p.items {
                match it {
                    Item::Spans {
                        spans,
                        colour,
                        opacity,
                        label,
                    } => {
                        if spans.is_empty() {
                            continue;
                        }
                        let fill =
                            format!(r#"fill="{}" fill-opacity="{opacity:.2}""#, escape(colour));
                        let _ = writeln!(s, r#"<g class="spans" {fill}>"#);
                        for &(a, b) in spans {
                            let (xa, xb) = (tx(a), tx(b));
                            let _ = writeln!(
                                s,
                                r#"<rect x="{xa:.1}" y="{py:.1}" width="{:.1}" height="{ph:.1}"/>"#,
                                (xb - xa).max(1.0)
                            );
                        }
                        let _ = writeln!(s, "</g>");
                        add_legend(fill, label);
                    }
                    Item::Envelope {
                        pts,
                        colour,
                        opacity,
                        label,
                    } => {
                        if pts.is_empty() {
                            continue;
                        }
                        let mut d = String::new();
                        for (i, &(t, y)) in pts.iter().enumerate() {
                            let _ = write!(
                                d,
                                "{}{:.1},{:.1} ",
                                if i == 0 { "M" } else { "L" },
                                tx(t),
                                ty(y.abs())
                            );
                        }
                        for &(t, y) in pts.iter().rev() {
                            let _ = write!(d, "L{:.1},{:.1} ", tx(t), ty(-y.abs()));
                        }
                        d.push('Z');
                        let c = escape(colour);
                        let _ = writeln!(
                            s,
                            r#"<path class="envelope" d="{d}" fill="{c}" fill-opacity="{opacity:.2}" stroke="{c}" stroke-width="1"/>"#
                        );
                        add_legend(
                            format!(r#"fill="{c}" fill-opacity="{opacity:.2}" stroke="{c}""#),
                            label,
                        );
                    }
                    Item::Line(pts, st) => {
                        let mut d = String::new();
                        for &(t, y) in pts {
                            let _ = write!(d, "{:.1},{:.1} ", tx(t), ty(y));
                        }
                        let _ = writeln!(
                            s,
                            r#"<polyline fill="none" {} points="{}"/>"#,
                            stroke_attrs(st),
                            d.trim_end()
                        );
                        if let Some(l) = &st.label {
                            add_legend(stroke_attrs(st), l);
                        }
                    }
                }
            }
            let _ = writeln!(s, "</g>");
            // Frame, zero line, y tick labels.
            let _ = writeln!(
                s,
                r##"<rect x="{LEFT_PX:.1}" y="{py:.1}" width="{pw:.1}" height="{ph:.1}" fill="none" stroke="#404040" stroke-width="1"/>"##
            );
            if p.y_min < 0.0 && p.y_max > 0.0 {
                let _ = writeln!(
                    s,
                    r##"<line x1="{LEFT_PX:.1}" y1="{0:.1}" x2="{1:.1}" y2="{0:.1}" stroke="#808080" stroke-width="0.8"/>"##,
                    ty(0.0),
                    LEFT_PX + pw
                );
            }
            let _ = writeln!(s, r#"<g font-size="10" text-anchor="end">"#);
            for &y in &y_ticks {
                let _ = writeln!(
                    s,
                    r#"<text x="{:.1}" y="{:.1}">{}</text>"#,
                    LEFT_PX - 4.0,
                    ty(y) + 3.5,
                    fmt_tick(y, &y_ticks)
                );
            }
            let _ = writeln!(s, "</g>");
            // Event ticks along the panel's bottom edge.
            if !self.events.is_empty() {
                let _ = writeln!(
                    s,
                    r##"<g class="events" stroke="#6a3d9a" stroke-width="1">"##
                );
                for (t, _) in &self.events {
                    if *t >= self.t_min && *t <= self.t_max {
                        let _ = writeln!(
                            s,
                            r#"<line x1="{0:.1}" y1="{1:.1}" x2="{0:.1}" y2="{2:.1}"/>"#,
                            tx(*t),
                            py + ph - 6.0,
                            py + ph
                        );
                    }
                }
                let _ = writeln!(s, "</g>");
            }
            y0 = py + ph + 10.0;
        }
        // The time axis under the last panel.
        let axis_y = y0 - 10.0;
        let _ = writeln!(s, r#"<g font-size="10" text-anchor="middle">"#);
        for &t in &t_ticks {
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}">{}</text>"#,
                tx(t),
                axis_y + 13.0,
                fmt_tick(t, &t_ticks)
            );
        }
        let _ = writeln!(s, "</g>");
        if !self.events.is_empty() {
            let _ = writeln!(
                s,
                r##"<g class="event-labels" font-size="9" fill="#6a3d9a" text-anchor="middle">"##
            );
            let mut last_x = f64::NEG_INFINITY;
            for (t, l) in &self.events {
                let x = tx(*t);
                if *t >= self.t_min && *t <= self.t_max && x - last_x >= 18.0 && !l.is_empty() {
                    let _ = writeln!(
                        s,
                        r#"<text x="{x:.1}" y="{:.1}">{}</text>"#,
                        axis_y + 26.0,
                        escape(l)
                    );
                    last_x = x;
                }
            }
            let _ = writeln!(s, "</g>");
            if let Some(l) = &self.events_label {
                add_legend(r##"stroke="#6a3d9a" stroke-width="1""##.into(), l);
            }
        }
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            LEFT_PX + pw / 2.0,
            axis_y + 42.0,
            escape(&self.t_label)
        );
        let legend_y = axis_y + AXIS_PX;
        let cols = ((w - 2.0 * LEFT_PX) / super::LEGEND_COLUMN_PX)
            .floor()
            .max(1.0) as usize;
        let rows = legend.len().div_ceil(cols);
        SvgCanvas::legend(&mut s, &legend, LEFT_PX, legend_y, cols);
        let height = legend_y + super::LEGEND_ROW_PX * rows as f64 + 10.0;
        if let Some(t) = &self.title {
            let _ = writeln!(
                s,
                r#"<text class="title" x="{LEFT_PX:.1}" y="22" font-size="{:.1}" font-weight="bold">{}</text>"#,
                16.0f64.min((w - LEFT_PX - RIGHT_PX) / (0.6 * t.chars().count().max(1) as f64)),
                escape(t)
            );
        }
        for (i, t) in sub_lines.iter().enumerate() {
            let _ = writeln!(
                s,
                r#"<text class="subtitle" x="{LEFT_PX:.1}" y="{:.1}" font-size="{:.1}">{}</text>"#,
                42.0 + 16.0 * i as f64,
                12.0f64.min((w - LEFT_PX - RIGHT_PX) / (0.55 * t.chars().count().max(1) as f64)),
                escape(t)
            );
        }
        let mut doc = String::with_capacity(s.len() + 300);
        let _ = writeln!(
            doc,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w:.0}" height="{height:.0}" viewBox="0 0 {w:.0} {height:.0}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(
            doc,
            r#"<rect x="0" y="0" width="{w:.0}" height="{height:.0}" fill="white"/>"#
        );
        doc.push_str(&s);
        doc.push_str("</svg>\n");
        doc
    }
}

/// Round tick values (1, 2 or 5 × 10^k apart) in [lo, hi], about `n` of them.
fn ticks(lo: f64, hi: f64, n: f64) -> Vec<f64> {
    let raw = (hi - lo) / n.max(1.0);
    if !(raw.is_finite() && raw > 0.0) {
        return vec![lo];
    }
    let p = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|k| k * p)
        .find(|&s| s >= raw)
        .unwrap_or(10.0 * p);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

/// A tick label with as many decimals as the tick step needs.
fn fmt_tick(v: f64, all: &[f64]) -> String {
    let step = all.windows(2).map(|w| w[1] - w[0]).next().unwrap_or(1.0);
    let decimals = if step >= 1.0 {
        0
    } else {
        (-step.log10()).ceil().clamp(0.0, 6.0) as usize
    };
    let v = if v.abs() < step * 1e-9 { 0.0 } else { v };
    format!("{v:.decimals$}")
}

/// The indices of `ys` to draw when `ts` (non-decreasing) is shown over `bins` pixel
/// columns spanning [`t_min`, `t_max`]: in each column the first, the smallest, the largest
/// and the last sample, in their order. Every extreme survives, the shape at pixel
/// resolution too; at most 4 points a column. Series short enough are kept whole.
pub fn min_max_decimate(ts: &[f64], ys: &[f64], t_min: f64, t_max: f64, bins: usize) -> Vec<usize> {
    let n = ts.len().min(ys.len());
    let bins = bins.max(1);
    if n <= 4 * bins || t_max <= t_min {
        return (0..n).collect();
    }
    let col = |t: f64| {
        (((t - t_min) / (t_max - t_min) * bins as f64)
            .floor()
            .max(0.0) as usize)
            .min(bins - 1)
    };
    let mut out = Vec::with_capacity(4 * bins);
    let mut i = 0;
    while i < n {
        let c = col(ts[i]);
        let start = i;
        let (mut lo, mut hi) = (i, i);
        while i < n && col(ts[i]) == c {
            if ys[i] < ys[lo] {
                lo = i;
            }
            if ys[i] > ys[hi] {
                hi = i;
            }
            i += 1;
        }
        let mut keep = [start, lo, hi, i - 1];
        keep.sort_unstable();
        for k in keep {
            if out.last() != Some(&k) {
                out.push(k);
            }
        }
    }
    out
}

/// The stretches of t where `flags` holds, as (first t, last t) of each run of rows; runs
/// closer than `merge_s` are merged (so a chattering flag stays a bounded number of
/// rectangles).
pub fn spans(ts: &[f64], flags: &[bool], merge_s: f64) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    let mut run: Option<(f64, f64)> = None;
    for (&t, &f) in ts.iter().zip(flags) {
        if f {
            run = Some(match run {
                Some((a, _)) => (a, t),
                None => (t, t),
            });
        } else if let Some(r) = run.take() {
            push_span(&mut out, r, merge_s);
        }
    }
    if let Some(r) = run {
        push_span(&mut out, r, merge_s);
    }
    out
}

fn push_span(out: &mut Vec<(f64, f64)>, r: (f64, f64), merge_s: f64) {
    match out.last_mut() {
        Some(last) if r.0 - last.1 <= merge_s => last.1 = r.1,
        _ => out.push(r),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_every_extreme_and_bounds_the_count() {
        // 60,000 samples (3,000 s at 20 Hz) of a noisy signal with one spike.
        let n = 60_000;
        let ts: Vec<f64> = (0..n).map(|k| k as f64 * 0.05).collect();
        let mut ys: Vec<f64> = (0..n).map(|k| ((k as f64) * 0.37).sin()).collect();
        ys[31_234] = 9.0;
        ys[47_000] = -7.0;
        let keep = min_max_decimate(&ts, &ys, 0.0, 3000.0, 1000);
        assert!(keep.len() <= 4000, "{}", keep.len());
        assert!(keep.contains(&31_234) && keep.contains(&47_000));
        assert!(keep.windows(2).all(|w| w[0] < w[1]));
        assert_eq!((keep[0], *keep.last().unwrap()), (0, n - 1));
        // In every column the kept extremes are the column's extremes.
        let col = |t: f64| (t / 3.0).floor() as usize;
        for c in [0usize, 417, 999] {
            let idx: Vec<usize> = (0..n).filter(|&i| col(ts[i]) == c).collect();
            let max = idx.iter().map(|&i| ys[i]).fold(f64::MIN, f64::max);
            let kept_max = keep
                .iter()
                .filter(|&&i| col(ts[i]) == c)
                .map(|&i| ys[i])
                .fold(f64::MIN, f64::max);
            assert_eq!(max, kept_max);
        }
        // Short series are kept whole.
        assert_eq!(
            min_max_decimate(&ts[..100], &ys[..100], 0.0, 5.0, 1000).len(),
            100
        );
    }

    #[test]
    fn spans_cover_the_flagged_runs_and_merge_close_ones() {
        let ts: Vec<f64> = (0..10).map(|k| k as f64).collect();
        let f = [
            false, true, true, false, false, false, true, false, true, true,
        ];
        assert_eq!(
            spans(&ts, &f, 0.5),
            vec![(1.0, 2.0), (6.0, 6.0), (8.0, 9.0)]
        );
        assert_eq!(spans(&ts, &f, 2.0), vec![(1.0, 2.0), (6.0, 9.0)]);
        assert!(spans(&ts, &[false; 10], 1.0).is_empty());
    }

    #[test]
    fn ticks_are_round_and_inside() {
        assert_eq!(ticks(0.0, 10.0, 5.0), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        let t = ticks(-0.37, 0.37, 4.0);
        assert_eq!(t, vec![-0.2, 0.0, 0.2]);
        assert_eq!(fmt_tick(0.2, &t), "0.2");
        assert_eq!(fmt_tick(1500.0, &ticks(0.0, 3000.0, 6.0)), "1500");
    }

    #[test]
    fn a_chart_is_well_formed_and_draws_what_it_is_given() {
        let pts: Vec<(f64, f64)> = (0..50)
            .map(|k| (k as f64, (k as f64 * 0.2).sin()))
            .collect();
        let svg = Chart::new(0.0, 49.0)
            .title("verdict & details")
            .subtitle("more <detail>")
            .events(
                &[
                    (10.0, "wp-a".into()),
                    (10.5, "wp-b".into()),
                    (30.0, "wp-c".into()),
                ],
                "waypoints",
            )
            .panel(
                Panel::new("surge e (m)", -1.5, 1.5)
                    .spans(&[(5.0, 7.0)], "#d62728", 0.3, "funnel broken")
                    .envelope(&[(0.0, 1.0), (49.0, 0.5)], "#7f7f7f", 0.15, "±ρ_p")
                    .line(&pts, Style::new("#1f77b4", 1.0).label("e")),
            )
            .panel(Panel::new("surge τ", -0.6, 0.6).line(&pts, Style::new("#000000", 1.0)))
            .render();
        let seen = super::super::tests::balanced(&svg);
        assert_eq!(seen.iter().filter(|n| *n == "clipPath").count(), 2);
        assert_eq!(seen.iter().filter(|n| *n == "polyline").count(), 2);
        assert!(svg.contains("verdict &amp; details") && svg.contains("more &lt;detail&gt;"));
        for l in ["funnel broken", "±ρ_p", "waypoints", ">e<"] {
            assert!(svg.contains(l), "{l}");
        }
        // Events 10 and 10.5 s are closer than 18 px at this scale: only one label.
        assert!(svg.contains(">wp-a<") && !svg.contains(">wp-b<") && svg.contains(">wp-c<"));
    }
}
