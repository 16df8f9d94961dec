//! Core benchmarks (issue #2): the paper scenario with controller (26) for 60 s at 1 kHz,
//! single-threaded; 1000 vehicles on a ring for 10 s at 1 kHz across cores; and the
//! building blocks, so that regressions can be located.
//!
//! Run with `cargo bench --bench core`. Criterion prints medians (the "time" middle value).

use std::hint::black_box;
use std::path::Path;

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use skein::control::Vec3;
use skein::scenario::{self, Scenario};
use skein::sim::{self, RunOptions, Simulation};
use skein_sitl::aircraft::{Airframe, FaultPlacement, Plant, PlantInputs, PointMassState};
use skein_sitl::profile::{presets, VectorProfile};

fn load(name: &str) -> Scenario {
    scenario::load(
        &Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("configs")
            .join(format!("{name}.toml")),
    )
    .unwrap()
}

/// The ring fleet: the paper's fault-tolerant setup widened to `n` vehicles on a ring, each
/// starting 5–15 m from its slot on a 100 m/s line.
pub fn ring_fleet(n: usize, loaded: bool) -> Scenario {
    ring_fleet_with(n, loaded, "")
}

/// [`ring_fleet`] with `extra` TOML tables appended (a `[safety]`).
pub fn ring_fleet_with(n: usize, loaded: bool, extra: &str) -> Scenario {
    let mut text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper-fault-tolerant.toml"),
    )
    .unwrap();
    let cut = text.find("[[vehicle]]").unwrap();
    text.truncate(cut);
    let start = text.find("[formation]").unwrap();
    let end = text.find("[controller]").unwrap();
    let mut middle = String::from("[formation]\noffsets_m = [\n");
    for k in 0..n {
        let a = k as f64 * std::f64::consts::TAU / n as f64;
        middle.push_str(&format!(
            "  [{:.3}, 0.0, {:.3}],\n",
            2000.0 * a.cos(),
            2000.0 * a.sin()
        ));
    }
    middle.push_str("]\n\n[graph]\ntopology = \"ring\"\nweight = 1.0\n\n");
    text.replace_range(start..end, &middle);
    // The paper's faults and disturbances, with the vehicle index wrapped onto 1..=4 so
    // that δ stays in (0, 1] and d stays at the paper's magnitudes.
    let wrap = |table: &[(&str, [&str; 3], &str)]| {
        let exprs = presets::find(table, "paper")
            .unwrap()
            .map(|e| format!("\"{}\"", wrap_index(&e)));
        format!("[{}]", exprs.join(", "))
    };
    if loaded {
        text = text
            .replace(
                "effectiveness = \"paper\"",
                &format!("effectiveness = {}", wrap(presets::EFFECTIVENESS)),
            )
            .replace(
                "disturbance = \"paper\"",
                &format!("disturbance = {}", wrap(presets::DISTURBANCE)),
            );
    } else {
        // Clean: no faults, disturbances or sensor noise; only controllers and plants.
        text = text
            .replace("effectiveness = \"paper\"", "effectiveness = \"none\"")
            .replace("disturbance = \"paper\"", "disturbance = \"none\"")
            .replace("pos_sigma_m = 0.01414213562373095", "pos_sigma_m = 0.0")
            .replace("vel_sigma_mps = 0.01414213562373095", "vel_sigma_mps = 0.0");
    }
    for k in 0..n {
        let a = k as f64 * std::f64::consts::TAU / n as f64;
        let d = 5.0 + (k % 11) as f64;
        text.push_str(&format!(
            "[[vehicle]]\nsysid = {}\nconnection = \"udpin:127.0.0.1:{}\"\nmass_kg = {}\nmass_estimate_kg = 2.0\nd_hat0_n = 2.0\npos_m = [{:.3}, {:.3}, {:.3}]\nvel_mps = [0.0, 100.0, 0.0]\n\n",
            // More than 255 vehicles need several links: 200 sysids per port.
            k % 200 + 1,
            14540 + k / 200,
            1.5 + 0.1 * (k % 6) as f64,
            2000.0 * a.cos() + d,
            -d,
            500.0 + 2000.0 * a.sin(),
        ));
    }
    text.push_str(extra);
    scenario::parse(&text, "ring-fleet").unwrap()
}

/// Replaces the variable `i` (not the letter inside `if`, `sin`) by `((i-1)%4+1)`.
fn wrap_index(expr: &str) -> String {
    let chars: Vec<char> = expr.chars().collect();
    let ident = |c: Option<&char>| c.is_some_and(|c| c.is_alphanumeric() || *c == '_');
    let mut out = String::new();
    for (k, c) in chars.iter().enumerate() {
        if *c == 'i' && !ident(k.checked_sub(1).and_then(|p| chars.get(p))) && !ident(chars.get(k + 1)) {
            out.push_str("((i-1)%4+1)");
        } else {
            out.push(*c);
        }
    }
    out
}

fn paper_run(c: &mut Criterion) {
    let mut g = c.benchmark_group("paper_60s_1khz");
    g.sample_size(20);
    let options = RunOptions {
        record_trace: false,
        ..Default::default()
    };
    for name in ["paper-fault-tolerant", "paper-backstepping"] {
        let s = load(name);
        g.bench_function(name, |b| {
            b.iter(|| black_box(sim::run(&s, &options).metrics.mu1_final_m))
        });
    }
    g.finish();
}

fn ring_throughput(c: &mut Criterion) {
    let ticks = 10_000u64;
    let mut g = c.benchmark_group("ring_1000_vehicles_10s_1khz");
    g.sample_size(10);
    g.throughput(Throughput::Elements(ticks * 1000));
    // The third case steps every controller on its own (no controller lanes), for the
    // ratio; the last two fly the safety filter (which steps them on their own too), with
    // the ring's 12.6 m spacing putting 8 neighbours in range: inert (D_s = 0.5 m, no pair
    // in conflict) and acting (D_s = 11 m, inside the start's spread).
    let inert = "\n[safety]\nmin_separation_m = 0.5\ngamma = 1.0\nrange_m = 55.0\n";
    let acting = "\n[safety]\nmin_separation_m = 11.0\nrange_m = 55.0\n";
    for (name, loaded, lanes, extra) in [
        ("clean", false, true, ""),
        ("faults_disturbances_noise", true, true, ""),
        ("clean_controllers_one_by_one", false, false, ""),
        ("clean_safety_inert_8_in_range", false, false, inert),
        ("clean_safety_acting_8_in_range", false, false, acting),
    ] {
        let s = ring_fleet_with(1000, loaded, extra);
        if !extra.is_empty() {
            // How much the filter does over the measured run, printed beside the timing.
            let mut sim = Simulation::new(&s, 1);
            let (mut steps, mut active) = (0u64, 0u64);
            for _ in 0..ticks {
                sim.step();
                for i in 0..sim.len() {
                    steps += 1;
                    active += u64::from(sim.filter_step(i).active);
                }
            }
            let considered: usize = (0..sim.len()).map(|i| sim.filter_step(i).considered).sum();
            println!(
                "{name}: filter active in {active} of {steps} vehicle-steps; {:.1} vehicles in range at the end",
                considered as f64 / sim.len() as f64
            );
        }
        assert_eq!(
            s.plant.pos_sigma_m == 0.0,
            !loaded,
            "{name} ring has the wrong noise"
        );
        g.bench_function(name, |b| {
            b.iter_batched(
                || {
                    let mut sim = Simulation::new(&s, 1);
                    sim.set_controller_lanes(lanes);
                    sim
                },
                |mut sim| {
                    sim.advance(ticks);
                    black_box(sim.plant_state(0).pos_neu_m)
                },
                BatchSize::LargeInput,
            )
        });
    }
    g.finish();
}

fn blocks(c: &mut Criterion) {
    let mut g = c.benchmark_group("blocks");
    let mut plant = Plant::new(
        PointMassState::new(Vec3::new(0.0, 0.0, 500.0), Vec3::new(3.0, 100.0, 1.0)),
        1.8,
        Airframe::PAPER,
        FaultPlacement::Paper,
    );
    let u = PlantInputs::nominal(Vec3::new(168.0, 2.0, 17.0));
    g.bench_function("plant_rk4_step", |b| b.iter(|| plant.step(black_box(&u), 1e-3)));
    let d = VectorProfile::parse(&presets::find(presets::DISTURBANCE, "paper").unwrap())
        .unwrap()
        .bind_vehicle(3);
    let mut t = 0.0;
    g.bench_function("paper_disturbance_eval", |b| {
        b.iter(|| {
            t += 1e-3;
            black_box(d.eval(black_box(t)))
        })
    });
    let f = VectorProfile::parse(&presets::find(presets::EFFECTIVENESS, "paper").unwrap())
        .unwrap()
        .bind_vehicle(3);
    g.bench_function("paper_effectiveness_eval_after_faults", |b| {
        b.iter(|| black_box(f.eval(black_box(30.0))))
    });
    let s = load("paper-fault-tolerant");
    let sim = Simulation::new(&s, 1);
    let states: Vec<_> = s.vehicles.iter().map(|v| v.initial).collect();
    g.bench_function("fleet_preview_4_controllers", |b| {
        b.iter(|| black_box(sim.preview(&states, 1.0)))
    });
    g.finish();
}

/// The safety filter alone (issue #18): one vehicle-step with 8 others in range, inert
/// (flying parallel), with one closing (closed form), and with all 8 converging
/// (Dykstra over the box and 8 half-spaces).
fn safety_filter(c: &mut Criterion) {
    use skein::control::safety::{filter_among, Heard, SafetyConfig};
    use skein::control::Controller;
    let mut g = c.benchmark_group("safety_filter_per_vehicle_step_8_in_range");
    let cfg = SafetyConfig {
        min_separation_m: 10.0,
        gamma: 1e-3,
        range_m: 200.0,
        max_age_s: 1.0,
    };
    let s = load("paper-backstepping");
    let controller: Controller = skein::control::factory::controller(
        &s.controller.law,
        s.controller.common,
        2.0,
        s.vehicles[0].d_hat0_n,
    );
    let own_state = PointMassState::new(Vec3::new(0.0, 0.0, 500.0), Vec3::new(0.0, 100.0, 0.0));
    let own = controller.safety_own(&own_state);
    let ring = |closing: usize| -> Vec<Option<Heard>> {
        std::iter::once(Some(Heard {
            t_s: 0.0,
            pos_neu_m: own_state.pos_neu_m,
            vel_neu_mps: own_state.vel_neu_mps,
        }))
        .chain((0..8).map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 8.0;
            let dir = Vec3::new(a.cos(), 0.0, a.sin());
            let p = own_state.pos_neu_m + 40.0 * dir;
            let v = own_state.vel_neu_mps - if k < closing { 60.0 * dir } else { Vec3::zeros() };
            Some(Heard {
                t_s: 0.0,
                pos_neu_m: p,
                vel_neu_mps: v,
            })
        }))
        .collect()
    };
    let candidates: Vec<usize> = (0..9).collect();
    let f_nom = Vec3::new(150.0, 20.0, 10.0);
    for (name, closing) in [("inert", 0), ("one_closing", 1), ("eight_converging", 8)] {
        let heard = ring(closing);
        let mut scratch = Vec::new();
        let out = filter_among(
            &cfg,
            &own,
            &heard,
            Some(&candidates),
            0,
            0.0,
            &f_nom,
            &f_nom,
            &mut scratch,
        );
        assert_eq!(out.activity.considered, 8);
        assert_eq!(out.activity.active, closing > 0, "{name}: {out:?}");
        g.bench_function(name, |b| {
            b.iter(|| {
                black_box(filter_among(
                    &cfg,
                    &own,
                    black_box(&heard),
                    Some(&candidates),
                    0,
                    0.0,
                    black_box(&f_nom),
                    &f_nom,
                    &mut scratch,
                ))
            })
        });
    }
    g.finish();
}

/// MAVLink's frame checksum over a telemetry frame's 38 covered bytes (LOCAL_POSITION_NED:
/// header after the magic byte, and the 28-byte payload): Skein's, sliced by eight, beside
/// the mavlink crate's, a table lookup per byte (`cargo bench --bench core -- frame_crc`).
fn frame_crc(c: &mut Criterion) {
    let bytes: Vec<u8> = (0..38u32).map(|i| (i * 37 + 11) as u8).collect();
    let mut g = c.benchmark_group("frame_crc");
    g.bench_function("sliced", |b| {
        b.iter(|| skein_protocol::crc::frame_crc(black_box(&bytes), black_box(185)))
    });
    g.bench_function("mavlink_crate", |b| {
        b.iter(|| mavlink::calculate_crc(black_box(&bytes), black_box(185)))
    });
    g.finish();
}

criterion_group!(
    benches,
    paper_run,
    ring_throughput,
    blocks,
    safety_filter,
    frame_crc
);
criterion_main!(benches);
