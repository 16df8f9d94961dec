//! The bridge's fleet core against in-process SITL vehicles, in simulated time with no
//! sockets: the formation forms over MAVLink messages, and hostile telemetry never yields a
//! bad setpoint nor stops the other vehicles.

mod common;

use std::time::Duration;

use mavlink::dialects::common::{MavMessage, LOCAL_POSITION_NED_DATA};
use mavlink::MavHeader;
use skein::bridge::core::{Core, CoreConfig, StepRecord};
use skein::link::Phase;
use skein::report::metrics;
use skein::scenario::Scenario;
use skein_protocol::mode::Mode;
use skein_sitl::vehicle::{Vehicle, BOOT_UTC_USEC};

/// Vehicles and core in one loop: 1 ms ticks; vehicle k is peer k on its link.
struct Loop {
    core: Core,
    vehicles: Vec<Vehicle>,
    links: Vec<usize>,
    now: Duration,
    records: Vec<StepRecord>,
    /// Extra frames injected at a time: (time, link, peer, header, message).
    inject: Vec<(Duration, usize, u64, MavHeader, MavMessage)>,
    /// Frames from vehicle k are dropped while `mute(k, now)`.
    mute: fn(usize, Duration) -> bool,
    /// How often the core's deadline came and `handle_timeout` ran.
    wakeups: u64,
}

impl Loop {
    fn new(s: &Scenario, only: Option<usize>) -> Self {
        let (cfg, _) = CoreConfig::for_scenario(s, only);
        let links = cfg.slots.iter().map(|x| x.link).collect();
        Self {
            core: Core::new(s, cfg),
            vehicles: s.sitl_vehicles(),
            links,
            now: Duration::ZERO,
            records: Vec::new(),
            inject: Vec::new(),
            mute: |_, _| false,
            wakeups: 0,
        }
    }

    fn run(&mut self, until: Duration, mut observe: impl FnMut(&Self)) {
        while self.now < until {
            self.now += Duration::from_millis(1);
            let now = self.now;
            for (k, v) in self.vehicles.iter_mut().enumerate() {
                v.step(now);
                while let Some(t) = v.poll_transmit(now) {
                    if !(self.mute)(k, now) {
                        self.core
                            .handle_frame(now, self.links[k], k as u64, &t.header, &t.message);
                    }
                }
            }
            let due: Vec<_> = self.inject.iter().filter(|f| f.0 == now).cloned().collect();
            for (_, link, peer, h, m) in due {
                self.core.handle_frame(now, link, peer, &h, &m);
            }
            if self.core.poll_timeout().is_some_and(|t| t <= now) {
                self.core.handle_timeout(now);
                self.wakeups += 1;
            }
            while let Some(o) = self.core.poll_transmit() {
                for (k, v) in self.vehicles.iter_mut().enumerate() {
                    if self.links[k] == o.link && o.peer.is_none_or(|p| p == k as u64) {
                        let (sysid, compid) = self.core.ids();
                        let header = MavHeader {
                            system_id: u32::from(sysid),
                            component_id: compid,
                            sequence: 0,
                        };
                        v.handle_message(now, &header, &o.message);
                    }
                }
            }
            self.records.extend(self.core.take_records());
            observe(self);
        }
    }

    /// Mission time now: the SITL's UTC through the bridge's mission clock.
    fn mission_s(&self) -> f64 {
        let utc_us = BOOT_UTC_USEC as i64 + self.now.as_micros() as i64;
        self.core.clock().mission_s(utc_us)
    }

    /// μ1 of the true state now, against the reference at mission time.
    fn mu1(&self, s: &Scenario) -> f64 {
        let centre = s.trajectory.sample(self.mission_s());
        let e1: Vec<_> = self
            .vehicles
            .iter()
            .zip(&s.offsets_m)
            .map(|(v, o)| v.state().pos_neu_m - centre.offset_by(o).pos_neu_m)
            .collect();
        metrics::mu1(&e1)
    }
}

fn paper_at_250_hz() -> Scenario {
    common::edited("paper-backstepping", |t| {
        common::table(t, &["sitl"]).insert("telemetry_rate_hz".into(), 250.0.into());
    })
}

fn check_setpoints(records: &[StepRecord], s: &Scenario) {
    let lim = s.airframe_limits();
    for r in records {
        let sp = &r.setpoint;
        assert!(
            [sp.roll_rad, sp.pitch_rad, sp.yaw_rad, sp.thrust]
                .iter()
                .all(|x| x.is_finite()),
            "{r:?}"
        );
        // The bank limit holds about the flight path (the mapping's property tests); the Euler
        // roll is only bounded as an angle.
        assert!(sp.roll_rad.abs() <= std::f64::consts::PI);
        assert!(sp.pitch_rad >= lim.min_pitch_rad - 1e-12 && sp.pitch_rad <= lim.max_pitch_rad + 1e-12);
        assert!((0.0..=1.0).contains(&sp.thrust));
        assert!(r.output.applied_n.amax() <= s.bounds().max_abs_n().amax() + 1e-9);
    }
}

#[test]
fn the_paper_formation_forms_over_mavlink_messages() {
    let s = paper_at_250_hz();
    let mut l = Loop::new(&s, None);
    let mut settled_at = None;
    let mut last_above = 0.0;
    l.run(Duration::from_secs(30), |l| {
        if l.now.as_millis() % 100 == 0 {
            let mu1 = l.mu1(&s);
            if mu1 >= 1.0 {
                last_above = l.now.as_secs_f64();
            }
            settled_at = Some(last_above);
        }
    });
    for k in 0..4 {
        assert_eq!(l.core.session(k).phase(), Phase::Engaged, "slot {k}");
        assert_eq!(l.vehicles[k].mode(), Mode::External);
    }
    let settled = settled_at.unwrap();
    assert!(l.mu1(&s) < 1.0, "μ1 = {}", l.mu1(&s));
    assert!(settled < 25.0, "μ1 < 1 m only after {settled} s");
    check_setpoints(&l.records, &s);
    let committed = l.records.iter().filter(|r| r.committed).count();
    assert!(committed > 4 * 250 * 25, "{committed} committed steps");
    let max_f = l
        .records
        .iter()
        .map(|r| r.output.applied_n.amax())
        .fold(0.0, f64::max);
    assert!(max_f <= 300.0);
    assert_eq!(l.core.stats().non_finite_steps, 0);
    // Event-driven: the core wakes when a deadline comes, not every millisecond, and a
    // session never stays due after running; the timer table stays about one per slot.
    assert_eq!(l.core.stats().timer_stalls, 0);
    assert!(l.wakeups < 30 * 50, "{} wake-ups in 30 s", l.wakeups);
    assert!(
        l.core.timer_entries() <= 3 * 4,
        "{} timer entries",
        l.core.timer_entries()
    );
}

/// A vehicle that joins later has no engagement deadline until it may engage: with one, it
/// stayed due while held, and an event-driven loop would spin on it.
#[test]
fn a_vehicle_waiting_to_join_is_never_due_and_engages_when_it_joins() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/missions/join-leave.toml");
    let s = skein::scenario::load(&path).unwrap();
    let mut l = Loop::new(&s, None);
    let mut engaged_at = None;
    l.run(Duration::from_secs(16), |l| {
        if engaged_at.is_none() && l.core.session(3).phase() == Phase::Engaged {
            engaged_at = Some(l.mission_s());
        }
    });
    assert_eq!(l.core.stats().timer_stalls, 0);
    assert!(l.wakeups < 16 * 50, "{} wake-ups in 16 s", l.wakeups);
    let t = engaged_at.expect("vehicle 4 engaged after its join");
    assert!(
        (10.0..13.0).contains(&t),
        "engaged at mission time {t} s (joins at 10 s)"
    );
}

fn local(t: u32, x: f32, y: f32, z: f32, v: f32) -> MavMessage {
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: t,
        x,
        y,
        z,
        vx: v,
        vy: v,
        vz: 0.0,
    })
}

#[test]
fn hostile_telemetry_never_yields_a_bad_setpoint_nor_stops_the_others() {
    let s = paper_at_250_hz();
    let mut l = Loop::new(&s, None);
    let h = |sysid: u32| MavHeader {
        system_id: sysid,
        component_id: 1,
        sequence: 0,
    };
    let at = |ms: u64| Duration::from_millis(ms);
    // Vehicle 2's link (link 1, peer 1) carries poison: NaN, Inf, absurd positions and
    // speeds, time running backwards.
    for k in 0..200u64 {
        let t = at(3000 + 10 * k);
        let poison = match k % 5 {
            0 => local(1, f32::NAN, 0.0, -500.0, 60.0),
            1 => local(2, 0.0, f32::INFINITY, -500.0, 60.0),
            2 => local(u32::MAX, 3.0e9, 0.0, -500.0, 60.0),
            3 => local(3, 0.0, 0.0, -500.0, 9.0e5),
            _ => local(0, 0.0, 0.0, -500.0, 60.0),
        };
        l.inject.push((t, 1, 1, h(2), poison));
        // A second source claiming sysid 3 on vehicle 3's link, and unknown systems.
        l.inject
            .push((t, 2, 99, h(3), local(4_000_000, 1.0e4, 0.0, -500.0, 60.0)));
        l.inject.push((t, 0, 0, h(77), local(5, 0.0, 0.0, 0.0, 0.0)));
        l.inject.push((t, 0, 0, h(4000), local(5, 0.0, 0.0, 0.0, 0.0)));
    }
    l.run(Duration::from_secs(26), |_| {});
    check_setpoints(&l.records, &s);
    let stats = l.core.stats();
    assert_eq!(stats.duplicate_system, 200);
    assert_eq!(stats.unknown_system, 400);
    assert!(
        l.core.session(1).stats().refused >= 160,
        "{:?}",
        l.core.session(1).stats()
    );
    for k in 0..4 {
        assert_eq!(l.core.session(k).phase(), Phase::Engaged, "slot {k}");
    }
    assert!(l.mu1(&s) < 1.0, "μ1 = {}", l.mu1(&s));
}

/// The case found by fuzzing the live bridge, in simulated time: ten SYSTEM_TIME frames
/// (5/s for 2 s) on vehicle 3's link claim a UTC 10⁹ s away. Every vehicle's mission time
/// stays with the fleet's, the mission neither ends nor stops, and the claims are counted.
/// PX4 forwards its GCS link's traffic onto the offboard link: a ground station's
/// HEARTBEAT (MAV_TYPE_GCS), and then its other frames, are counted as a ground station's,
/// not as an unknown system's; a system that never said it is a ground station still is
/// unknown, and a vehicle's HEARTBEAT from a foreign sysid does not make it a station.
#[test]
fn a_forwarded_ground_station_is_heard_not_noise() {
    use mavlink::dialects::common::{
        MavAutopilot, MavModeFlag, MavState, MavType, COMMAND_LONG_DATA, HEARTBEAT_DATA,
    };
    let s = paper_at_250_hz();
    let mut l = Loop::new(&s, None);
    let h = |sysid: u32| MavHeader {
        system_id: sysid,
        component_id: 190,
        sequence: 0,
    };
    let heartbeat = |mavtype| {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    };
    let command = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA::default());
    for k in 0..5u64 {
        let t = Duration::from_millis(2000 + 1000 * k);
        l.inject.push((t, 0, 0, h(245), heartbeat(MavType::MAV_TYPE_GCS)));
        l.inject.push((t, 0, 0, h(245), command.clone()));
        // A foreign vehicle's HEARTBEAT, and a stranger's command.
        l.inject
            .push((t, 0, 0, h(77), heartbeat(MavType::MAV_TYPE_FIXED_WING)));
        l.inject.push((t, 0, 0, h(78), command.clone()));
    }
    l.run(Duration::from_secs(8), |_| {});
    let stats = l.core.stats();
    assert_eq!(stats.ground_station_frames, 10);
    assert_eq!(stats.unknown_system, 10);
    // Its commands are not the bridge's to obey: the vehicles fly on.
    for k in 0..4 {
        assert_eq!(l.core.session(k).phase(), Phase::Engaged, "slot {k}");
    }
}

#[test]
fn a_forged_system_time_moves_no_vehicle_s_mission_time() {
    use mavlink::dialects::common::SYSTEM_TIME_DATA;
    let s = paper_at_250_hz();
    let mut l = Loop::new(&s, None);
    let h = MavHeader {
        system_id: 3,
        component_id: 1,
        sequence: 0,
    };
    for k in 0..10u64 {
        let t = Duration::from_millis(10_000 + 200 * k);
        let jump_us: i64 = if k % 2 == 0 {
            1_000_000_000_000_000
        } else {
            -1_000_000_000_000_000
        };
        let unix = BOOT_UTC_USEC as i64 + t.as_micros() as i64 + jump_us;
        let forged = MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_unix_usec: unix.max(1) as u64,
            time_boot_ms: t.as_millis() as u32,
        });
        l.inject.push((t, 2, 2, h, forged));
    }
    let mut worst_s: f64 = 0.0;
    l.run(Duration::from_secs(30), |l| {
        if l.now.as_millis() % 100 == 0 {
            if let Some(fleet) = l.core.mission_time_s(l.now) {
                worst_s = worst_s.max((fleet - l.mission_s()).abs());
            }
            for k in 0..4 {
                if let Some(t) = l.core.status(k).last_t_s {
                    worst_s = worst_s.max((t - l.mission_s()).abs());
                }
            }
        }
    });
    // Telemetry latency is the only difference in this loop: well under one tick of 4 ms.
    assert!(
        worst_s < 0.01,
        "a mission time strayed {worst_s} s from the SITL's"
    );
    assert_eq!(l.core.clock().stats().claims_refused, 10);
    assert_eq!(l.core.clock().stats().samples_restamped, 0);
    for k in 0..4 {
        assert_eq!(l.core.session(k).phase(), Phase::Engaged, "slot {k}");
    }
    assert!(l.mu1(&s) < 1.0, "μ1 = {}", l.mu1(&s));
    check_setpoints(&l.records, &s);
}

/// Runs 9 s; slot 0's (ms, neighbours used, dropped) every 100 ms.
fn neighbours_of_slot_0(l: &mut Loop) -> Vec<(u128, usize, usize)> {
    let mut seen = Vec::new();
    l.run(Duration::from_secs(9), |l| {
        if l.now.as_millis() % 100 == 0 {
            let st = l.core.status(0);
            seen.push((l.now.as_millis(), st.neighbours_used, st.neighbours_dropped));
        }
    });
    seen
}

#[test]
fn a_silent_neighbour_drops_out_of_r_i_and_stays_out_once_released() {
    let s = paper_at_250_hz();
    let mut l = Loop::new(&s, None);
    // Vehicle 2 (slot 1) goes silent from 5 s to 7 s. Slot 0's neighbours are 1 and 3.
    l.mute = |k, now| k == 1 && now > Duration::from_secs(5) && now <= Duration::from_secs(7);
    let seen = neighbours_of_slot_0(&mut l);
    let at = |ms: u128| seen.iter().find(|x| x.0 == ms).map(|x| (x.1, x.2)).unwrap();
    assert_eq!(at(4900), (2, 0), "both heard before");
    // Dropped once older than neighbour_max_age_s (0.5 s), and only then.
    assert_eq!(at(5400), (2, 0));
    assert_eq!(at(5600), (1, 1));
    assert_eq!(at(6900), (1, 1));
    // PX4's offboard loss held it meanwhile: released, it is no neighbour again (its own
    // hold would drag the formation after it), fresh samples or not.
    assert_eq!(at(7100), (1, 1));
    assert_eq!(at(8900), (1, 1));
    assert_eq!(
        l.core.session(1).phase(),
        Phase::Released,
        "PX4's offboard loss released it"
    );
}

#[test]
fn a_neighbour_silent_for_less_than_the_offboard_loss_comes_back_with_its_heartbeat() {
    let s = paper_at_250_hz();
    let mut l = Loop::new(&s, None);
    // 0.7 s of silence: past the bridge's staleness (0.5 s), inside PX4's offboard loss (1 s).
    l.mute = |k, now| k == 1 && now > Duration::from_secs(5) && now <= Duration::from_millis(5700);
    let seen = neighbours_of_slot_0(&mut l);
    let at = |ms: u128| seen.iter().find(|x| x.0 == ms).map(|x| (x.1, x.2)).unwrap();
    assert_eq!(at(5600), (1, 1));
    // Back once a HEARTBEAT (1 Hz) has shown OFFBOARD again, and then for good.
    let back = seen
        .iter()
        .find(|x| x.0 > 5700 && x.1 == 2)
        .map(|x| x.0)
        .expect("it comes back");
    assert!(back <= 6800, "back at {back} ms");
    assert!(seen.iter().filter(|x| x.0 >= back).all(|x| x.1 == 2));
    assert_eq!(l.core.session(1).phase(), Phase::Engaged);
}

/// The operator's commands take the same steps as the mission's: hold hands vehicle 2 to
/// AUTO.LOITER (acknowledged) while the others stay engaged; engage takes it back through
/// PX4's pre-stream; a bad command is refused with its field, changing nothing.
#[test]
fn the_operator_holds_and_takes_back_one_vehicle() {
    use skein::bridge::view::OperatorAction;
    let s = paper_at_250_hz();
    let mut l = Loop::new(&s, None);
    l.run(Duration::from_secs(4), |_| {});
    assert!((0..4).all(|k| l.core.session(k).phase() == Phase::Engaged));
    let refused = l.core.operate(l.now, 7, OperatorAction::Hold).unwrap_err();
    assert_eq!(refused.field, "slot");
    let refused = l.core.operate(l.now, 1, OperatorAction::Engage).unwrap_err();
    assert_eq!(
        (refused.field, refused.reason.as_str()),
        ("action", "already under formation control")
    );
    assert_eq!(
        l.core.session(1).phase(),
        Phase::Engaged,
        "a refusal changes nothing"
    );
    l.core.operate(l.now, 1, OperatorAction::Hold).unwrap();
    l.run(Duration::from_secs(6), |_| {});
    assert_eq!(l.vehicles[1].mode(), Mode::Hold);
    assert_eq!(l.core.session(1).phase(), Phase::Closed);
    assert!([0, 2, 3]
        .iter()
        .all(|&k| l.core.session(k).phase() == Phase::Engaged));
    let view = l.core.view(l.now);
    assert_eq!(view.vehicles.len(), 4);
    assert_eq!(view.vehicles[1].phase, "Closed");
    assert!(view
        .vehicles
        .iter()
        .all(|v| v.pos_ned_m.is_some() && v.sample_age_s.unwrap() < 0.1));
    assert_eq!(view.edges.len(), s.graph.edge_count());
    l.core.operate(l.now, 1, OperatorAction::Engage).unwrap();
    l.run(Duration::from_secs(9), |_| {});
    assert_eq!(l.vehicles[1].mode(), Mode::External);
    assert_eq!(l.core.session(1).phase(), Phase::Engaged);
    check_setpoints(&l.records, &s);
}
