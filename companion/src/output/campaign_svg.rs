//! campaign.svg: the campaign's distributions for people. One strip plot per figure (true
//! coverage, mission time, max |e|/ρ, saturation of surge and of sway), one mark per vehicle:
//! a filled circle for a vehicle that succeeded, a red cross for one that did not, its index
//! and verdict in the mark's tooltip. The goal (coverage) and the funnel's edge (|e|/ρ = 1)
//! are drawn as lines.

use crate::mission::campaign::{Campaign, CampaignRow};
use std::fmt::Write;

const W: f64 = 900.0;
const LEFT: f64 = 170.0;
const RIGHT: f64 = 30.0;
const PANEL_H: f64 = 70.0;
const TOP: f64 = 60.0;

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A "nice" upper bound for an axis starting at `lo`.
fn nice_span(lo: f64, hi: f64) -> (f64, f64) {
    if hi.is_nan() || lo.is_nan() || hi <= lo {
        return (lo, lo + 1.0);
    }
    let span = hi - lo;
    let step = 10f64.powf(span.log10().floor());
    let lo_n = (lo / step).floor() * step;
    let hi_n = (hi / step).ceil() * step;
    (lo_n, if hi_n > lo_n { hi_n } else { lo_n + step })
}

struct Strip<'a> {
    title: String,
    values: Vec<(Option<f64>, &'a CampaignRow)>,
    /// Axis range; `None`: from the data.
    range: Option<(f64, f64)>,
    /// A reference line and its label.
    line: Option<(f64, &'static str)>,
    fmt: fn(f64) -> String,
}

fn panel(out: &mut String, y0: f64, s: &Strip) {
    let data: Vec<f64> = s
        .values
        .iter()
        .filter_map(|(v, _)| *v)
        .filter(|v| v.is_finite())
        .collect();
    let (lo, hi) = s.range.unwrap_or_else(|| {
        let lo = data.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = data.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        // The reference line is always on the axis, not clamped to its edge.
        let (lo, hi) = s.line.map_or((lo, hi), |(l, _)| (lo.min(l), hi.max(l)));
        if lo.is_finite() {
            nice_span(lo.min(hi), hi)
        } else {
            (0.0, 1.0)
        }
    });
    let x = |v: f64| LEFT + (v.clamp(lo, hi) - lo) / (hi - lo) * (W - LEFT - RIGHT);
    let mid = y0 + PANEL_H / 2.0;
    let _ = writeln!(
        out,
        r##"<text x="10" y="{:.1}" font-size="12">{}</text>"##,
        mid + 4.0,
        esc(&s.title)
    );
    let _ = writeln!(
        out,
        r##"<line x1="{LEFT}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#888"/>"##,
        y0 + PANEL_H - 12.0,
        W - RIGHT,
        y0 + PANEL_H - 12.0
    );
    for k in 0..=4 {
        let v = lo + (hi - lo) * k as f64 / 4.0;
        let _ = writeln!(
            out,
            r##"<text x="{:.1}" y="{:.1}" font-size="10" text-anchor="middle" fill="#555">{}</text>"##,
            x(v),
            y0 + PANEL_H,
            (s.fmt)(v)
        );
    }
    if let Some((l, label)) = s.line {
        let _ = writeln!(
            out,
            r##"<line x1="{0:.1}" y1="{1:.1}" x2="{0:.1}" y2="{2:.1}" stroke="#c80" stroke-dasharray="4 3"/><text x="{0:.1}" y="{3:.1}" font-size="10" fill="#c80" text-anchor="middle">{4}</text>"##,
            x(l),
            y0 + 4.0,
            y0 + PANEL_H - 12.0,
            y0 + 2.0,
            esc(label)
        );
    }
    let n = s.values.len().max(1) as f64;
    for (i, (v, r)) in s.values.iter().enumerate() {
        // Spread vertically by index so that equal values stay visible.
        let y = y0 + 10.0 + (PANEL_H - 26.0) * (i as f64 + 0.5) / n;
        let tip = format!(
            "vehicle {}: {} ({})",
            r.index,
            v.map_or("none".into(), s.fmt),
            r.verdict
        );
        let Some(v) = v.filter(|v| v.is_finite()) else {
            // No value (no ground truth, or the harness failed): a mark at the axis' start.
            let _ = writeln!(
                out,
                r##"<text x="{:.1}" y="{:.1}" font-size="9" fill="#c00"><title>{}</title>n/a</text>"##,
                LEFT - 22.0,
                y + 3.0,
                esc(&tip)
            );
            continue;
        };
        let cx = x(v);
        if r.success {
            let _ = writeln!(
                out,
                r##"<circle cx="{cx:.1}" cy="{y:.1}" r="3" fill="#2a7" fill-opacity="0.7"><title>{}</title></circle>"##,
                esc(&tip)
            );
        } else {
            let _ = writeln!(
                out,
                r##"<path d="M{:.1},{:.1}l8,8m0,-8l-8,8" stroke="#d00" stroke-width="2"><title>{}</title></path>"##,
                cx - 4.0,
                y - 4.0,
                esc(&tip)
            );
        }
    }
}

/// The SVG of a campaign.
pub fn svg(c: &Campaign) -> String {
    let s = &c.summary;
    let rows = &c.rows;
    let pct = |v: f64| format!("{:.0} %", 100.0 * v);
    let strips = [
        Strip {
            title: "coverage_true (seafloor)".into(),
            values: rows.iter().map(|r| (r.coverage_true, r)).collect(),
            range: None,
            line: Some((s.goal_coverage_true, "goal")),
            fmt: |v| format!("{v:.3}"),
        },
        Strip {
            title: "coverage (estimate)".into(),
            values: rows.iter().map(|r| (Some(r.coverage), r)).collect(),
            range: None,
            line: Some((s.goal_coverage_true, "goal")),
            fmt: |v| format!("{v:.3}"),
        },
        Strip {
            title: "mission time, s".into(),
            values: rows.iter().map(|r| (Some(r.mission_time_s), r)).collect(),
            range: None,
            line: None,
            fmt: |v| format!("{v:.0}"),
        },
        Strip {
            title: "max |e|/rho".into(),
            values: rows.iter().map(|r| (Some(r.max_error_ratio), r)).collect(),
            range: None,
            line: Some((1.0, "funnel")),
            fmt: |v| format!("{v:.2}"),
        },
        Strip {
            title: "saturated steps, surge".into(),
            values: rows.iter().map(|r| (Some(r.saturation[0]), r)).collect(),
            range: Some((
                0.0,
                rows.iter().map(|r| r.saturation[0]).fold(0.1, f64::max),
            )),
            line: None,
            fmt: pct,
        },
        Strip {
            title: "saturated steps, sway".into(),
            values: rows.iter().map(|r| (Some(r.saturation[1]), r)).collect(),
            range: Some((
                0.0,
                rows.iter().map(|r| r.saturation[1]).fold(0.1, f64::max),
            )),
            line: None,
            fmt: pct,
        },
    ];
    let h = TOP + strips.len() as f64 * (PANEL_H + 14.0) + 30.0;
    let mut out = String::new();
    let _ = writeln!(
        out,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{h:.0}" viewBox="0 0 {W} {h:.0}" font-family="sans-serif">"##
    );
    let _ = writeln!(out, r##"<rect width="100%" height="100%" fill="white"/>"##);
    let _ = writeln!(
        out,
        r##"<text x="10" y="22" font-size="15">{} vehicles, seed {}, navigation {}: {} of {} succeeded ({:.1} %, goal {:.0} %): {}</text>"##,
        s.vehicles,
        s.seed,
        esc(s.navigation),
        s.succeeded,
        s.vehicles,
        100.0 * s.fraction,
        100.0 * s.goal_fraction,
        if s.goal_met {
            "GOAL MET"
        } else {
            "GOAL NOT MET"
        }
    );
    let _ = writeln!(
        out,
        r##"<text x="10" y="42" font-size="11" fill="#555">success = completed, funnel held, coverage_true &#8805; {:.2}. Green: success; red cross: failure (hover: verdict). Exit statuses 0/1/2/3: {:?}</text>"##,
        s.goal_coverage_true, s.exit_statuses
    );
    for (k, strip) in strips.iter().enumerate() {
        panel(&mut out, TOP + k as f64 * (PANEL_H + 14.0), strip);
    }
    out.push_str("</svg>\n");
    out
}
