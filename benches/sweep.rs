//! Sweep benchmark (issue #5): 1000 runs of the paper scenario with controller (20), 60 s
//! each at 1 kHz, across every core, as `skein sweep configs/paper-backstepping.toml --runs
//! 1000` flies them. Prints one run's single-threaded time, then each sweep's wall time and
//! runs/s, and the median and the ideal (runs × one run / threads) to compare.
//!
//! `cargo bench --bench sweep`; `SKEIN_SWEEP_RUNS` (default 1000) and `SKEIN_SWEEP_REPEATS`
//! (default 3) change the size.

use std::path::Path;
use std::time::Instant;

use skein::sim::{self, RunOptions};
use skein::sweep::{self, Plan, PlanArgs};

fn env(name: &str, default: u64) -> u64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let runs = env("SKEIN_SWEEP_RUNS", 1000);
    let repeats = env("SKEIN_SWEEP_REPEATS", 3);
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper-backstepping.toml");
    let plan = Plan::load(
        &path,
        &PlanArgs {
            runs,
            ..PlanArgs::default()
        },
    )
    .expect("the paper scenario loads");
    let threads = rayon::current_num_threads();

    let one = plan.prepare(0).unwrap();
    let options = RunOptions {
        duration_s: None,
        seed: Some(one.seed),
        record_trace: false,
    };
    let single: Vec<f64> = (0..5)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(sim::run(&one.scenario, &options));
            t.elapsed().as_secs_f64()
        })
        .collect();
    let single = median(single);
    println!(
        "one paper run (60 s at 1 kHz), single thread: {:.1} ms",
        single * 1e3
    );

    let mut walls = Vec::new();
    for k in 1..=repeats {
        let t = Instant::now();
        let rows = sweep::run::run(&plan, &|| {}).expect("the sweep flies");
        let wall = t.elapsed().as_secs_f64();
        assert_eq!(rows.len() as u64, runs);
        println!(
            "sweep {k}/{repeats}: {runs} runs in {wall:.1} s ({:.1} runs/s, {threads} threads)",
            runs as f64 / wall
        );
        walls.push(wall);
    }
    let wall = median(walls);
    let ideal = runs as f64 * single / threads as f64;
    println!(
        "median: {wall:.1} s for {runs} runs ({:.1} runs/s); ideal {ideal:.1} s, efficiency {:.0} %",
        runs as f64 / wall,
        100.0 * ideal / wall
    );
}
