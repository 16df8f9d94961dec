//! A large fleet is stepped in parallel chunks, each through the controller's and the
//! plant's vector lanes; the result must not depend on how many threads there are, where
//! the chunks fall, or whether the controllers take the lanes.

mod common;

use skein::scenario::Scenario;
use skein::sim::Simulation;

/// 100 vehicles of the paper's fault-tolerant setup on a ring (its disturbances and sensor
/// noise, no faults), so that the fleet takes the parallel path: 100 is not a
/// multiple of the lane width, so some plants also take the scalar path.
fn ring_fleet() -> Scenario {
    const N: usize = 100;
    common::edited("paper-fault-tolerant", |t| {
        let offsets: Vec<toml::Value> = (0..N)
            .map(|k| {
                let a = k as f64 * std::f64::consts::TAU / N as f64;
                toml::Value::Array(vec![
                    (400.0 * a.cos()).into(),
                    0.0.into(),
                    (400.0 * a.sin()).into(),
                ])
            })
            .collect();
        common::table(t, &["formation"]).insert("offsets_m".into(), offsets.into());
        // The printed faults are defined for i = 1..4 only.
        common::table(t, &["plant"]).insert("effectiveness".into(), "none".into());
        let graph = common::table(t, &["graph"]);
        graph.clear();
        graph.insert("topology".into(), "ring".into());
        graph.insert("weight".into(), 1.0.into());
        let template = common::vehicles(t)[0].clone();
        let fleet = common::vehicles(t);
        fleet.clear();
        for k in 0..N {
            let a = k as f64 * std::f64::consts::TAU / N as f64;
            let d = 5.0 + (k % 7) as f64;
            let mut v = template.as_table().unwrap().clone();
            v.insert("sysid".into(), (k as i64 + 1).into());
            v.insert("mass_kg".into(), (1.5 + 0.1 * (k % 6) as f64).into());
            v.insert(
                "pos_m".into(),
                toml::Value::Array(vec![
                    (400.0 * a.cos() + d).into(),
                    (-d).into(),
                    (500.0 + 400.0 * a.sin()).into(),
                ]),
            );
            v.insert(
                "vel_mps".into(),
                toml::Value::Array(vec![0.0.into(), 100.0.into(), 0.0.into()]),
            );
            fleet.push(v.into());
        }
    })
}

fn states_after(threads: usize, lanes: bool, s: &Scenario, ticks: usize) -> Vec<u64> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| {
        let mut sim = Simulation::new(s, 3);
        sim.set_controller_lanes(lanes);
        assert_eq!(sim.controller_lane_groups(), if lanes { 100 / 8 } else { 0 });
        for _ in 0..ticks {
            sim.step();
        }
        (0..sim.len())
            .flat_map(|i| {
                let p = sim.plant(i).state;
                assert!(p.is_finite() && p.vel_neu_mps.norm() > 50.0, "vehicle {i}: {p:?}");
                let o = sim.output(i);
                let e = sim.controller(i).estimates();
                p.pos_neu_m
                    .iter()
                    .chain(p.vel_neu_mps.iter())
                    .chain(o.applied_n.iter())
                    .chain(o.designed_n.iter())
                    .chain(o.z_mps.iter())
                    .chain(e.theta_n.iter())
                    .chain([e.mass_kg, e.d_hat_n].iter())
                    .map(|x| x.to_bits())
                    .chain([u64::from(o.saturated)])
                    .collect::<Vec<_>>()
            })
            .collect()
    })
}

#[test]
fn a_large_fleet_gives_the_same_bits_on_one_thread_and_on_three() {
    let s = ring_fleet();
    assert_eq!(s.vehicles.len(), 100);
    let one = states_after(1, true, &s, 300);
    let three = states_after(3, true, &s, 300);
    assert_eq!(one.len(), 100 * 21);
    assert!(one == three, "the fleet's state depends on the thread count");
}

#[test]
fn controllers_in_lanes_give_the_bits_of_controllers_one_by_one() {
    let s = ring_fleet();
    let laned = states_after(2, true, &s, 300);
    let alone = states_after(2, false, &s, 300);
    assert!(laned == alone, "the controller lanes changed the fleet's state");
}
