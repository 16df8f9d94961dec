//! A vehicle's controller uses only its own state and its neighbours' errors.

mod common;

use common::*;
use skein::control::StepInput;
use skein::control::Vec3;
use skein::sim::Simulation;

/// The designed (pre-saturation) forces: the paper's start saturates every F.
fn designed(sim: &Simulation, states: &[skein_sitl::aircraft::PointMassState], t: f64) -> Vec<Vec3> {
    sim.preview(states, t).iter().map(|o| o.designed_n).collect()
}

/// Compile-time check: a controller step can be built from own state, own reference and
/// neighbour errors only — there is no field through which another vehicle is reachable.
#[allow(dead_code)]
fn step_input_has_only_local_information(input: StepInput<'_>) {
    let StepInput {
        dt_s: _,
        own: _,
        reference: _,
        neighbours,
    } = input;
    for n in neighbours {
        let skein::control::NeighbourErrors { weight: _, errors } = *n;
        let skein::control::TrackingErrors { e1_m: _, e2_mps: _ } = errors;
    }
}

#[test]
fn changing_a_non_neighbour_leaves_the_force_unchanged() {
    let s = load("paper-backstepping");
    let sim = Simulation::new(&s, 1);
    let base: Vec<_> = s.vehicles.iter().map(|v| v.initial).collect();
    let t = 0.0;
    let forces = designed(&sim, &base, t);
    // Paper graph: N_2 = {1}, N_3 = {4}.
    for (moved, unaffected, affected) in [(3usize, 2usize, 4usize), (2, 3, 1), (1, 3, 2)] {
        let mut states = base.clone();
        states[moved - 1].pos_neu_m += Vec3::new(25.0, -40.0, 10.0);
        states[moved - 1].vel_neu_mps += Vec3::new(3.0, 1.0, -2.0);
        let after = designed(&sim, &states, t);
        assert_eq!(
            after[unaffected - 1],
            forces[unaffected - 1],
            "vehicle {unaffected} heard non-neighbour {moved}"
        );
        assert_ne!(
            after[affected - 1],
            forces[affected - 1],
            "vehicle {affected} ignored neighbour {moved}"
        );
    }
}

#[test]
fn without_exchange_no_vehicle_hears_another() {
    let s = load("paper-fault-tolerant-no-exchange");
    let sim = Simulation::new(&s, 1);
    let base: Vec<_> = s.vehicles.iter().map(|v| v.initial).collect();
    let forces = designed(&sim, &base, 0.0);
    let mut states = base.clone();
    states[0].pos_neu_m += Vec3::new(30.0, 30.0, 30.0);
    let after = designed(&sim, &states, 0.0);
    assert_ne!(after[0], forces[0]);
    assert_eq!(&after[1..], &forces[1..]);
}
