//! A large fleet is stepped in parallel chunks, each through the controller's and the
//! plant's vector lanes; the result must not depend on how many threads there are, where
//! the chunks fall, or whether the controllers take the lanes.

mod common;

use skein::control::fault_tolerant::lanes::LANES;
use skein::scenario::Scenario;
use skein::sim::{Simulation, LANE_GROUP_MIN_VEHICLES};

/// The ring's lane groups: its whole groups, and its last, partial one if it is large
/// enough to take the lanes.
const GROUPS: usize = 100 / LANES + (100 % LANES >= LANE_GROUP_MIN_VEHICLES) as usize;

/// 100 vehicles of the paper's fault-tolerant setup on a ring (its disturbances and sensor
/// noise, no faults), so that the fleet takes the parallel path: 100 is not a
/// multiple of the lane width, so its last group is partial.
fn ring_fleet() -> Scenario {
    common::edited("paper-fault-tolerant", ring_edit)
}

fn ring_edit(t: &mut toml::Table) {
    const N: usize = 100;
    {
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
    }
}

/// The ring fleet with events that take groups out of the lanes and back: a gains change
/// for part of one group, a pilot's switch, a link cut, an impaired link, a vehicle that
/// leaves and rejoins, a lost vehicle (vehicles are 1-based here). Its actuators have a
/// constant partial loss, which a group must set again each time it takes the lanes.
fn ring_fleet_with_events() -> Scenario {
    const EVENTS: &str = r#"
[[event]]
kind = "gains"
at_s = 0.05
vehicles = [1, 2, 3]
k1 = 0.9

[[event]]
kind = "pilot_mode"
at_s = 0.08
vehicle = 12
mode = "hold"

[[event]]
kind = "link_cut"
at_s = 0.05
vehicle = 20
duration_s = 0.1

[[event]]
kind = "link_impair"
at_s = 0.06
vehicle = 30
duration_s = 0.1
loss = 0.3
latency_ms = 20.0

[[event]]
kind = "formation"
at_s = 0.07
leave = [41]

[[event]]
kind = "formation"
at_s = 0.15
join = [41]

[[event]]
kind = "vehicle_loss"
at_s = 0.1
vehicle = 50
"#;
    common::edited("paper-fault-tolerant", |t| {
        ring_edit(t);
        let loss = toml::Value::Array(vec!["0.95".into(), "1".into(), "0.9".into()]);
        common::table(t, &["plant"]).insert("effectiveness".into(), loss);
        let events: toml::Table = EVENTS.parse().unwrap();
        t.insert("event".into(), events["event"].clone());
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
        assert_eq!(sim.controller_lane_groups(), if lanes { GROUPS } else { 0 });
        let mut in_lanes = Vec::new();
        for _ in 0..ticks {
            sim.step();
            in_lanes.push(sim.groups_in_lanes());
        }
        if lanes {
            // Every group flew in the lanes at first (but vehicle 41's, which joins
            // later); with events, some left them.
            let late = usize::from(!s.events.is_empty());
            assert_eq!(in_lanes[0], GROUPS - late, "{in_lanes:?}");
            if !s.events.is_empty() {
                assert!(in_lanes.iter().any(|&g| g < GROUPS - 2), "{in_lanes:?}");
                assert!(
                    in_lanes.windows(2).any(|w| w[1] > w[0]),
                    "no group came back: {in_lanes:?}"
                );
            }
        } else {
            assert!(in_lanes.iter().all(|&g| g == 0));
        }
        (0..sim.len())
            .flat_map(|i| {
                let p = sim.plant_state(i);
                assert!(p.is_finite() && p.vel_neu_mps.norm() > 50.0, "vehicle {i}: {p:?}");
                let o = sim.output(i);
                let e = sim.estimates(i);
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

/// `s` flown 300 ticks on two threads ends in the same bits with the lane groups on and
/// off.
fn assert_lanes_keep_the_bits(s: &Scenario, what: &str) {
    let laned = states_after(2, true, s, 300);
    let alone = states_after(2, false, s, 300);
    assert!(laned == alone, "{what} changed the fleet's state");
}

#[test]
fn controllers_in_lanes_give_the_bits_of_controllers_one_by_one() {
    assert_lanes_keep_the_bits(&ring_fleet(), "the controller lanes");
}

#[test]
fn groups_leaving_and_rejoining_the_lanes_keep_the_bits() {
    assert_lanes_keep_the_bits(&ring_fleet_with_events(), "moving groups in and out of the lanes");
}

/// Without sensor noise a group in the lanes measures in vectors too, and rebuilds its
/// measurements and references when it leaves them.
#[test]
fn noiseless_groups_measuring_in_vectors_keep_the_bits() {
    for mut s in [ring_fleet(), ring_fleet_with_events()] {
        s.plant.pos_sigma_m = 0.0;
        s.plant.vel_sigma_mps = 0.0;
        assert_lanes_keep_the_bits(&s, "measuring in vectors");
    }
}

/// A preview in mid-flight uses every controller's current estimates, wherever they are
/// kept.
#[test]
fn a_preview_in_flight_sees_the_estimates_in_the_lanes() {
    let s = ring_fleet();
    let previews: Vec<Vec<u64>> = [true, false]
        .into_iter()
        .map(|lanes| {
            let mut sim = Simulation::new(&s, 3);
            sim.set_controller_lanes(lanes);
            sim.advance(200);
            assert_eq!(sim.groups_in_lanes(), if lanes { GROUPS } else { 0 });
            let states: Vec<_> = (0..sim.len()).map(|i| sim.plant_state(i)).collect();
            let outputs = sim.preview(&states, sim.time_s());
            outputs
                .iter()
                .flat_map(|o| o.designed_n.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
                .collect()
        })
        .collect();
    assert!(previews[0] == previews[1], "the preview read stale estimates");
}

/// The paper's four vehicles are one partial group: it flies in the lanes, its spare
/// lanes stepping copies of the four, and the whole 60 s run (faults, disturbances,
/// noise) ends in the bits of the controllers and plants stepped one by one.
#[test]
fn the_papers_four_vehicles_fly_one_partial_group_with_the_bits_of_one_by_one() {
    let s = common::load("paper-fault-tolerant");
    assert!(s.vehicles.len() < LANES && s.vehicles.len() >= LANE_GROUP_MIN_VEHICLES);
    let runs: Vec<Vec<u64>> = [true, false]
        .into_iter()
        .map(|lanes| {
            let mut sim = Simulation::new(&s, 3);
            sim.set_controller_lanes(lanes);
            let mut bits = Vec::new();
            for tick in 0..60_000 {
                sim.step();
                assert_eq!(sim.groups_in_lanes(), usize::from(lanes), "tick {tick}");
                if tick % 1000 == 999 {
                    for i in 0..sim.len() {
                        let (p, o, e) = (sim.plant_state(i), sim.output(i), sim.estimates(i));
                        let values = p.pos_neu_m.iter().chain(p.vel_neu_mps.iter());
                        let values = values.chain(o.applied_n.iter()).chain(o.z_mps.iter());
                        let scalars = [e.mass_kg, e.d_hat_n];
                        let values = values.chain(e.theta_n.iter()).chain(scalars.iter());
                        bits.extend(values.map(|x| x.to_bits()));
                    }
                }
            }
            bits
        })
        .collect();
    assert_eq!(runs[0].len(), 60 * 4 * 17);
    assert!(runs[0] == runs[1], "the partial group changed the paper run");
}
