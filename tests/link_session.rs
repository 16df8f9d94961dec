//! Link sessions driven by simulated time with no sockets, against the SITL's sans-IO
//! vehicle: handshake timing, retries, pilot override, stale own telemetry, link loss and
//! recovery, and shutdown ordering.

use std::time::Duration;

use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavMessage, ATTITUDE_DATA, COMMAND_LONG_DATA, HEARTBEAT_DATA, RADIO_STATUS_DATA,
};
use mavlink::MavHeader;
use skein::link::{Event, Phase, Session, SessionConfig};
use skein_protocol::mode::{Flavour, Mode};
use skein_protocol::setpoint::AttitudeSetpoint;
use skein_sitl::aircraft::{PointMassState, Vec3};
use skein_sitl::vehicle::{ModeChangeReason, Vehicle, VehicleConfig, VehicleEvent};

const BRIDGE: MavHeader = MavHeader {
    system_id: 250,
    component_id: 191,
    sequence: 0,
};
const PILOT: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};
/// The harness's time step.
const TICK: Duration = Duration::from_millis(1);

fn ms(x: u64) -> Duration {
    Duration::from_millis(x)
}

/// Wings level, nose slightly up, heading east, a fifth of the throttle.
const LEVEL: AttitudeSetpoint = AttitudeSetpoint {
    roll_rad: 0.0,
    pitch_rad: 0.02,
    yaw_rad: std::f64::consts::FRAC_PI_2,
    thrust: 0.2,
};

/// Which way a message travels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Dir {
    Up,
    Down,
}

/// A session and a SITL vehicle, with a filter that can drop messages in either direction.
struct Pair {
    session: Session,
    vehicle: Vehicle,
    now: Duration,
    events: Vec<(Duration, Event)>,
    vehicle_events: Vec<(Duration, VehicleEvent)>,
    /// Everything the session sent, with its time.
    sent: Vec<(Duration, MavMessage)>,
    /// Everything that reached the vehicle.
    delivered: Vec<(Duration, MavMessage)>,
    /// Also offer a setpoint every 20 ms whether or not a sample came (a timer-driven driver).
    offer_on_timer: bool,
}

impl Pair {
    fn new(flavour: Flavour, edit: impl FnOnce(&mut SessionConfig)) -> Self {
        Self::with_vehicle(flavour, edit, |_| {})
    }

    fn with_vehicle(
        flavour: Flavour,
        edit: impl FnOnce(&mut SessionConfig),
        edit_vehicle: impl FnOnce(&mut VehicleConfig),
    ) -> Self {
        let mut vc = VehicleConfig::px4(
            1,
            1.8,
            PointMassState::new(Vec3::new(0.0, 0.0, 500.0), Vec3::new(0.0, 60.0, 0.0)),
        );
        vc.flavour = flavour;
        edit_vehicle(&mut vc);
        let mut sc = SessionConfig::new(1, Flavour::Px4);
        edit(&mut sc);
        Self {
            session: Session::new(sc),
            vehicle: Vehicle::new(vc),
            now: Duration::ZERO,
            events: Vec::new(),
            vehicle_events: Vec::new(),
            sent: Vec::new(),
            delivered: Vec::new(),
            offer_on_timer: false,
        }
    }

    /// Runs until `until`, passing each message through `keep(now, dir, message)`.
    fn run(&mut self, until: Duration, mut keep: impl FnMut(Duration, Dir, &MavMessage) -> bool) {
        while self.now < until {
            self.now += TICK;
            let now = self.now;
            self.vehicle.step(now);
            while let Some(t) = self.vehicle.poll_transmit(now) {
                if keep(now, Dir::Down, &t.message) {
                    self.session.handle_message(now, &t.header, &t.message);
                }
            }
            while let Some(e) = self.vehicle.poll_event() {
                self.vehicle_events.push((now, e));
            }
            if self.session.poll_timeout().is_some_and(|t| t <= now) {
                self.session.handle_timeout(now);
            }
            while let Some(e) = self.session.poll_event() {
                if let Event::Sample(s) = &e {
                    self.session.submit_setpoint(now, s.time_boot_ms, &LEVEL);
                }
                // The fleet core's part for a fleet of one: its origin anchors the frame.
                if let Event::Origin { .. } = &e {
                    self.session.place(Ok(Vec3::zeros()));
                }
                self.events.push((now, e));
            }
            if self.offer_on_timer && now.as_millis().is_multiple_of(20) {
                self.session.submit_setpoint(now, now.as_millis() as u32, &LEVEL);
            }
            while let Some(m) = self.session.poll_transmit() {
                self.sent.push((now, m.clone()));
                if keep(now, Dir::Up, &m) {
                    self.vehicle.handle_message(now, &BRIDGE, &m);
                    self.delivered.push((now, m));
                }
            }
        }
    }

    fn run_clean(&mut self, until: Duration) {
        self.run(until, |_, _, _| true);
    }

    /// A pilot (or another GCS) switches the vehicle's mode.
    fn pilot_sets(&mut self, mode: Mode) {
        let (p2, p3) = self.vehicle.config().flavour.command_params(mode);
        let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: 1.0,
            param2: p2,
            param3: p3,
            param4: 0.0,
            param5: 0.0,
            param6: 0.0,
            param7: 0.0,
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            target_system: 1,
            target_component: 1,
            confirmation: 0,
        });
        self.vehicle.handle_message(self.now, &PILOT, &cmd);
    }

    fn first_event(&self, pred: impl Fn(&Event) -> bool) -> Option<Duration> {
        self.events.iter().find(|(_, e)| pred(e)).map(|(t, _)| *t)
    }

    fn count_events(&self, pred: impl Fn(&Event) -> bool) -> usize {
        self.events.iter().filter(|(_, e)| pred(e)).count()
    }
}

/// Why the discovery deadline gave the vehicle up.
fn not_engaged(p: &Pair) -> skein::link::NotEngaged {
    p.events
        .iter()
        .find_map(|(_, e)| match e {
            Event::NotEngaged { why } => Some(*why),
            _ => None,
        })
        .expect("given up at the discovery deadline")
}

fn is_setpoint(m: &MavMessage) -> bool {
    matches!(m, MavMessage::SET_ATTITUDE_TARGET(_))
}

fn mode_request(m: &MavMessage) -> Option<(f32, f32)> {
    match m {
        MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE => Some((c.param2, c.param3)),
        _ => None,
    }
}

fn sent_times(p: &Pair, pred: impl Fn(&MavMessage) -> bool) -> Vec<Duration> {
    p.sent.iter().filter(|(_, m)| pred(m)).map(|(t, _)| *t).collect()
}

fn engaged_pair(flavour: Flavour, edit: impl FnOnce(&mut SessionConfig)) -> Pair {
    let mut p = Pair::new(flavour, edit);
    p.run_clean(ms(3000));
    assert_eq!(p.session.phase(), Phase::Engaged, "{:?}", p.events);
    assert_eq!(p.vehicle.mode(), Mode::External);
    p
}

#[test]
fn px4_offboard_is_requested_only_after_more_than_a_second_of_streaming() {
    let mut p = Pair::new(Flavour::Px4, |_| {});
    p.run_clean(ms(3000));
    let setpoints = sent_times(&p, is_setpoint);
    let requests = sent_times(&p, |m| mode_request(m).is_some());
    let first_sp = setpoints[0];
    let first_request = requests[0];
    assert!(
        first_request > first_sp + ms(1000),
        "OFFBOARD requested {first_request:?}, stream began {first_sp:?}"
    );
    // Every setpoint gap before the request was well under 500 ms (≥ 2 Hz).
    let before: Vec<_> = setpoints.iter().filter(|t| **t <= first_request).collect();
    assert!(before.windows(2).all(|w| *w[1] - *w[0] < ms(500)));
    assert!(before.len() > 50, "{} setpoints before the request", before.len());
    // The request asked for OFFBOARD (main mode 6) and HEARTBEAT confirmed it.
    assert_eq!(
        mode_request(&p.sent.iter().find(|(t, _)| *t == first_request).unwrap().1),
        Some((6.0, 0.0))
    );
    assert_eq!(requests.len(), 1, "one request sufficed");
    let engaged = p
        .first_event(|e| matches!(e, Event::Engaged { attempts: 1 }))
        .unwrap();
    assert!(engaged > first_request && engaged <= first_request + ms(1100));
    assert_eq!(p.vehicle.mode(), Mode::External);
    assert_eq!(p.session.phase(), Phase::Engaged);
    // Discovery asked for the rates and AUTOPILOT_VERSION, and got it.
    assert!(p
        .first_event(|e| matches!(e, Event::AutopilotVersion { .. }))
        .is_some());
    assert_eq!(p.count_events(|e| matches!(e, Event::SetupFailed { .. })), 0);
}

#[test]
fn ardu_plane_goes_guided_with_the_first_setpoint() {
    let mut p = Pair::new(Flavour::ArduPlane, |_| {});
    p.run_clean(ms(2000));
    let first_sp = sent_times(&p, is_setpoint)[0];
    let request = p.sent.iter().find(|(_, m)| mode_request(m).is_some()).unwrap();
    assert_eq!(mode_request(&request.1), Some((15.0, 0.0)));
    assert!(request.0 <= first_sp + ms(25));
    assert_eq!(
        p.session.flavour(),
        Flavour::ArduPlane,
        "from HEARTBEAT.autopilot"
    );
    assert_eq!(p.session.phase(), Phase::Engaged);
    assert_eq!(p.vehicle.mode(), Mode::External);
}

#[test]
fn an_unanswered_mode_request_is_retried_with_bounded_backoff_then_given_up() {
    let mut p = Pair::new(Flavour::Px4, |_| {});
    // The vehicle never hears a mode request.
    p.run(ms(40_000), |_, dir, m| {
        !(dir == Dir::Up && mode_request(m).is_some())
    });
    let requests = sent_times(&p, |m| mode_request(m).is_some());
    assert_eq!(requests.len(), 8, "max_engage_attempts");
    let gaps: Vec<u128> = requests.windows(2).map(|w| (w[1] - w[0]).as_millis()).collect();
    assert_eq!(gaps, vec![500, 1000, 2000, 4000, 4000, 4000, 4000]);
    let confirmations: Vec<u8> = p
        .sent
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_DO_SET_MODE => Some(c.confirmation),
            _ => None,
        })
        .collect();
    assert_eq!(confirmations, (0..8).collect::<Vec<u8>>());
    assert_eq!(p.session.phase(), Phase::Failed);
    let failed = p.first_event(|e| matches!(e, Event::EngageFailed)).unwrap();
    // Hands off after giving up: no setpoints either.
    assert!(sent_times(&p, is_setpoint).iter().all(|t| *t <= failed));
    assert_eq!(p.vehicle.mode(), Mode::Hold);
}

#[test]
fn a_request_lost_once_is_retried_and_engages() {
    let mut p = Pair::new(Flavour::Px4, |_| {});
    let mut dropped = 0;
    p.run(ms(4000), |_, dir, m| {
        if dir == Dir::Up && mode_request(m).is_some() && dropped == 0 {
            dropped += 1;
            return false;
        }
        true
    });
    assert_eq!(p.session.phase(), Phase::Engaged);
    assert!(p
        .first_event(|e| matches!(e, Event::Engaged { attempts: 2 }))
        .is_some());
}

#[test]
fn a_pilot_switch_releases_the_vehicle_for_good() {
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    p.pilot_sets(Mode::Hold);
    let switched = p.now;
    p.run_clean(ms(15_000));
    let released = p
        .first_event(|e| {
            matches!(
                e,
                Event::Released {
                    will_reengage: false,
                    ..
                }
            )
        })
        .unwrap();
    assert!(released - switched <= ms(1100), "noticed within one heartbeat");
    assert_eq!(p.session.phase(), Phase::Released);
    // After the release, Skein sent nothing more: no setpoints, no mode requests.
    assert!(p.sent.iter().all(|(t, _)| *t <= released), "{:?}", p.sent.last());
    assert_eq!(p.vehicle.mode(), Mode::Hold);
}

#[test]
fn with_reengage_a_released_vehicle_goes_through_the_handshake_again() {
    let mut p = engaged_pair(Flavour::Px4, |c| c.reengage = true);
    p.pilot_sets(Mode::Hold);
    p.run_clean(ms(8000));
    assert_eq!(p.count_events(|e| matches!(e, Event::Engaged { .. })), 2);
    assert_eq!(p.vehicle.mode(), Mode::External);
    let released = p.first_event(|e| matches!(e, Event::Released { .. })).unwrap();
    let second_request = sent_times(&p, |m| mode_request(m).is_some())
        .into_iter()
        .find(|t| *t > released)
        .unwrap();
    assert!(second_request - released > ms(1000), "a fresh pre-stream");
}

#[test]
fn stale_own_telemetry_stops_commands_and_the_autopilot_failsafe_takes_over() {
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    p.offer_on_timer = true;
    let cut = p.now;
    // Position telemetry stops; heartbeats still arrive.
    p.run(ms(6000), |t, dir, m| {
        !(t > cut && dir == Dir::Down && matches!(m, MavMessage::LOCAL_POSITION_NED(_)))
    });
    let stale = p.first_event(|e| matches!(e, Event::OwnTelemetryStale)).unwrap();
    assert!(
        stale - cut <= ms(520) && stale - cut >= ms(480),
        "{:?}",
        stale - cut
    );
    let last_sp = *sent_times(&p, is_setpoint).last().unwrap();
    assert!(last_sp < stale, "no setpoint after telemetry went stale");
    assert!(p.session.stats().setpoints_withheld > 100);
    // PX4's offboard loss (1 s after the last setpoint) put it in hold, and Skein treats
    // that as a release rather than grabbing the vehicle back.
    let failsafe = p
        .vehicle_events
        .iter()
        .find(|(_, e)| {
            matches!(
                e,
                VehicleEvent::ModeChanged {
                    reason: ModeChangeReason::SetpointTimeout,
                    ..
                }
            )
        })
        .map(|(t, _)| *t)
        .unwrap();
    assert!(failsafe - last_sp >= ms(1000) && failsafe - last_sp <= ms(1010));
    assert_eq!(p.session.phase(), Phase::Released);
    assert!(!p.session.commanding());
}

#[test]
fn link_loss_is_declared_after_3_5_s_and_recovery_does_not_retake_the_vehicle() {
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    let cut = p.now;
    let end = cut + ms(5000);
    p.run(ms(12_000), |t, _, _| !(t > cut && t <= end));
    let lost = p.first_event(|e| matches!(e, Event::LinkLost)).unwrap();
    // Any message from the autopilot proves the link, so the 3.5 s run from its last
    // telemetry, within a period of the cut.
    assert!(
        lost - cut >= ms(3450) && lost - cut <= ms(3500),
        "{:?}",
        lost - cut
    );
    assert!(sent_times(&p, is_setpoint)
        .iter()
        .all(|t| *t <= cut + ms(600) || *t > end));
    let restored = p.first_event(|e| matches!(e, Event::LinkRestored)).unwrap();
    assert!(restored > end && restored <= end + ms(1100));
    // The vehicle fell back to hold on its own; Skein respects that.
    assert_eq!(p.vehicle.mode(), Mode::Hold);
    assert_eq!(p.session.phase(), Phase::Released);
    assert!(p
        .sent
        .iter()
        .all(|(t, m)| *t <= end + ms(1100) || !is_setpoint(m)));
}

#[test]
fn lost_heartbeats_with_telemetry_flowing_are_not_a_lost_link() {
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    let start = p.now;
    // Ten seconds without one HEARTBEAT reaching the bridge: over a lossy radio, 1 Hz
    // heartbeats are the likeliest frames to go missing three in a row.
    p.run(start + ms(10_000), |_, dir, m| {
        dir == Dir::Up || !matches!(m, MavMessage::HEARTBEAT(_))
    });
    assert_eq!(p.count_events(|e| matches!(e, Event::LinkLost)), 0);
    assert!(!p.session.link_lost());
    assert_eq!(p.session.phase(), Phase::Engaged);
    assert_eq!(p.vehicle.mode(), Mode::External);
    let late = sent_times(&p, is_setpoint)
        .into_iter()
        .filter(|t| *t > start + ms(9000))
        .count();
    assert!(late >= 45, "{late} setpoints in the last second");
}

#[test]
fn only_the_autopilot_keeps_the_link_alive() {
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    let cut = p.now;
    // The autopilot goes silent; the local radio's RADIO_STATUS (even under the vehicle's
    // ids), a companion, a camera and a second "autopilot" sharing its sysid keep talking.
    let on_sysid_1 = |component_id| MavHeader {
        system_id: 1,
        component_id,
        sequence: 0,
    };
    let (radio, companion, camera) = (on_sysid_1(1), on_sysid_1(191), on_sysid_1(100));
    let companion_beat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..HEARTBEAT_DATA::default()
    });
    // A second component that calls itself an autopilot is not the one discovered.
    let other_autopilot = on_sysid_1(2);
    let other_beat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        ..HEARTBEAT_DATA::default()
    });
    let mut t = cut;
    while t < cut + ms(5000) {
        p.run(t + ms(100), |_, dir, _| dir == Dir::Up);
        t = p.now;
        p.session
            .handle_message(t, &radio, &MavMessage::RADIO_STATUS(RADIO_STATUS_DATA::default()));
        p.session.handle_message(t, &companion, &companion_beat);
        p.session.handle_message(t, &other_autopilot, &other_beat);
        p.session
            .handle_message(t, &camera, &MavMessage::ATTITUDE(ATTITUDE_DATA::default()));
    }
    let lost = p.first_event(|e| matches!(e, Event::LinkLost)).unwrap();
    // Any message from the autopilot counts, so the clock starts at its last one, within a
    // telemetry period of the cut.
    assert!(
        lost - cut >= ms(3450) && lost - cut <= ms(3500),
        "{:?}",
        lost - cut
    );
}

#[test]
fn after_a_link_cut_reengage_takes_the_vehicle_back() {
    let mut p = engaged_pair(Flavour::Px4, |c| c.reengage = true);
    let cut = p.now;
    let end = cut + ms(5000);
    p.run(ms(13_000), |t, _, _| !(t > cut && t <= end));
    assert_eq!(p.session.phase(), Phase::Engaged);
    assert_eq!(p.vehicle.mode(), Mode::External);
    assert_eq!(p.count_events(|e| matches!(e, Event::Engaged { .. })), 2);
}

#[test]
fn shutdown_commands_hold_first_then_closes_on_the_ack() {
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    let start = p.now;
    p.session.begin_shutdown(start);
    assert_eq!(p.session.phase(), Phase::ShuttingDown);
    p.run_clean(start + ms(2000));
    let after: Vec<_> = p.sent.iter().filter(|(t, _)| *t >= start).collect();
    assert_eq!(mode_request(&after[0].1), Some((4.0, 3.0)), "AUTO.LOITER first");
    assert!(
        after.iter().all(|(_, m)| !is_setpoint(m)),
        "no setpoint after shutdown began"
    );
    let closed = p
        .first_event(|e| matches!(e, Event::Closed { acknowledged: true }))
        .unwrap();
    assert!(closed - start <= ms(5));
    assert_eq!(p.session.phase(), Phase::Closed);
    assert_eq!(p.vehicle.mode(), Mode::Hold);
    assert!(
        p.session.poll_timeout().is_none_or(|t| t > p.now),
        "nothing left to do"
    );
}

/// The envelope guard's `action = "rtl"`: the release commands PX4's AUTO.RTL, not its
/// loiter, and closes once the vehicle is there.
#[test]
fn a_release_to_rtl_commands_return_to_launch() {
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    let start = p.now;
    p.session.begin_release(start, Mode::Rtl);
    assert_eq!(p.session.phase(), Phase::ShuttingDown);
    p.run_clean(start + ms(2000));
    let after: Vec<_> = p.sent.iter().filter(|(t, _)| *t >= start).collect();
    assert_eq!(mode_request(&after[0].1), Some((4.0, 5.0)), "AUTO.RTL first");
    assert_eq!(p.session.phase(), Phase::Closed);
    assert_eq!(p.vehicle.mode(), Mode::Rtl);
}

#[test]
fn shutdown_without_an_answer_retries_and_ends_within_its_bound() {
    let mut p = engaged_pair(Flavour::ArduPlane, |_| {});
    let start = p.now;
    p.session.begin_shutdown(start);
    p.run(start + ms(5000), |t, _, _| t < start);
    let holds = sent_times(&p, |m| mode_request(m) == Some((12.0, 0.0)));
    assert_eq!(holds.len(), 6, "every 0.5 s for 3 s");
    let closed = p
        .first_event(|e| matches!(e, Event::Closed { acknowledged: false }))
        .unwrap();
    assert_eq!(closed - start, ms(3000));
}

#[test]
fn shutdown_leaves_a_released_vehicle_alone() {
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    p.pilot_sets(Mode::Rtl);
    p.run_clean(p.now + ms(1500));
    assert_eq!(p.session.phase(), Phase::Released);
    let start = p.now;
    p.session.begin_shutdown(start);
    p.run_clean(start + ms(1000));
    assert!(p.sent.iter().all(|(t, _)| *t < start));
    assert_eq!(p.session.phase(), Phase::Closed);
    assert_eq!(p.vehicle.mode(), Mode::Rtl);
}

#[test]
fn a_listening_session_never_transmits() {
    let mut p = Pair::new(Flavour::Px4, |c| c.commanded = false);
    p.run_clean(ms(3000));
    assert!(p.sent.is_empty());
    assert_eq!(p.session.phase(), Phase::Listening);
    assert!(p.session.stats().samples > 100);
    assert!(
        p.first_event(|e| matches!(e, Event::SystemTime { unix_us, .. } if *unix_us > 0))
            .is_some(),
        "SYSTEM_TIME reaches the clock"
    );
}

#[test]
fn timesync_measures_the_round_trip_and_answers_the_vehicle() {
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    // The harness delivers within its 1 ms tick.
    let rtt = p.session.rtt().expect("measured");
    assert!(rtt <= ms(1), "{rtt:?}");
    let probes = sent_times(&p, |m| matches!(m, MavMessage::TIMESYNC(t) if t.tc1 == 0));
    assert!(probes.len() >= 2 && probes.windows(2).all(|w| w[1] - w[0] == ms(1000)));
    // A request from the vehicle's side (tc1 = 0) gets our clock back.
    let request = MavMessage::TIMESYNC(mavlink::dialects::common::TIMESYNC_DATA {
        tc1: 0,
        ts1: 42,
        target_system: 250,
        target_component: 191,
    });
    let header = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    p.session.handle_message(p.now, &header, &request);
    let reply = std::iter::from_fn(|| p.session.poll_transmit())
        .find(|m| matches!(m, MavMessage::TIMESYNC(_)))
        .unwrap();
    assert!(matches!(reply, MavMessage::TIMESYNC(t) if t.ts1 == 42 && t.tc1 == p.now.as_nanos() as i64));
}

#[test]
fn quiet_streams_switch_off_what_the_bridge_does_not_parse() {
    let mut p = Pair::new(Flavour::Px4, |c| c.quiet_streams = true);
    p.run_clean(ms(3000));
    let offs = p
        .sent
        .iter()
        .filter(|(_, m)| {
            matches!(m, MavMessage::COMMAND_LONG(c)
                if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL && c.param2 == -1.0)
        })
        .count();
    assert_eq!(offs, 5);
    assert_eq!(p.count_events(|e| matches!(e, Event::SetupFailed { .. })), 0);
    // The vehicle stopped GLOBAL_POSITION_INT but still streams what the bridge uses.
    let mut kinds = std::collections::HashSet::new();
    let later = p.now;
    p.run(later + ms(1000), |_, dir, m| {
        if dir == Dir::Down {
            kinds.insert(format!("{:?}", std::mem::discriminant(m)));
        }
        true
    });
    let global = format!(
        "{:?}",
        std::mem::discriminant(&MavMessage::GLOBAL_POSITION_INT(Default::default()))
    );
    let local = format!(
        "{:?}",
        std::mem::discriminant(&MavMessage::LOCAL_POSITION_NED(Default::default()))
    );
    assert!(!kinds.contains(&global) && kinds.contains(&local));
    assert_eq!(p.session.phase(), Phase::Engaged);
}

/// A HEARTBEAT from the discovered autopilot that contradicts discovery (another autopilot
/// or vehicle type, no custom-mode flag, a mode word PX4 never sends) is counted and
/// ignored; a real mode change to a mode Skein does not fly still releases the vehicle.
#[test]
fn a_heartbeat_that_contradicts_discovery_is_counted_and_ignored() {
    use mavlink::dialects::common::{MavModeFlag, MavType};
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    let autopilot = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    let beat = |autopilot: MavAutopilot, mavtype: MavType, base: MavModeFlag, custom_mode: u32| {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode,
            mavtype,
            autopilot,
            base_mode: base,
            system_status: mavlink::dialects::common::MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    };
    let custom = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    let px4 = MavAutopilot::MAV_AUTOPILOT_PX4;
    let plane = MavType::MAV_TYPE_FIXED_WING;
    let forgeries = [
        beat(px4, plane, custom, 0xdead_beef),
        beat(px4, plane, custom, 13 << 16),
        beat(px4, plane, MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED, 1 << 16),
        beat(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, plane, custom, 0),
        beat(px4, MavType::MAV_TYPE_QUADROTOR, custom, 1 << 16),
    ];
    let t = p.now;
    for f in &forgeries {
        p.session.handle_message(t, &autopilot, f);
    }
    assert_eq!(p.session.phase(), Phase::Engaged);
    assert_eq!(p.session.mode(), Some(Mode::External));
    assert_eq!(p.session.stats().inconsistent_heartbeats, forgeries.len() as u64);
    // PX4 MANUAL, well formed: the pilot took it, and Skein lets go.
    p.session
        .handle_message(t, &autopilot, &beat(px4, plane, custom, 1 << 16));
    assert_eq!(p.session.phase(), Phase::Released);
    assert_eq!(p.session.mode(), None);
}

/// Frames that only count (refused samples, repeated AUTOPILOT_VERSION) raise no event:
/// whatever keeps the events cannot be grown by a flood of them.
#[test]
fn a_flood_of_refused_or_repeated_frames_raises_no_event() {
    use mavlink::dialects::common::{AUTOPILOT_VERSION_DATA, LOCAL_POSITION_NED_DATA};
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    while p.session.poll_event().is_some() {}
    let autopilot = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    let refused_before = p.session.stats().refused;
    let t = p.now;
    for k in 0..1000u32 {
        let poison = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: k,
            x: f32::NAN,
            ..Default::default()
        });
        p.session.handle_message(t, &autopilot, &poison);
        let version = MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA::default());
        p.session.handle_message(t, &autopilot, &version);
    }
    let mut raised = Vec::new();
    while let Some(e) = p.session.poll_event() {
        raised.push(e);
    }
    assert!(raised.is_empty(), "{raised:?}");
    assert_eq!(p.session.stats().refused - refused_before, 1000);
}

/// Issue #16 §4: the autopilot reboots in flight (silent 2 s, then a new boot in hold).
/// The session sees its boot clock restart, takes it for a new vehicle, and engages it
/// again after the pre-stream; it is never taken for a pilot's release.
#[test]
fn a_rebooted_autopilot_is_a_new_vehicle_and_is_engaged_again() {
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    p.run_clean(ms(5_000));
    p.vehicle.reboot(p.now, ms(2_000));
    p.run_clean(ms(12_000));
    let rebooted = p
        .first_event(|e| matches!(e, Event::Rebooted { .. }))
        .expect("the reboot is seen");
    assert!(rebooted > ms(7_000) && rebooted < ms(7_200), "{rebooted:?}");
    let told: Vec<_> = p
        .events
        .iter()
        .filter(|(_, e)| !matches!(e, Event::Sample(_) | Event::SystemTime { .. }))
        .collect();
    assert_eq!(
        p.count_events(|e| matches!(e, Event::Released { .. })),
        0,
        "{told:?}"
    );
    let engaged: Vec<Duration> = p
        .events
        .iter()
        .filter(|(_, e)| matches!(e, Event::Engaged { .. }))
        .map(|(t, _)| *t)
        .collect();
    assert_eq!(engaged.len(), 2, "{told:?}");
    // Back within the pre-stream and a HEARTBEAT of the new boot's first sample.
    assert!(
        engaged[1] > rebooted && engaged[1] - rebooted < ms(2_500),
        "{engaged:?}"
    );
    assert_eq!(p.session.phase(), Phase::Engaged);
    assert_eq!(p.vehicle.mode(), Mode::External);
    // The new boot's stream rates were asked for again.
    let asked = p.sent.iter().filter(|(t, m)| {
        *t >= rebooted
            && matches!(m, MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL)
    });
    assert!(asked.count() >= 2);
    // Every setpoint finite.
    assert!(p.sent.iter().all(|(_, m)| match m {
        MavMessage::SET_ATTITUDE_TARGET(s) => s.q.iter().chain([&s.thrust]).all(|x| x.is_finite()),
        _ => true,
    }));
}

/// A vehicle its pilot took is never taken back, reboot or not.
#[test]
fn a_reboot_never_takes_back_a_vehicle_its_pilot_took() {
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    p.pilot_sets(Mode::Rtl);
    p.run_clean(ms(5_000));
    assert_eq!(p.session.phase(), Phase::Released);
    p.vehicle.reboot(p.now, ms(2_000));
    p.run_clean(ms(15_000));
    assert_eq!(
        p.count_events(|e| matches!(e, Event::Rebooted { .. })),
        1,
        "{:?}",
        p.events
    );
    assert_eq!(p.session.phase(), Phase::Released);
    assert_eq!(p.vehicle.mode(), Mode::Hold);
    let after = p.first_event(|e| matches!(e, Event::Rebooted { .. })).unwrap();
    assert!(
        !p.sent
            .iter()
            .any(|(t, m)| *t >= after && (is_setpoint(m) || mode_request(m).is_some())),
        "commanded after the reboot"
    );
}

/// A mode change after a silence is held back only until the old boot talks on: a
/// failsafe's hold after a radio gap is believed (and released) within the wait.
#[test]
fn a_mode_change_after_a_silence_is_believed_when_the_old_clock_goes_on() {
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    // The radio drops everything both ways for 1.5 s: PX4 falls to hold.
    let (from, to) = (p.now, p.now + ms(1_500));
    p.run(ms(4_500), |t, _, _| !(t >= from && t < to));
    p.run_clean(ms(8_000));
    let released = p
        .first_event(|e| matches!(e, Event::Released { .. }))
        .expect("released after the gap");
    assert!(released < to + ms(1_100), "{released:?}");
    assert_eq!(p.count_events(|e| matches!(e, Event::Rebooted { .. })), 0);
    assert_eq!(p.session.phase(), Phase::Released);
}

/// The console's row: the autopilot's STATUSTEXT (printable characters only, up to its
/// NUL) and VFR_HUD airspeed, and never another component's.
#[test]
fn the_autopilots_status_text_and_airspeed_are_kept() {
    use mavlink::dialects::common::{MavSeverity, STATUSTEXT_DATA, VFR_HUD_DATA};
    let mut p = engaged_pair(Flavour::Px4, |_| {});
    let t = p.now;
    let autopilot = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    let camera = MavHeader {
        system_id: 1,
        component_id: 100,
        sequence: 0,
    };
    let mut text = [0u8; 50];
    text[..20].copy_from_slice(b"Takeoff\x1b[2J detected");
    let status = MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity: MavSeverity::MAV_SEVERITY_INFO,
        text: text.into(),
        ..Default::default()
    });
    p.session.handle_message(t, &camera, &status);
    assert_eq!(
        p.session.status_text(),
        None,
        "a camera's text is not the autopilot's"
    );
    p.session.handle_message(t, &autopilot, &status);
    assert_eq!(p.session.status_text(), Some("Takeoff?[2J detected"));
    let hud = |airspeed| {
        MavMessage::VFR_HUD(VFR_HUD_DATA {
            airspeed,
            ..Default::default()
        })
    };
    p.session.handle_message(t, &autopilot, &hud(17.5));
    assert_eq!(p.session.airspeed_mps(), Some(17.5));
    p.session.handle_message(t, &autopilot, &hud(f32::NAN));
    assert_eq!(p.session.airspeed_mps(), None, "a NaN airspeed is not shown");
    // The link's rate and loss, as the driver counts them (every third frame lost; a
    // camera's frames, on their own sequence, do not count).
    for k in 0..90u64 {
        let at = t + ms(10_000 + 20 * k);
        if k % 3 != 2 {
            p.session.count_frame(
                at,
                &MavHeader {
                    sequence: k as u8,
                    ..autopilot
                },
                true,
            );
        }
        p.session.count_frame(
            at,
            &MavHeader {
                sequence: 200,
                ..camera
            },
            true,
        );
    }
    let q = p.session.quality();
    assert!(
        (q.telemetry_hz().unwrap() - 33.3).abs() < 1.5,
        "{:?}",
        q.telemetry_hz()
    );
    assert!((q.loss().unwrap() - 1.0 / 3.0).abs() < 0.03, "{:?}", q.loss());
}

#[test]
fn a_vehicle_never_heard_is_given_up_at_the_discovery_deadline() {
    let mut p = Pair::new(Flavour::Px4, |c| c.discovery_timeout = Some(ms(5000)));
    // The vehicle's frames never arrive.
    p.run(ms(8000), |_, dir, _| dir == Dir::Up);
    let given_up: Vec<_> = p
        .events
        .iter()
        .filter_map(|(t, e)| match e {
            Event::NotEngaged { why } => Some((*t, *why)),
            _ => None,
        })
        .collect();
    assert_eq!(
        given_up,
        [(ms(5000), skein::link::NotEngaged::NotHeard { after_s: 5.0 })],
        "once, at the deadline"
    );
    assert_eq!(p.session.phase(), Phase::Failed);
    assert!(
        p.sent.is_empty(),
        "nothing was ever sent to a vehicle never heard"
    );
}

#[test]
fn a_vehicle_heard_only_unsigned_or_with_another_key_is_given_up_saying_so() {
    use skein_protocol::signing::Rejection;
    for (rejection, want) in [
        (
            Rejection::Unsigned,
            skein::link::NotEngaged::Unsigned { frames: 3 },
        ),
        (
            Rejection::BadSignature,
            skein::link::NotEngaged::WrongKey { frames: 3 },
        ),
        (Rejection::Replay, skein::link::NotEngaged::Replayed { frames: 3 }),
    ] {
        let mut p = Pair::new(Flavour::Px4, |c| c.discovery_timeout = Some(ms(2000)));
        for _ in 0..3 {
            p.session.refused(rejection);
        }
        p.run(ms(2500), |_, dir, _| dir == Dir::Up);
        assert_eq!(
            p.first_event(|e| *e == Event::NotEngaged { why: want }),
            Some(ms(2000)),
            "{rejection:?}: {:?}",
            p.events
        );
        assert!(want.to_string().contains("3"), "{want}");
    }
}

#[test]
fn an_engaged_vehicle_or_one_that_joins_later_is_not_judged_by_the_deadline() {
    // Engaged well before the deadline: nothing happens at it.
    let mut p = Pair::new(Flavour::Px4, |c| c.discovery_timeout = Some(ms(5000)));
    p.run_clean(ms(8000));
    assert_eq!(p.session.phase(), Phase::Engaged);
    assert_eq!(p.count_events(|e| matches!(e, Event::NotEngaged { .. })), 0);
    // Heard, but held back to join later in the mission: the deadline asks only that it
    // was heard.
    let mut p = Pair::new(Flavour::Px4, |c| {
        c.discovery_timeout = Some(ms(3000));
        c.hold_engage = true;
    });
    p.run_clean(ms(6000));
    assert_eq!(p.session.phase(), Phase::Streaming);
    assert_eq!(p.count_events(|e| matches!(e, Event::NotEngaged { .. })), 0);
    // Heard and allowed, but the vehicle refuses every mode request: given up at the
    // deadline, with its phase and attempts.
    let mut p = Pair::new(Flavour::Px4, |c| c.discovery_timeout = Some(ms(4000)));
    p.run(ms(6000), |_, dir, m| {
        !(dir == Dir::Up && mode_request(m).is_some())
    });
    let why = not_engaged(&p);
    assert!(
        matches!(why, skein::link::NotEngaged::NeverEngaged { phase: Phase::Engaging, attempts } if attempts >= 2),
        "{why:?}"
    );
    assert_eq!(p.session.phase(), Phase::Failed);
}

/// Issue #31 §2: the setpoints a session streams to ArduPlane never force its yaw, which
/// ArduPlane would fly as the rudder command (LEVEL's yaw is 90°: full right rudder).
#[test]
fn an_engaged_ardu_plane_never_has_its_rudder_forced() {
    let mut p = engaged_pair(Flavour::ArduPlane, |_| {});
    let mut worst = 0.0f64;
    for k in 1..=100 {
        p.run_clean(ms(3000 + 50 * k));
        worst = worst.max(p.vehicle.forced_rudder().abs());
    }
    assert_eq!(p.vehicle.mode(), Mode::External);
    assert!(p.delivered.iter().any(|(_, m)| is_setpoint(m)));
    assert_eq!(worst, 0.0, "the rudder stayed ArduPlane's");
}

/// A vehicle held back to join later, heard by the deadline, may still be allowed to
/// engage long after it: the deadline judged it once, as heard, and never again.
#[test]
fn a_vehicle_that_joins_after_the_discovery_deadline_still_engages() {
    let mut p = Pair::new(Flavour::Px4, |c| {
        c.discovery_timeout = Some(ms(3000));
        c.hold_engage = true;
    });
    p.run_clean(ms(10_000));
    assert_eq!(p.session.phase(), Phase::Streaming);
    p.session.allow_engage(p.now);
    p.run_clean(ms(14_000));
    assert_eq!(
        p.count_events(|e| matches!(e, Event::NotEngaged { .. })),
        0,
        "{:?}",
        p.events
    );
    assert_eq!(p.session.phase(), Phase::Engaged);
}

/// Issue #31 item 6: a vehicle whose GPS_GLOBAL_ORIGIN never comes (no fix, or an
/// autopilot that does not report one) has no place in the mission frame: it is asked for
/// every 2 s, nothing is ever commanded, and the discovery deadline gives it up saying why.
#[test]
fn a_vehicle_whose_origin_never_comes_is_never_commanded_and_is_refused_saying_why() {
    let mut p = Pair::new(Flavour::Px4, |c| c.discovery_timeout = Some(ms(7000)));
    p.run(ms(9000), |_, dir, m| {
        !(dir == Dir::Down && matches!(m, MavMessage::GPS_GLOBAL_ORIGIN(_)))
    });
    let requests = p
        .sent
        .iter()
        .filter(|(_, m)| {
            matches!(m, MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_REQUEST_MESSAGE
                && c.param1 == 49.0)
        })
        .count();
    assert!((3..=5).contains(&requests), "{requests} origin requests in 7 s");
    assert!(!p
        .sent
        .iter()
        .any(|(_, m)| is_setpoint(m) || mode_request(m).is_some()));
    assert_eq!(p.session.stats().samples, 0);
    assert!(p.session.stats().unplaced > 300);
    let why = not_engaged(&p);
    assert!(
        matches!(why, skein::link::NotEngaged::NoOrigin { requests: 3..=5 }),
        "{why:?}"
    );
    assert!(why.to_string().contains("GPS_GLOBAL_ORIGIN"), "{why}");
}

/// Once its origin comes, the vehicle is placed where the fleet core says, and every
/// sample is in the mission frame: the local position plus that offset.
#[test]
fn a_placed_vehicle_reports_its_samples_in_the_mission_frame() {
    let mut p = Pair::new(Flavour::Px4, |_| {});
    p.run_clean(ms(500));
    let origin = p
        .events
        .iter()
        .find_map(|(_, e)| match e {
            Event::Origin { origin } => Some(*origin),
            _ => None,
        })
        .expect("the SITL announces its origin");
    assert!((origin.lat_deg - 47.397742).abs() < 1e-6, "{origin:?}");
    // The fleet core's part, with the mission origin 300 m south and 200 m west of this
    // vehicle's: every later sample is moved by exactly that.
    let offset = Vec3::new(300.0, 200.0, -5.0);
    p.session.place(Ok(offset));
    let from = p.events.len();
    p.run_clean(ms(1500));
    let truth = p.vehicle.state().pos_neu_m;
    let last = p.events[from..]
        .iter()
        .rev()
        .find_map(|(_, e)| match e {
            Event::Sample(s) => Some(s.state.pos_neu_m),
            _ => None,
        })
        .unwrap();
    // One 20 ms sample behind the truth at 60 m/s.
    assert!(
        (last - (truth + offset)).norm() < 2.0,
        "{last:?} vs {truth:?} + {offset:?}"
    );
    assert_eq!(p.session.placement(), Some(offset));
}

/// Issue #31 item 8: before flight the session reads what the vehicle does if Skein stops.
/// With PX4's own defaults (COM_OBL_RC_ACT 0, NAV_RCL_ACT 2) and no RC, that is RTL, and
/// the emulated PX4 does it; with `--failsafe hold` the session writes COM_OBL_RC_ACT 5
/// (its bits, as PX4 reads an INT32), reads it back, and the vehicle then holds.
#[test]
fn the_loss_action_is_read_before_flight_and_failsafe_hold_sets_it() {
    for hold in [false, true] {
        let mut p = Pair::with_vehicle(
            Flavour::Px4,
            |c| c.failsafe_hold = hold,
            |v| {
                v.offboard_loss_action = 0;
                v.rc_loss_action = 2;
            },
        );
        p.run_clean(ms(3000));
        assert_eq!(p.session.phase(), Phase::Engaged);
        let values = p
            .events
            .iter()
            .find_map(|(_, e)| match e {
                Event::LossParams { values, missing } => {
                    assert!(missing.is_empty(), "{missing:?}");
                    Some(values.clone())
                }
                _ => None,
            })
            .expect("the loss parameters are read");
        let changed: Vec<&String> = p
            .events
            .iter()
            .filter_map(|(_, e)| match e {
                Event::ParamChanged { what, ok: true } => Some(what),
                _ => None,
            })
            .collect();
        let plan = skein::link::failsafe::loss_plan(Flavour::Px4, &values, 250).unwrap();
        let want = if hold { "hold" } else { "return" };
        assert!(plan.to_string().contains(want), "{plan}");
        assert_eq!(p.vehicle.config().offboard_loss_action, if hold { 5 } else { 0 });
        assert_eq!(changed.len(), usize::from(hold), "{changed:?}");
        // Skein stops: the vehicle does what the plan said, after COM_OF_LOSS_T.
        let stop = p.now;
        p.run(stop + ms(2000), |_, dir, m| !(dir == Dir::Up && is_setpoint(m)));
        let expected = if hold { Mode::Hold } else { Mode::Rtl };
        assert_eq!(p.vehicle.mode(), expected, "hold = {hold}");
    }
}
