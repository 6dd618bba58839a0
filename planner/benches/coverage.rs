//! `coverage` on the sizes the companion meets: a flown trajectory of 100k samples
//! (20 Hz for 83 min) over a 400 m × 250 m workspace with a 1 m footprint.

use criterion::{Criterion, criterion_group, criterion_main};
use geo::{Coord, LineString, Polygon, coord};
use planner::coverage::coverage;
use std::hint::black_box;

fn bench_coverage(c: &mut Criterion) {
    let hole = LineString::from(vec![
        (150.0, 100.0),
        (150.0, 150.0),
        (250.0, 150.0),
        (250.0, 100.0),
        (150.0, 100.0),
    ]);
    let water = Polygon::new(
        LineString::from(vec![
            (0.0, 0.0),
            (400.0, 0.0),
            (400.0, 250.0),
            (0.0, 250.0),
            (0.0, 0.0),
        ]),
        vec![hole],
    );
    // A lawnmower sampled every 0.05 m with a small wiggle, 100k points (~5 km).
    let mut path: Vec<Coord<f64>> = Vec::with_capacity(100_000);
    let (mut x, mut y, mut dir) = (0.5f64, 0.5f64, 1.0f64);
    while path.len() < 100_000 {
        path.push(coord! { x: x, y: y + 0.03 * (path.len() as f64 * 0.1).sin() });
        x += 0.05 * dir;
        if !(0.5..=399.5).contains(&x) {
            dir = -dir;
            x = x.clamp(0.5, 399.5);
            y += 1.0;
        }
    }
    let mut g = c.benchmark_group("coverage");
    g.sample_size(10);
    g.bench_function("100k_points_400x250m_r0.5", |b| {
        b.iter(|| coverage(black_box(&water), black_box(&path), 0.5))
    });
    g.finish();
}

criterion_group!(benches, bench_coverage);
criterion_main!(benches);
