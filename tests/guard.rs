//! The envelope guard's action (issue #15): a breach hands the vehicle to its autopilot's
//! hold by default, or to its return to launch with `[guard] action = "rtl"`, headless as
//! live (`tests/link_session.rs` checks the bridge's command).

use skein::mission::VehicleMode;
use skein::sim::Simulation;
use skein_protocol::mode::Mode;

/// The diverging heavy aircraft, flown anyway: the modes of the vehicles the guard
/// released, once the run is over.
fn released_modes(action: Option<Mode>) -> Vec<VehicleMode> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/rehearsal/heavy-diverging.toml"
    );
    let mut s = skein::scenario::load(std::path::Path::new(path)).unwrap();
    if let Some(m) = action {
        s.guard.release_mode = m;
    }
    let mut sim = Simulation::new(&s, s.seed);
    let ticks = (s.duration_s * s.control_rate_hz).round() as u64;
    let every = (s.control_rate_hz / s.trace_rate_hz).round() as u64;
    for tick in 0..ticks {
        if tick % every == 0 {
            sim.sample_metrics();
            sim.check_guards();
        }
        sim.step();
    }
    let tripped: Vec<usize> = sim.guard_trips().iter().map(|t| t.0).collect();
    assert!(!tripped.is_empty(), "the heavy scenario trips its guard");
    let modes: Vec<VehicleMode> = sim.modes().collect();
    tripped.iter().map(|&k| modes[k]).collect()
}

#[test]
fn a_breach_holds_by_default() {
    assert!(released_modes(None)
        .iter()
        .all(|m| *m == VehicleMode::Flying(Mode::Hold)));
}

#[test]
fn a_breach_returns_to_launch_when_configured() {
    assert!(released_modes(Some(Mode::Rtl))
        .iter()
        .all(|m| *m == VehicleMode::Flying(Mode::Rtl)));
}

/// Issue #15 item 5: the rehearsal compares the acceleration the law asks for at the
/// initial errors with the airframe's authority. The heavy aircraft asks far more along
/// its path than its 2.2 kN engine can give (at most (T_max − D)/m ≈ 1.3 m/s² forward,
/// −D/m ≈ −0.9 m/s² back); tuned and calibrated, the same airframe asks for less.
#[test]
fn the_rehearsal_weighs_the_initial_demand_against_the_airframe() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/rehearsal/");
    let s = skein::scenario::load(&std::path::Path::new(dir).join("heavy-diverging.toml")).unwrap();
    let r = skein::sim::run(
        &s,
        &skein::sim::RunOptions {
            record_trace: true,
            ..Default::default()
        },
    );
    let d = skein::sim::rehearsal::initial_authority(&s, r.trace.as_ref().unwrap()).unwrap();
    assert_eq!(d.axis, "thrust", "{d:?}");
    assert!(d.demand_mps2.abs() > 10.0 * d.authority_mps2.abs(), "{d:?}");
    assert!(d.authority_mps2.abs() < 2.0, "{d:?}");
    let notes = skein::sim::rehearsal::judge(&s, &r).notes.join("\n");
    assert!(notes.contains("m/s² along its thrust axis"), "{notes}");
}
