//! funnel.svg: the paper's result plots for a flown mission, from control.csv. Per body
//! axis (surge, sway) two panels over the mission time: the position error e(t) inside
//! its funnel ±ρ_p(t), and the thrust sent sat(τ)(t) inside ±τ_max (with the law's
//! unsaturated demand τ). Stretches where the funnel was broken (red) are shaded in the
//! error panel, those where τ was saturated (orange) in the thrust panel right below, so
//! that a break lines up with its cause; waypoints (changes of `waypoint_index`) are
//! ticks on the time axis.
//! The title gives the verdict, the subtitle where the worst break was.
//!
//! Long missions are thinned to at most four samples a pixel column, keeping every
//! column's extremes ([`planner::svg::chart::min_max_decimate`]): 60,000 rows come to
//! about 0.5 MB.

use crate::output::csvlog::ControlRecord;
use planner::svg::Style;
use planner::svg::chart::{Chart, Panel, min_max_decimate, spans};

const AXES: [&str; 2] = ["surge", "sway"];
const BROKEN: &str = "#d62728";
const SATURATED: &str = "#ff7f0e";

/// What the rows say about the funnels, for the title and the tests.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FunnelSummary {
    /// Rows where |e| reached ρ_p on some axis (= report.json's funnel_violations).
    pub broken_steps: u64,
    /// Rows broken per axis.
    pub broken_steps_axis: [u64; 2],
    /// Of the broken rows of an axis, those where that axis's τ was saturated.
    pub broken_and_saturated_axis: [u64; 2],
    pub saturated_steps_axis: [u64; 2],
    /// Largest |e|/ρ_p, its axis, time and waypoint index.
    pub max_error_ratio: f64,
    pub worst_axis: usize,
    pub worst_t_s: f64,
    pub worst_waypoint: usize,
    /// First broken row: time and waypoint index.
    pub first_break: Option<(f64, usize)>,
}

/// |τ| at the saturation level of that step, as the law decided it (control.csv's
/// `saturated_*`).
fn saturated(r: &ControlRecord, i: usize) -> bool {
    r.saturated[i]
}

pub fn summarise(rows: &[ControlRecord]) -> FunnelSummary {
    let mut s = FunnelSummary::default();
    for r in rows {
        for i in 0..2 {
            let ratio = r.e_m[i].abs() / r.rho_p_m[i].max(1e-12);
            if ratio > s.max_error_ratio {
                s.max_error_ratio = ratio;
                s.worst_axis = i;
                s.worst_t_s = r.t_s;
                s.worst_waypoint = r.waypoint_index;
            }
            let sat = saturated(r, i);
            s.saturated_steps_axis[i] += sat as u64;
            if r.funnel_broken_p[i] {
                s.broken_steps_axis[i] += 1;
                s.broken_and_saturated_axis[i] += sat as u64;
            }
        }
        if r.funnel_broken_p.iter().any(|&b| b) {
            s.broken_steps += 1;
            s.first_break.get_or_insert((r.t_s, r.waypoint_index));
        }
    }
    s
}

/// The verdict and the detail line.
fn titles(name: &str, s: &FunnelSummary, rows: usize, waypoints_total: usize) -> (String, String) {
    let pct = |n: u64, d: u64| 100.0 * n as f64 / d.max(1) as f64;
    // A few saturated steps must not read as "0.0 %".
    let share = |n: u64| {
        if n == 0 {
            "none".into()
        } else if pct(n, rows as u64) >= 0.1 {
            format!("{:.1} %", pct(n, rows as u64))
        } else {
            format!("{n} steps")
        }
    };
    let sat = format!(
        "τ saturated: surge {}, sway {} of {rows} steps",
        share(s.saturated_steps_axis[0]),
        share(s.saturated_steps_axis[1])
    );
    if s.broken_steps == 0 {
        (
            format!(
                "{name}: funnel held — max |e|/ρ_p {:.2} ({} at t = {:.0} s)",
                s.max_error_ratio, AXES[s.worst_axis], s.worst_t_s
            ),
            sat,
        )
    } else {
        let (t1, w1) = s.first_break.unwrap_or_default();
        let why: Vec<String> = (0..2)
            .filter(|&i| s.broken_steps_axis[i] > 0)
            .map(|i| {
                format!(
                    "{} {} steps broken, τ saturated in {:.0} % of them",
                    AXES[i],
                    s.broken_steps_axis[i],
                    pct(s.broken_and_saturated_axis[i], s.broken_steps_axis[i])
                )
            })
            .collect();
        (
            format!(
                "{name}: FUNNEL BROKEN on {} steps — max |e|/ρ_p {:.2} ({} at t = {:.0} s, waypoint {} of {waypoints_total})",
                s.broken_steps,
                s.max_error_ratio,
                AXES[s.worst_axis],
                s.worst_t_s,
                s.worst_waypoint
            ),
            format!(
                "first break at t = {t1:.0} s (waypoint {w1}); {}\n{sat}",
                why.join("; ")
            ),
        )
    }
}

/// funnel.svg for `rows` (control.csv) of a mission over workspace `name`; `tau_max` is the
/// configured saturation level, the limit drawn is the one each row flew.
pub fn svg(
    rows: &[ControlRecord],
    tau_max: [f64; 2],
    name: &str,
    waypoints_total: usize,
) -> String {
    let summary = summarise(rows);
    let (title, subtitle) = titles(name, &summary, rows.len(), waypoints_total);
    let (t0, t1) = match (rows.first(), rows.last()) {
        (Some(a), Some(b)) => (a.t_s, b.t_s),
        _ => (0.0, 1.0),
    };
    let mut chart = Chart::new(t0, t1.max(t0 + 1e-3))
        .title(&title)
        .subtitle(&subtitle)
        .t_label("mission time t (s, vehicle clock)");
    let bins = chart.plot_width_px().round() as usize;
    let t_end = t1.max(t0 + 1e-3);
    let px_s = (t_end - t0) / bins.max(1) as f64;
    let ts: Vec<f64> = rows.iter().map(|r| r.t_s).collect();
    let series = |f: &dyn Fn(&ControlRecord) -> f64| -> Vec<(f64, f64)> {
        let ys: Vec<f64> = rows.iter().map(f).collect();
        min_max_decimate(&ts, &ys, t0, t_end, bins)
            .into_iter()
            .map(|k| (ts[k], ys[k]))
            .collect()
    };
    let mut events = Vec::new();
    for w in rows.windows(2) {
        if w[1].waypoint_index != w[0].waypoint_index {
            events.push((w[1].t_s, w[1].waypoint_index.to_string()));
        }
    }
    chart = chart.events(&events, "waypoint reached (index)");
    for i in 0..2 {
        let broken: Vec<bool> = rows.iter().map(|r| r.funnel_broken_p[i]).collect();
        let sat: Vec<bool> = rows.iter().map(|r| saturated(r, i)).collect();
        let broken = spans(&ts, &broken, px_s);
        let sat = spans(&ts, &sat, px_s);
        let e = series(&|r| r.e_m[i]);
        let rho = series(&|r| r.rho_p_m[i]);
        // The scale: the error at its largest, and twice ρ_p where it mostly is (the
        // median); ρ_p0 after each funnel reset would squash the steady part, so the
        // funnel's mouth is clipped at the panel's edge.
        let max_e = rows.iter().map(|r| r.e_m[i].abs()).fold(0.0, f64::max);
        let mut rhos: Vec<f64> = rows.iter().map(|r| r.rho_p_m[i]).collect();
        rhos.sort_by(f64::total_cmp);
        let rho_typ = rhos.get(rhos.len() / 2).copied().unwrap_or(1.0);
        let lim_e = (1.15 * max_e).max(2.0 * rho_typ).max(1e-3);
        let lim_tau = 1.35 * tau_max[i].max(1e-3);
        // The level flown: τ_max, or less where the pilot gain limits it.
        let flown = series(&|r| r.tau_max[i]);
        let flown_max = rows.iter().map(|r| r.tau_max[i]).fold(0.0, f64::max);
        // Breaks shaded in the error panel, saturation in the thrust panel right below
        // it: a break lines up with its cause.
        chart = chart
            .panel(
                Panel::new(
                    &format!("{}: position error e (m) inside ±ρ_p", AXES[i]),
                    -lim_e,
                    lim_e,
                )
                .spans(&broken, BROKEN, 0.30, "funnel broken (|e| ≥ ρ_p)")
                .envelope(&rho, "#7f7f7f", 0.16, "funnel ±ρ_p(t)")
                .line(&e, Style::new("#1f4e9c", 1.0).label("error e(t)")),
            )
            .panel(
                Panel::new(
                    &if flown_max < tau_max[i] - 1e-9 {
                        format!(
                            "{}: thrust τ (normalised) inside ±τ_max = {:.3} flown (configured {:.2})",
                            AXES[i], flown_max, tau_max[i]
                        )
                    } else {
                        format!(
                            "{}: thrust τ (normalised) inside ±τ_max = {:.2}",
                            AXES[i], tau_max[i]
                        )
                    },
                    -lim_tau,
                    lim_tau,
                )
                .spans(&sat, SATURATED, 0.25, "τ saturated (|τ| ≥ τ_max)")
                .envelope(&flown, "#7f7f7f", 0.10, "limit ±τ_max flown")
                .line(
                    &series(&|r| r.tau[i]),
                    Style::new("#8c564b", 0.8)
                        .opacity(0.8)
                        .label("τ asked by the law"),
                )
                .line(
                    &series(&|r| r.tau_sat[i]),
                    Style::new("#202020", 1.0).label("sat(τ) sent"),
                ),
            );
    }
    chart.render()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 3,000 s at 20 Hz: a funnel held except 10 s from t = 2150 s (rows 43,000 to
    /// 43,199) where τ is saturated and the error leaves ρ_p.
    fn mission() -> Vec<ControlRecord> {
        (0..60_000usize)
            .map(|k| {
                let t = k as f64 * 0.05;
                let bad = (43_000..43_200).contains(&k);
                let rho = 0.1 + 1.9 * (-0.15 * (t % 200.0)).exp();
                let e = if bad {
                    0.12 + 0.0005 * (k - 43_000) as f64
                } else {
                    0.05 * (t * 0.7).sin()
                };
                let tau = if bad { 0.9 } else { 0.2 * (t * 0.3).sin() };
                ControlRecord {
                    t_s: t,
                    waypoint_index: k / 600,
                    e_m: [e, 0.3 * e],
                    rho_p_m: [rho, rho],
                    tau: [tau, 0.1],
                    tau_sat: [tau.clamp(-0.3, 0.3), 0.1],
                    funnel_broken_p: [bad, false],
                    tau_max: [0.3, 0.5],
                    saturated: [tau.abs() >= 0.3, false],
                    ..Default::default()
                }
            })
            .collect()
    }

    #[test]
    fn summary_tells_where_and_why_the_funnel_broke() {
        let rows = mission();
        let s = summarise(&rows);
        assert_eq!(s.broken_steps, 200);
        assert_eq!(s.broken_steps_axis, [200, 0]);
        assert_eq!(s.broken_and_saturated_axis[0], 200);
        assert_eq!(s.first_break.unwrap(), (rows[43_000].t_s, 71));
        assert_eq!((s.worst_axis, s.worst_t_s), (0, rows[43_199].t_s));
        let worst = &rows[43_199];
        assert_eq!(s.max_error_ratio, worst.e_m[0] / worst.rho_p_m[0]);
    }

    #[test]
    fn a_long_mission_gives_a_small_readable_picture() {
        let rows = mission();
        let svg = svg(&rows, [0.3, 0.5], "test", 101);
        assert!(svg.len() < 2_000_000, "{} bytes", svg.len());
        assert!(
            svg.contains("test: FUNNEL BROKEN on 200 steps"),
            "{}",
            &svg[..800]
        );
        assert!(svg.contains("waypoint 71 of 101"));
        assert!(svg.contains("surge 200 steps broken, τ saturated in 100 % of them"));
        // The broken stretch is shaded in the surge error panel, as one rectangle, and
        // the saturated one in the surge thrust panel; none in sway.
        let group = format!(r#"<g class="spans" fill="{BROKEN}""#);
        assert_eq!(svg.matches(&group).count(), 1);
        let sat_group = format!(r#"<g class="spans" fill="{SATURATED}""#);
        assert_eq!(svg.matches(&sat_group).count(), 1);
        for g in svg.split(&group).skip(1) {
            let body = &g[..g.find("</g>").unwrap()];
            assert_eq!(body.matches("<rect").count(), 1);
        }
        assert_eq!(svg.matches("<clipPath").count(), 4);
        assert!(svg.contains(">99</text>"), "the last waypoint is labelled");
        // A held funnel says so, and shades no break.
        let mut ok = rows.clone();
        for r in &mut ok {
            r.funnel_broken_p = [false, false];
        }
        let svg_ok = super::svg(&ok, [0.3, 0.5], "test", 101);
        assert!(svg_ok.contains("test: funnel held"));
        assert_eq!(svg_ok.matches(&group).count(), 0);
    }
}
