//! One controller step (target: under 5 µs in release), in three regimes: tracking near
//! the funnel floor (unsaturated), saturated (the implicit solve iterates most), and a
//! guidance + controller step in cruise mode.

use companion::config::controller::{GuidanceParams, PpcParams};
use companion::control::guidance::Guidance;
use companion::control::ppc::{Measurement, PpcState, Target, step};
use criterion::{Criterion, criterion_group, criterion_main};
use std::hint::black_box;

fn bench_step(c: &mut Criterion) {
    let p = PpcParams::default();
    let s = PpcState::new(0.0);
    let tracking = Measurement {
        t_s: 30.0,
        pos_ned_m: [10.02, 4.99],
        vel_ned_mps: [0.01, -0.02],
        yaw_rad: 0.4,
    };
    let target = Target::waypoint([10.0, 5.0]);
    let s_tracking = PpcState {
        t_last_s: 29.95,
        ..s
    };
    c.bench_function("ppc_step_tracking", |b| {
        b.iter(|| step(black_box(&s_tracking), &p, black_box(&tracking), &target))
    });
    // 10 s into a waypoint, 0.4 m off (ρ_p ≈ 0.52 m) and drifting away: above τ_max.
    let far = Measurement {
        t_s: 10.0,
        pos_ned_m: [9.65, 5.2],
        vel_ned_mps: [-0.4, 0.4],
        ..tracking
    };
    let s = PpcState {
        t_last_s: 9.95,
        ..s
    };
    let (_, out) = step(&s, &p, &far, &target);
    assert!(
        out.saturated.iter().any(|s| *s),
        "the saturated case must saturate"
    );
    c.bench_function("ppc_step_saturated", |b| {
        b.iter(|| step(black_box(&s), &p, black_box(&far), &target))
    });

    let path: Vec<[f64; 2]> = (0..200)
        .map(|k| {
            [
                if (k / 2) % 2 == 0 {
                    (k % 2) as f64 * 30.0
                } else {
                    (1 - k % 2) as f64 * 30.0
                },
                (k / 2) as f64,
            ]
        })
        .collect();
    let gp = GuidanceParams::default();
    let mut g = Guidance::new(&path, &[], &p, &gp).unwrap();
    let mut m = Measurement {
        t_s: 0.0,
        pos_ned_m: [0.0, 0.0],
        vel_ned_mps: [0.0, 0.0],
        yaw_rad: 0.0,
    };
    let mut st = PpcState::new(0.0);
    c.bench_function("guidance_plus_ppc_step_cruise", |b| {
        b.iter(|| {
            m.t_s += 0.05;
            let go = g.update(black_box(&m));
            if go.reset_funnel {
                st = st.reinit(m.t_s);
            }
            let (s1, o) = step(&st, &p, &m, &go.target);
            st = s1;
            // Follow the target loosely so the path is progressed along.
            m.pos_ned_m = go.target.pos_ned_m;
            black_box(o)
        })
    });
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
