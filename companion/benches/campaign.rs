//! The robustness campaign's throughput (vehicles per second): `companion::mission::campaign::run`
//! over two perturbed vehicles on the 10 m × 6 m box (six sweeps, 59 m), in-process and in
//! lockstep, on one thread, with perfect navigation and with dvl-a50. Each vehicle is a whole
//! flight (boot, arming, dive, the box, the wind-down): criterion's "elements/s" is vehicles per
//! second. The estimator's own cost: `cargo bench -p vehicle-emu --bench emu -- navigation`.

use companion::config::campaign::CampaignParams;
use companion::config::mission::Mission;
use companion::mission::campaign::{CampaignSetup, NavigationSpread, run};
use companion::mission::supervisor::{ActuatorSetup, SupervisorParams};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use vehicle_emu::model::navigation::Preset;

fn box_plan() -> planner::Plan {
    let mut path = Vec::new();
    for i in 0..6 {
        let y = 0.5 + i as f64;
        let (a, b) = if i % 2 == 0 { (0.5, 9.5) } else { (9.5, 0.5) };
        path.push([a, y]);
        path.push([b, y]);
    }
    serde_json::from_value(serde_json::json!({
        "workspace": {"name": "box", "footprint_m": 1.0,
            "boundary": [[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]], "obstacles": []},
        "decomposition": "none", "transitions": "straight", "num_sweeps": 6, "num_turns": 5,
        "sweep_length_m": 54.0, "transition_length_m": 5.0, "path_length_m": 59.0,
        "path": path, "legs": [], "cells": [], "sweeps": [], "planned_coverage": 1.0,
        "transitions_leaving_free_water": 0, "closed": false, "timings_ms": {}
    }))
    .expect("box plan")
}

fn setup(preset: Preset) -> CampaignSetup {
    let m = Mission::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../params/missions/left.toml"),
    )
    .expect("left.toml");
    let mut sp = SupervisorParams::new(m.controller.clone());
    sp.depth_m = m.vehicle.depth_m;
    sp.actuator = ActuatorSetup {
        params: m.vehicle.actuator.clone(),
        vehicle: m.actuator_vehicle.clone(),
    };
    sp.lockstep = true;
    CampaignSetup {
        plan: box_plan(),
        supervisor: sp,
        vehicle: Default::default(),
        sim: vehicle_emu::sim::SimConfig {
            speedup: 0.0,
            ..Default::default()
        },
        params: CampaignParams {
            floor_depth_m: Some(4.0),
            ..Default::default()
        },
        navigation: NavigationSpread::of(preset),
        seed: 1,
        vehicles: 2,
    }
}

fn bench_campaign(c: &mut Criterion) {
    let mut g = c.benchmark_group("campaign_box");
    g.sample_size(10);
    g.throughput(Throughput::Elements(2));
    for preset in [Preset::Perfect, Preset::DvlA50] {
        let s = setup(preset);
        let first = run(&s, 1, &|_| {});
        assert_eq!(first.rows.len(), 2);
        g.bench_function(preset.name(), |b| b.iter(|| run(&s, 1, &|_| {})));
    }
    g.finish();
}

criterion_group!(benches, bench_campaign);
criterion_main!(benches);
