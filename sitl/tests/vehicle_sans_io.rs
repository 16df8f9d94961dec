//! The SITL vehicle driven with simulated time and no sockets.

use std::time::Duration;

use mavlink::dialects::common::{
    AttitudeTargetTypemask, MavCmd, MavMessage, MavResult, COMMAND_LONG_DATA, SET_ATTITUDE_TARGET_DATA,
};
use mavlink::MavHeader;
use skein_protocol::mode::{Flavour, Mode};
use skein_protocol::setpoint::quaternion_from_euler;
use skein_sitl::aircraft::{PointMassState, Vec3};
use skein_sitl::mapping::{force_to_setpoint, FlightPath};
use skein_sitl::vehicle::{ModeChangeReason, Vehicle, VehicleConfig, VehicleEvent};

const GCS: MavHeader = MavHeader {
    system_id: 245,
    component_id: 190,
    sequence: 0,
};

fn ms(x: u64) -> Duration {
    Duration::from_millis(x)
}

fn cruise() -> PointMassState {
    PointMassState::new(Vec3::new(0.0, 0.0, 500.0), Vec3::new(0.0, 60.0, 0.0))
}

fn vehicle(flavour: Flavour) -> Vehicle {
    let mut cfg = VehicleConfig::px4(1, 1.8, cruise());
    cfg.flavour = flavour;
    Vehicle::new(cfg)
}

fn setpoint(roll: f64, pitch: f64, yaw: f64, thrust: f64) -> MavMessage {
    let q = quaternion_from_euler(roll, pitch, yaw).map(|c| c as f32);
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms: 0,
        q,
        body_roll_rate: 0.0,
        body_pitch_rate: 0.0,
        body_yaw_rate: 0.0,
        thrust: thrust as f32,
        target_system: 1,
        target_component: 1,
        type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        thrust_body: [0.0; 3],
    })
}

fn level() -> MavMessage {
    setpoint(0.0, 0.02, std::f64::consts::FRAC_PI_2, 0.2)
}

fn command(cmd: MavCmd, params: [f32; 7], target_system: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: params[0],
        param2: params[1],
        param3: params[2],
        param4: params[3],
        param5: params[4],
        param6: params[5],
        param7: params[6],
        command: cmd,
        target_system,
        target_component: 1,
        confirmation: 0,
    })
}

fn set_mode(flavour: Flavour, mode: f32) -> MavMessage {
    let _ = flavour;
    command(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, mode, 0.0, f32::NAN, f32::NAN, f32::NAN, f32::NAN],
        1,
    )
}

/// Drains the transmit queue at `now`; returns the acks and the last heartbeat's custom mode.
/// (command, result, target system, target component) of a COMMAND_ACK.
type Ack = (MavCmd, MavResult, u8, u8);

fn drain(v: &mut Vehicle, now: Duration) -> (Vec<Ack>, Option<u32>) {
    let (mut acks, mut mode) = (Vec::new(), None);
    while let Some(t) = v.poll_transmit(now) {
        match t.message {
            MavMessage::COMMAND_ACK(a) => {
                acks.push((a.command, a.result, a.target_system, a.target_component))
            }
            MavMessage::HEARTBEAT(h) => mode = Some(h.custom_mode),
            _ => {}
        }
    }
    (acks, mode)
}

fn ack_of(v: &mut Vehicle, now: Duration, msg: &MavMessage) -> MavResult {
    v.handle_message(now, &GCS, msg);
    let (acks, _) = drain(v, now);
    assert_eq!(acks.len(), 1, "exactly one ack");
    assert_eq!((acks[0].2, acks[0].3), (245, 190), "ack addressed to the sender");
    acks[0].1
}

/// Issue #16 §1: PX4's commander makes offboard available as soon as a setpoint is
/// recent (`OffboardChecks`): MAVSDK's pattern, one `set_attitude` and then
/// `offboard.start()`, is accepted.
#[test]
fn px4_accepts_offboard_as_soon_as_one_setpoint_is_recent() {
    let mut v = vehicle(Flavour::Px4);
    v.handle_message(ms(1000), &GCS, &level());
    assert_eq!(
        ack_of(&mut v, ms(1000), &set_mode(Flavour::Px4, 6.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(v.mode(), Mode::External);
    // Streamed on from there (one setpoint alone would meet the COM_OF_LOSS_T failsafe).
    for t in (1100..=3000).step_by(100) {
        v.handle_message(ms(t), &GCS, &level());
        v.step(ms(t));
    }
    let (_, hb) = drain(&mut v, ms(3000));
    assert_eq!(hb, Some(6 << 16), "the HEARTBEATs show OFFBOARD");
}

/// Issue #16 §1's second case: a client that pre-streams for exactly 1.0 s (20 Hz, the
/// last setpoint with the request) is accepted.
#[test]
fn px4_accepts_offboard_after_a_pre_stream_of_exactly_one_second() {
    let mut v = vehicle(Flavour::Px4);
    for t in (1000..=2000).step_by(50) {
        v.handle_message(ms(t), &GCS, &level());
        v.step(ms(t));
    }
    assert_eq!(
        ack_of(&mut v, ms(2000), &set_mode(Flavour::Px4, 6.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(v.mode(), Mode::External);
}

#[test]
fn px4_refuses_offboard_without_a_recent_setpoint() {
    let mut v = vehicle(Flavour::Px4);
    // None yet.
    assert_eq!(
        ack_of(&mut v, ms(500), &set_mode(Flavour::Px4, 6.0)),
        MavResult::MAV_RESULT_DENIED
    );
    // One at 1.0 s is stale once COM_OF_LOSS_T (1 s) has passed.
    v.handle_message(ms(1000), &GCS, &level());
    assert_eq!(
        ack_of(&mut v, ms(2000), &set_mode(Flavour::Px4, 6.0)),
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(v.mode(), Mode::Hold);
    // 0.9 s old is recent.
    v.handle_message(ms(3000), &GCS, &level());
    assert_eq!(
        ack_of(&mut v, ms(3900), &set_mode(Flavour::Px4, 6.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
}

#[test]
fn px4_offboard_loss_returns_hold_within_one_step() {
    let mut cfg = VehicleConfig::px4(1, 1.8, cruise());
    cfg.start_external = true;
    let mut v = Vehicle::new(cfg);
    v.handle_message(ms(500), &GCS, &level());
    // COM_OF_LOSS_T = 1 s after the last setpoint at 0.5 s.
    v.step(ms(1500));
    assert_eq!(
        v.mode(),
        Mode::External,
        "still offboard at exactly the loss time"
    );
    v.step(ms(1502));
    assert_eq!(
        v.mode(),
        Mode::Hold,
        "hold within one plant step after the loss time"
    );
    let mut saw = false;
    while let Some(e) = v.poll_event() {
        saw |= e
            == VehicleEvent::ModeChanged {
                from: Mode::External,
                to: Mode::Hold,
                reason: ModeChangeReason::SetpointTimeout,
            };
    }
    assert!(saw);
    v.step(ms(2600));
    let (_, hb) = drain(&mut v, ms(2600));
    assert_eq!(
        hb,
        Some((4 << 16) | (3 << 24)),
        "the next HEARTBEAT shows AUTO.LOITER"
    );
}

#[test]
fn arduplane_guided_setpoints_and_timeout() {
    let mut v = vehicle(Flavour::ArduPlane);
    v.handle_message(ms(100), &GCS, &setpoint(0.5, 0.0, 0.0, 1.0));
    let mut ignored = false;
    while let Some(e) = v.poll_event() {
        ignored |= matches!(e, VehicleEvent::Ignored { reason } if reason.contains("outside GUIDED"));
    }
    assert!(ignored, "SET_ATTITUDE_TARGET is ignored outside GUIDED");
    // GUIDED is mode 15 and needs no pre-stream.
    assert_eq!(
        ack_of(&mut v, ms(200), &set_mode(Flavour::ArduPlane, 15.0)),
        MavResult::MAV_RESULT_ACCEPTED
    );
    v.handle_message(ms(300), &GCS, &level());
    v.step(ms(3300));
    assert_eq!(v.mode(), Mode::External);
    v.step(ms(3302));
    assert_eq!(v.mode(), Mode::Hold, "guided timeout (3 s) returns to LOITER");
    v.step(ms(4500));
    let (_, hb) = drain(&mut v, ms(4500));
    assert_eq!(hb, Some(12));
}

#[test]
fn every_command_gets_an_ack_to_its_sender() {
    let mut v = vehicle(Flavour::Px4);
    let nan = [f32::NAN; 7];
    let cases = [
        (
            command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                1,
            ),
            MavResult::MAV_RESULT_ACCEPTED,
        ),
        (
            command(MavCmd::MAV_CMD_NAV_TAKEOFF, nan, 1),
            MavResult::MAV_RESULT_UNSUPPORTED,
        ),
        (
            command(MavCmd::MAV_CMD_DO_SET_MODE, nan, 1),
            MavResult::MAV_RESULT_UNSUPPORTED,
        ),
        // MAVSDK's DO_SET_MODE: param1 = 129 (only bit 0 counts), AUTO.LOITER.
        (
            command(
                MavCmd::MAV_CMD_DO_SET_MODE,
                [129.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0],
                0,
            ),
            MavResult::MAV_RESULT_ACCEPTED,
        ),
        (
            command(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                1,
            ),
            MavResult::MAV_RESULT_ACCEPTED,
        ),
        (
            command(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [9999.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                1,
            ),
            MavResult::MAV_RESULT_DENIED,
        ),
        (
            #[allow(deprecated)]
            command(
                MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                1,
            ),
            MavResult::MAV_RESULT_ACCEPTED,
        ),
        (
            command(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [33.0, 4000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                1,
            ),
            MavResult::MAV_RESULT_ACCEPTED,
        ),
        (
            command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, nan, 1),
            MavResult::MAV_RESULT_DENIED,
        ),
    ];
    for (k, (msg, want)) in cases.iter().enumerate() {
        assert_eq!(ack_of(&mut v, ms(100 + k as u64), msg), *want, "case {k}");
    }
    // Addressed to another vehicle: no ack, and nothing else changes.
    v.handle_message(
        ms(200),
        &GCS,
        &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0; 7], 7),
    );
    assert!(drain(&mut v, ms(200)).0.is_empty());
    assert!(v.armed());
}

#[test]
fn requested_autopilot_version_has_a_per_vehicle_uid() {
    let uid = |sysid| {
        let mut v = Vehicle::new(VehicleConfig::px4(sysid, 1.8, cruise()));
        v.handle_message(
            ms(10),
            &GCS,
            &command(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                0,
            ),
        );
        let mut found = None;
        while let Some(t) = v.poll_transmit(ms(10)) {
            if let MavMessage::AUTOPILOT_VERSION(a) = t.message {
                found = Some(a.uid);
            }
        }
        found.expect("AUTOPILOT_VERSION sent")
    };
    assert_ne!(uid(1), uid(2));
}

/// The SITL applies exactly the force a setpoint made from F encodes (ideal inner loop).
#[test]
fn setpoint_from_force_is_applied_as_that_force() {
    let mut cfg = VehicleConfig::px4(1, 1.8, cruise());
    cfg.start_external = true;
    let mut v = Vehicle::new(cfg);
    v.step(ms(50));
    let s = *v.state();
    let path = FlightPath::from_velocity(&s.vel_neu_mps, &Default::default());
    let f = Vec3::new(120.0, 8.0, 25.0);
    let (sp, clipped) = force_to_setpoint(&f, &path, &v.config().airframe, &v.config().limits);
    assert!(!clipped.any());
    v.handle_message(
        ms(50),
        &GCS,
        &setpoint(sp.roll_rad, sp.pitch_rad, sp.yaw_rad, sp.thrust),
    );
    v.step(ms(51));
    let applied = v.applied_force_n();
    assert!(
        (applied - f).norm() < 1e-3,
        "applied {applied:?}, commanded {f:?}"
    );
}

#[test]
fn a_held_right_bank_turns_right() {
    let mut cfg = VehicleConfig::px4(1, 1.8, cruise());
    cfg.start_external = true;
    let mut v = Vehicle::new(cfg);
    // Heading east (yaw 90°), 30° of right bank.
    for k in 0..40 {
        v.handle_message(
            ms(100 * k),
            &GCS,
            &setpoint(0.5, 0.05, std::f64::consts::FRAC_PI_2, 0.5),
        );
    }
    let vel = v.state().vel_neu_mps;
    // Flying east, a right turn swings the track towards south (−x).
    assert!(vel.x < -5.0, "velocity {vel:?}");
}

#[test]
fn hold_keeps_the_vehicle_flying_on_its_circle() {
    let mut v = vehicle(Flavour::Px4);
    v.step(Duration::from_secs(120));
    let s = v.state();
    let radius = (s.pos_neu_m.x.powi(2) + s.pos_neu_m.y.powi(2)).sqrt();
    assert!((s.pos_neu_m.z - 500.0).abs() < 20.0, "altitude {}", s.pos_neu_m.z);
    assert!(s.vel_neu_mps.norm() > 20.0, "speed {}", s.vel_neu_mps.norm());
    assert!((radius - 200.0).abs() < 60.0, "radius {radius}");
}

#[test]
fn garbage_setpoints_are_ignored_and_never_poison_the_force() {
    let mut cfg = VehicleConfig::px4(1, 1.8, cruise());
    cfg.start_external = true;
    let mut v = Vehicle::new(cfg);
    v.handle_message(ms(10), &GCS, &level());
    let bad_q = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms: 0,
        q: [f32::NAN, 0.0, 0.0, 0.0],
        body_roll_rate: f32::INFINITY,
        body_pitch_rate: 0.0,
        body_yaw_rate: 0.0,
        thrust: f32::NAN,
        target_system: 1,
        target_component: 1,
        type_mask: AttitudeTargetTypemask::empty(),
        thrust_body: [0.0; 3],
    });
    for k in 0..100 {
        v.handle_message(ms(20 + k), &GCS, &bad_q);
    }
    v.step(ms(500));
    assert!(v.applied_force_n().iter().all(|x| x.is_finite()));
    assert!(v.state().is_finite());
}

#[test]
fn streams_cover_what_ground_stations_expect() {
    let mut v = vehicle(Flavour::Px4);
    v.step(Duration::from_secs(2));
    let mut ids = std::collections::BTreeSet::new();
    let mut unix = None;
    while let Some(t) = v.poll_transmit(Duration::from_secs(2)) {
        if let MavMessage::SYSTEM_TIME(s) = &t.message {
            unix = Some(s.time_unix_usec);
        }
        ids.insert(mavlink::Message::message_id(&t.message));
    }
    for id in [0, 1, 2, 24, 30, 31, 32, 33, 74, 242, 245] {
        assert!(ids.contains(&id), "message {id} not streamed: {ids:?}");
    }
    // SYSTEM_TIME follows simulated time from a fixed boot UTC.
    let unix = unix.unwrap();
    assert!((1_767_225_600_000_000..=1_767_225_600_000_000 + 3_000_000).contains(&unix));
}

#[test]
fn params_ping_timesync_and_empty_mission_are_answered() {
    use mavlink::dialects::common::{
        MavMissionType, MISSION_REQUEST_LIST_DATA, PARAM_REQUEST_LIST_DATA, PARAM_SET_DATA, TIMESYNC_DATA,
    };
    let mut v = vehicle(Flavour::Px4);
    let t = ms(10);
    v.handle_message(
        t,
        &GCS,
        &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        }),
    );
    v.handle_message(
        t,
        &GCS,
        &MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 2.5,
            target_system: 1,
            target_component: 1,
            param_id: "COM_OF_LOSS_T".into(),
            param_type: mavlink::dialects::common::MavParamType::MAV_PARAM_TYPE_REAL32,
        }),
    );
    v.handle_message(
        t,
        &GCS,
        &MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: 0,
            ts1: 42,
            target_system: 0,
            target_component: 0,
        }),
    );
    v.handle_message(
        t,
        &GCS,
        &MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: MavMissionType::MAV_MISSION_TYPE_MISSION,
        }),
    );
    let (mut values, mut timesync, mut count) = (Vec::new(), None, None);
    while let Some(tx) = v.poll_transmit(t) {
        match tx.message {
            MavMessage::PARAM_VALUE(p) => {
                values.push((p.param_id.to_str().unwrap().to_string(), p.param_value))
            }
            MavMessage::TIMESYNC(s) => timesync = Some((s.tc1, s.ts1)),
            MavMessage::MISSION_COUNT(c) => count = Some((c.count, c.target_system)),
            _ => {}
        }
    }
    let listed = skein_sitl::vehicle::protocols::PARAMS.len();
    assert_eq!(
        values.len(),
        listed + 1,
        "{listed} listed plus the PARAM_SET echo: {values:?}"
    );
    // PX4's INT32 parameters carry the integer's bits in the float.
    let obl = values.iter().find(|(n, _)| n == "COM_OBL_RC_ACT").unwrap().1;
    assert_eq!(i32::from_le_bytes(obl.to_le_bytes()), 5);
    assert_eq!(values.last().unwrap(), &("COM_OF_LOSS_T".to_string(), 2.5));
    assert_eq!(v.config().offboard_loss, Duration::from_secs_f64(2.5));
    assert_eq!(timesync, Some((10_000_000, 42)));
    assert_eq!(count, Some((0, 245)));
}

#[test]
fn noise_is_on_the_reports_and_faults_act_on_the_plant() {
    use skein_sitl::aircraft::SensorNoise;
    use skein_sitl::profile::VectorProfile;
    use skein_sitl::vehicle::VehicleProfiles;
    let mut v = vehicle(Flavour::Px4);
    v.set_noise(SensorNoise::new(5.0, 0.0, 1, 0));
    let mut clean = vehicle(Flavour::Px4);
    v.step(ms(100));
    clean.step(ms(100));
    assert_eq!(v.state(), clean.state(), "noise never touches the true state");
    let local = |v: &mut Vehicle| loop {
        let t = v.poll_transmit(ms(100)).unwrap();
        if let MavMessage::LOCAL_POSITION_NED(p) = t.message {
            return p.x;
        }
    };
    assert_ne!(
        local(&mut v),
        local(&mut clean),
        "reported position carries the noise"
    );

    // A constant 40 N push north: the faulted plant drifts north of the clean one.
    let push = |texts: [&str; 3]| {
        VectorProfile::parse(&texts.map(String::from))
            .unwrap()
            .bind_vehicle(1)
    };
    let mut pushed = vehicle(Flavour::Px4);
    pushed.set_profiles(VehicleProfiles {
        epoch_s: 0.0,
        effectiveness: push(["1", "1", "1"]),
        disturbance_n: push(["40", "0", "0"]),
        gust_neu_mps: push(["0", "0", "0"]),
    });
    let mut plain = vehicle(Flavour::Px4);
    pushed.step(ms(2000));
    plain.step(ms(2000));
    assert!(pushed.state().pos_neu_m.x > plain.state().pos_neu_m.x + 10.0);
}

/// A pilot (or any GCS) switching out of OFFBOARD is obeyed at once, and the stream of
/// setpoints that keeps coming does not pull the vehicle back.
#[test]
fn pilot_mode_change_leaves_offboard_and_stays_out() {
    let mut cfg = VehicleConfig::px4(1, 1.8, cruise());
    cfg.start_external = true;
    let mut v = Vehicle::new(cfg);
    v.handle_message(ms(100), &GCS, &level());
    let rtl = command(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 4.0, 5.0, 0.0, 0.0, 0.0, 0.0],
        1,
    );
    assert_eq!(ack_of(&mut v, ms(200), &rtl), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(v.mode(), Mode::Rtl);
    for k in 0..30 {
        v.handle_message(ms(300 + 100 * k), &GCS, &level());
    }
    assert_eq!(v.mode(), Mode::Rtl, "setpoints alone never re-enter OFFBOARD");
    v.step(ms(4000));
    let (_, hb) = drain(&mut v, ms(4000));
    assert_eq!(hb, Some((4 << 16) | (5 << 24)), "HEARTBEAT shows AUTO.RTL");
}

/// Everything the vehicle sends from `from` to `to`, stepping it every millisecond:
/// (when, sequence, message).
fn sent_between(v: &mut Vehicle, from: u64, to: u64) -> Vec<(Duration, u8, MavMessage)> {
    let mut out = Vec::new();
    for t in from..to {
        v.step(ms(t));
        while let Some(x) = v.poll_transmit(ms(t)) {
            out.push((ms(t), x.header.sequence, x.message));
        }
    }
    out
}

/// An in-flight reboot: silent and deaf for its gap, then a new boot — `time_boot_ms`
/// and the sequence from zero, the default stream rates, in hold and armed — while UTC
/// runs on and the airframe keeps flying.
#[test]
fn a_reboot_is_silent_for_its_gap_then_boots_afresh_in_hold() {
    let mut v = vehicle(Flavour::Px4);
    v.handle_message(ms(0), &GCS, &level());
    v.handle_message(ms(10), &GCS, &set_mode(Flavour::Px4, 6.0));
    assert_eq!(v.mode(), Mode::External);
    // A faster LOCAL_POSITION_NED, which the reboot must forget.
    let faster = command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [32.0, 5_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        1,
    );
    v.handle_message(ms(20), &GCS, &faster);
    for t in (0..3_000).step_by(20) {
        v.handle_message(ms(t), &GCS, &level());
    }
    let before = sent_between(&mut v, 0, 3_000);
    let utc_before = before.iter().rev().find_map(|(_, _, m)| match m {
        MavMessage::SYSTEM_TIME(s) => Some(s.time_unix_usec),
        _ => None,
    });
    v.reboot(ms(3_000), ms(2_000));
    assert!(v.rebooting());
    // Deaf: a mode command in the gap does nothing.
    v.handle_message(ms(3_500), &GCS, &set_mode(Flavour::Px4, 6.0));
    assert!(
        sent_between(&mut v, 3_000, 5_000).is_empty(),
        "silent while rebooting"
    );
    assert_eq!(v.mode(), Mode::Hold);
    assert!(
        v.state().pos_neu_m.y > 150.0,
        "flew on: {:?}",
        v.state().pos_neu_m
    );
    let after = sent_between(&mut v, 5_000, 7_000);
    assert!(!v.rebooting() && v.armed());
    assert_eq!(after[0].1, 0, "the sequence restarts");
    let local: Vec<u32> = after
        .iter()
        .filter_map(|(_, _, m)| match m {
            MavMessage::LOCAL_POSITION_NED(l) => Some(l.time_boot_ms),
            _ => None,
        })
        .collect();
    assert!(local[0] < 50, "time_boot_ms from zero: {}", local[0]);
    // The default rate again (the scenario's 50 Hz), not the 200 Hz asked before.
    assert!(
        (95..=105).contains(&local.len()),
        "{} samples in 2 s",
        local.len()
    );
    let hb = after.iter().find_map(|(_, _, m)| match m {
        MavMessage::HEARTBEAT(h) => Some(h.custom_mode),
        _ => None,
    });
    assert_eq!(hb.and_then(|c| Flavour::Px4.mode_of(c)), Some(Mode::Hold));
    let utc_after = after.iter().find_map(|(_, _, m)| match m {
        MavMessage::SYSTEM_TIME(s) => Some((s.time_unix_usec, s.time_boot_ms)),
        _ => None,
    });
    let (utc_after, boot_ms) = utc_after.unwrap();
    assert!(
        utc_after > utc_before.unwrap() + 2_000_000,
        "UTC ran on through the reboot"
    );
    assert!(boot_ms < 1_100);
    assert!(matches!(
        std::iter::from_fn(|| v.poll_event()).last(),
        Some(VehicleEvent::ModeChanged {
            reason: ModeChangeReason::Reboot,
            ..
        })
    ));
}

/// As ArduPlane 4.5 does: a SET_ATTITUDE_TARGET whose attitude is not ignored forces the
/// yaw too, which it flies as the rudder command (centidegrees, ±4500 = full); Skein's
/// ArduPlane mask leaves the rudder to the autopilot. Held against a level, coordinated
/// setpoint, full rudder skids the aircraft sideways and bleeds its speed.
#[test]
fn arduplane_flies_a_forced_yaw_as_its_rudder() {
    use skein_protocol::setpoint::{encode, AttitudeSetpoint};
    let fly = |flavour_of_mask: Flavour| {
        let mut v = vehicle(Flavour::ArduPlane);
        assert_eq!(
            ack_of(&mut v, ms(100), &set_mode(Flavour::ArduPlane, 15.0)),
            MavResult::MAV_RESULT_ACCEPTED
        );
        // Heading east (90°), the course it flies; pitch and throttle near a level trim.
        let sp = AttitudeSetpoint {
            roll_rad: 0.0,
            pitch_rad: 0.02,
            yaw_rad: std::f64::consts::FRAC_PI_2,
            thrust: 0.2,
        };
        let wire = MavMessage::SET_ATTITUDE_TARGET(encode(&sp, flavour_of_mask, 1, 1, 0));
        let mut rudder = Vec::new();
        for k in 0..100 {
            v.handle_message(ms(200 + 20 * k), &GCS, &wire);
            v.step(ms(220 + 20 * k));
            rudder.push(v.forced_rudder());
        }
        (rudder, *v.state())
    };
    let (rudder, own) = fly(Flavour::ArduPlane);
    assert!(
        rudder.iter().all(|&r| r == 0.0),
        "Skein's ArduPlane mask never moves the rudder"
    );
    let (rudder, skid) = fly(Flavour::Px4);
    assert!(
        rudder.iter().all(|&r| r == 1.0),
        "a 90° yaw is full right rudder: {rudder:?}"
    );
    // Two seconds of full rudder: pushed to the right of the track (east-bound, right is
    // south), and slower.
    let south = own.pos_neu_m.x - skid.pos_neu_m.x;
    assert!(south > 1.0, "skidded {south} m right");
    assert!(
        skid.vel_neu_mps.norm() < own.vel_neu_mps.norm() - 0.1,
        "{skid:?} vs {own:?}"
    );
}
