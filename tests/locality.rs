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

/// A controller step is built from own state, own reference and neighbour errors only:
/// the exhaustive destructuring below stops compiling if `StepInput` or `NeighbourErrors`
/// ever gains a field through which another vehicle could be reached, and the test runs
/// it on a real input.
#[test]
fn a_step_input_holds_only_local_information() {
    let errors = skein::control::TrackingErrors {
        e1_m: Vec3::new(1.0, 2.0, 3.0),
        e2_mps: Vec3::new(0.5, 0.0, -0.5),
    };
    let neighbours = [skein::control::NeighbourErrors { weight: 2.0, errors }];
    let input = StepInput {
        dt_s: 0.004,
        own: skein_sitl::aircraft::PointMassState::new(Vec3::zeros(), Vec3::new(0.0, 100.0, 0.0)),
        reference: Default::default(),
        neighbours: &neighbours,
        envelope: None,
    };
    let StepInput {
        dt_s,
        own: _,
        reference: _,
        neighbours,
        // The own airframe's mapping on the own path: local too.
        envelope: _,
    } = input;
    assert_eq!(dt_s, 0.004);
    let mut heard = 0;
    for n in neighbours {
        let skein::control::NeighbourErrors { weight, errors } = *n;
        let skein::control::TrackingErrors { e1_m, e2_mps: _ } = errors;
        assert_eq!((weight, e1_m.x), (2.0, 1.0));
        heard += 1;
    }
    assert_eq!(heard, 1);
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
