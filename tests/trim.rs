//! Online trim estimation on the airframe plant (issue #15, item 3): the light aircraft
//! with its mapping mis-calibrated (C_L0 missing, the thrust table half the engine's),
//! flown headless with the gains `skein tune` proposed. With the trim the formation
//! closes, the throttle leaves its limits and m̂ keeps the aircraft's mass; without it m̂
//! absorbs the missing lift, as the JSBSim flight showed.

use skein::scenario::Scenario;
use skein::sim::Simulation;

/// What a flight showed after `settled_s`.
#[derive(Debug)]
struct Flown {
    mu1_final_m: f64,
    formation_error_final_m: f64,
    /// The share of setpoints with the throttle at 0 or 1.
    throttle_at_limit: f64,
    /// The largest |m̂/m − 1| of any vehicle.
    worst_mass_error: f64,
    trims: Vec<(f64, f64)>,
}

fn fly(s: &Scenario, settled_s: f64) -> Flown {
    let mut sim = Simulation::new(s, s.seed);
    let ticks = (s.duration_s * s.control_rate_hz).round() as u64;
    let (mut at_limit, mut setpoints, mut worst_mass_error) = (0usize, 0usize, 0.0f64);
    for _ in 0..ticks {
        sim.step();
        if sim.time_s() < settled_s {
            continue;
        }
        for (i, v) in s.vehicles.iter().enumerate() {
            let sp = sim.airframe_setpoint(i).expect("the airframe plant");
            setpoints += 1;
            if sp.thrust <= 0.0 || sp.thrust >= 1.0 {
                at_limit += 1;
            }
            worst_mass_error = worst_mass_error.max((sim.estimates(i).mass_kg / v.mass_kg - 1.0).abs());
        }
    }
    let (sample, _) = sim.sample_metrics();
    Flown {
        mu1_final_m: sample.mu1_m,
        formation_error_final_m: sample.formation_error_m,
        throttle_at_limit: at_limit as f64 / setpoints as f64,
        worst_mass_error,
        trims: (0..s.vehicles.len())
            .filter_map(|i| sim.trim_estimate(i))
            .map(|e| (e.delta_cl0, e.thrust_gain))
            .collect(),
    }
}

fn load(relative: &str) -> Scenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(relative);
    skein::scenario::load(&path).unwrap()
}

fn miscalibrated() -> Scenario {
    load("tests/missions/light-aircraft-miscalibrated.toml")
}

/// Issue #15's must-hold: after 60 s μ1 and the formation error below 2 m, the throttle
/// at a limit in under 10 % of the samples after 30 s, m̂ within 15 % of the mass; and
/// the trim found the C_L0 that `[limits]` left out and the engine's 2× thrust.
fn holds(s: &Scenario, true_cl0: f64) {
    assert!(s.trim.is_some());
    let f = fly(s, 30.0);
    eprintln!("{}: {f:?}", s.name);
    assert!(f.mu1_final_m < 2.0, "{f:?}");
    assert!(f.formation_error_final_m < 2.0, "{f:?}");
    assert!(f.throttle_at_limit < 0.10, "{f:?}");
    assert!(f.worst_mass_error < 0.15, "{f:?}");
    for (dcl0, gain) in &f.trims {
        assert!((dcl0 - true_cl0).abs() < 0.1 * true_cl0, "{f:?}");
        assert!((gain - 2.0).abs() < 0.2, "{f:?}");
    }
}

#[test]
fn the_trim_holds_the_light_aircraft() {
    holds(&miscalibrated(), 0.28);
}

#[test]
fn the_trim_holds_the_small_uav_at_50_hz_and_20_ms() {
    let s = load("configs/airframes/small-uav-miscalibrated.toml");
    assert_eq!(s.control_rate_hz, 50.0);
    assert!(s.vehicles.iter().all(|v| v.impairment.latency_ms == 20.0));
    holds(&s, 0.2);
}

#[test]
fn the_trim_holds_the_cub_whose_lift_at_zero_alpha_is_near_its_weight() {
    holds(&load("configs/airframes/cub-miscalibrated.toml"), 0.621);
}

#[test]
fn without_the_trim_the_mass_estimate_absorbs_the_missing_lift() {
    let mut s = miscalibrated();
    s.trim = None;
    let f = fly(&s, 30.0);
    eprintln!("{f:?}");
    assert!(f.worst_mass_error > 0.15, "{f:?}");
    assert!(f.trims.is_empty());
}
