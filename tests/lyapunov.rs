//! Without saturation, noise, faults or disturbances, the Lyapunov function of each law is
//! non-increasing along a simulated run (Eq. 22–23 for (20) in compensated form, with
//! ξ ≡ 0; Eq. 22 with z2 for (26) with θ̂ = D̂ = 0 and γ = κ = 0).

mod common;

use common::*;
use skein::control::{lyapunov, Vec3};
use skein::scenario::Scenario;
use skein::sim::Simulation;

/// Per-step tolerance on V_{k+1} − V_k, relative to V_0: the RK4 plant and the
/// zero-order-held controller each make O(dt²) errors per 1 ms step.
const STEP_TOLERANCE: f64 = 1e-9;

fn unsaturated(name: &str, edit: impl FnOnce(&mut toml::Table)) -> Scenario {
    edited(name, |t| {
        let noise = table(t, &["plant", "noise"]);
        noise.insert("pos_sigma_m".into(), 0.0.into());
        noise.insert("vel_sigma_mps".into(), 0.0.into());
        let plant = table(t, &["plant"]);
        plant.insert("effectiveness".into(), "none".into());
        plant.insert("disturbance".into(), "none".into());
        table(t, &["limits"]).insert("force_bound_n".into(), 1.0e6.into());
        table(t, &["scenario"]).insert("duration_s".into(), 20.0.into());
        // Start near each slot at cruise, with different errors per vehicle.
        let offsets: Vec<Vec3> = [
            [-60.0, -60.0, 84.85],
            [60.0, 60.0, 84.85],
            [-60.0, -60.0, -84.85],
            [60.0, 60.0, -84.85],
        ]
        .iter()
        .map(|o| Vec3::from(*o))
        .collect();
        for (k, v) in vehicles(t).iter_mut().enumerate() {
            let v = v.as_table_mut().unwrap();
            let kf = k as f64;
            let p = Vec3::new(0.0, 0.0, 500.0) + offsets[k] + Vec3::new(4.0 - kf, 2.0 * kf - 3.0, 1.5);
            let vel = Vec3::new(0.5 * kf, 100.0 - kf, 0.8 - 0.4 * kf);
            v.insert("pos_m".into(), toml::Value::try_from([p.x, p.y, p.z]).unwrap());
            v.insert(
                "vel_mps".into(),
                toml::Value::try_from([vel.x, vel.y, vel.z]).unwrap(),
            );
        }
        edit(t);
    })
}

/// V along the run; `xi` selects whether z is s = z2 − ξ (controller 20) or z2 (26).
fn lyapunov_trace(s: &Scenario, ticks: usize) -> Vec<f64> {
    let mut sim = Simulation::new(s, 0);
    let g = s.gains();
    let mut out = Vec::with_capacity(ticks + 1);
    for _ in 0..=ticks {
        let t = sim.time_s();
        let centre = s.trajectory.sample(t);
        let errs: Vec<(Vec3, Vec3)> = (0..sim.len())
            .map(|i| {
                let r = centre.offset_by(&s.offsets_m[i]);
                let x = sim.plant_state(i);
                (x.pos_neu_m - r.pos_neu_m, x.vel_neu_mps - r.vel_neu_mps)
            })
            .collect();
        let e1: Vec<Vec3> = errs.iter().map(|e| e.0).collect();
        let mut v = lyapunov::v1(sim.graph(), &e1);
        for i in 0..sim.len() {
            let r = sim
                .graph()
                .neighbours(i)
                .iter()
                .fold(Vec3::zeros(), |acc, &(j, w)| acc + w * (e1[i] - e1[j]));
            let z2 = errs[i].1 + g.k1 * e1[i] + r;
            let est = sim.estimates(i);
            v += lyapunov::v2_vehicle_term(s.vehicles[i].mass_kg, est.mass_kg, g.lambda, &(z2 - est.xi_n));
        }
        out.push(v);
        sim.step();
        assert!(
            (0..sim.len()).all(|i| !sim.output(i).saturated),
            "the run must stay unsaturated"
        );
    }
    out
}

fn assert_non_increasing(v: &[f64]) {
    let v0 = v[0];
    let worst = v
        .windows(2)
        .map(|w| (w[1] - w[0]) / v0)
        .fold(f64::NEG_INFINITY, f64::max);
    eprintln!("largest one-step change of V: {worst:e}·V0");
    assert!(worst <= STEP_TOLERANCE, "V rose by {worst:e}·V0 in one step");
    // V ends well below its start; its floor is Σ m̃²/(2λ), since m̂ need not converge.
    let last = *v.last().unwrap();
    assert!(last < 0.9 * v0, "V fell only from {v0} to {last}");
}

fn controller_20() -> Scenario {
    unsaturated("paper-backstepping", |t| {
        table(t, &["controller"]).insert("xi0_n".into(), toml::Value::try_from([0.0, 0.0, 0.0]).unwrap());
    })
}

fn controller_26_without_robust_terms() -> Scenario {
    unsaturated("paper-fault-tolerant", |t| {
        let ft = table(t, &["controller", "fault_tolerant"]);
        ft.insert("gamma".into(), toml::Value::try_from([0.0, 0.0, 0.0]).unwrap());
        ft.insert("kappa".into(), 0.0.into());
        ft.insert("theta0_n".into(), toml::Value::try_from([0.0, 0.0, 0.0]).unwrap());
        for v in vehicles(t) {
            v.as_table_mut().unwrap().insert("d_hat0_n".into(), 0.0.into());
        }
    })
}

#[test]
fn eq23_lyapunov_decreases_for_controller_20() {
    assert_non_increasing(&lyapunov_trace(&controller_20(), 20_000));
}

/// Per-axis k2 and k3 (issue #15): K = β·diag(k)·βᵀ is symmetric positive definite, so
/// the same V still falls, at a rate set by the least gain.
#[test]
fn eq23_lyapunov_decreases_for_controller_20_with_per_axis_gains() {
    let s = unsaturated("paper-backstepping", |t| {
        let c = table(t, &["controller"]);
        c.insert("xi0_n".into(), toml::Value::try_from([0.0, 0.0, 0.0]).unwrap());
        c.insert(
            "k3_axes".into(),
            toml::Value::try_from([20.0, 150.0, 400.0]).unwrap(),
        );
        c.insert("k2_axes".into(), toml::Value::try_from([2.0, 8.0, 16.0]).unwrap());
    });
    assert!(s.gains().per_axis.is_some());
    assert_non_increasing(&lyapunov_trace(&s, 20_000));
}

#[test]
fn eq38_lyapunov_decreases_for_controller_26_without_robust_terms() {
    assert_non_increasing(&lyapunov_trace(&controller_26_without_robust_terms(), 20_000));
}

/// With ξ ≡ 0 (no saturation, ξ(0) = 0) and no θ̂, D̂ terms, (20) in compensated form and
/// (26) with the corrected z2 and Y are the same law: s = z2 and the regressors agree.
#[test]
fn unsaturated_controllers_20_and_26_coincide() {
    let a = lyapunov_trace(&controller_20(), 2_000);
    let b = lyapunov_trace(&controller_26_without_robust_terms(), 2_000);
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-9 * x.abs(), "{x} vs {y}");
    }
}
