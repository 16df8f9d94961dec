//! MAVLink 2 signing in the SITL vehicle, as PX4 does it (issue #16 §2), with simulated
//! time and no sockets: frames are encoded, signed (or not), and fed as bytes.

use std::time::Duration;

use mavlink::dialects::common::{
    MavCmd, MavMessage, MavResult, COMMAND_LONG_DATA, RADIO_STATUS_DATA, SETUP_SIGNING_DATA,
};
use mavlink::MavHeader;
use skein_protocol::codec::{decode_datagram_raw, encode, DecodeStats};
use skein_protocol::signing::{timestamp_from_unix_us, SecretKey, Signer, Verdict, Verifier};
use skein_sitl::aircraft::{PointMassState, Vec3};
use skein_sitl::vehicle::{Vehicle, VehicleConfig, VehicleEvent};

const GCS: MavHeader = MavHeader {
    system_id: 245,
    component_id: 190,
    sequence: 0,
};
/// The vehicle's signing clock at boot (any date after 2015 will do).
const BOOT_UNIX_US: u64 = 1_767_225_600_000_000;

fn key() -> SecretKey {
    SecretKey::from_bytes([0x5a; 32])
}

fn vehicle(provisioned: bool) -> Vehicle {
    let mut v = Vehicle::new(VehicleConfig::px4(
        1,
        1.8,
        PointMassState::new(Vec3::new(0.0, 0.0, 500.0), Vec3::new(0.0, 30.0, 0.0)),
    ));
    v.enable_signing(provisioned.then(key), BOOT_UNIX_US);
    v
}

/// The ground station's signing time at vehicle time `now` (its clock agrees).
fn gcs_time(now: Duration) -> u64 {
    timestamp_from_unix_us(BOOT_UNIX_US + now.as_micros() as u64)
}

fn command(cmd: MavCmd, param1: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: cmd,
        param1,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

/// Feeds `bytes` (one frame) to the vehicle at `now`; returns the results of the
/// COMMAND_ACKs it answers with.
fn feed(v: &mut Vehicle, now: Duration, bytes: &[u8]) -> Vec<MavResult> {
    for (h, m, raw) in decode_datagram_raw(bytes, &mut DecodeStats::default()) {
        v.handle_frame(now, &h, &m, raw.as_bytes());
    }
    let mut acks = Vec::new();
    while let Some(t) = v.poll_transmit(now) {
        if let MavMessage::COMMAND_ACK(a) = t.message {
            acks.push(a.result);
        }
    }
    acks
}

fn ignored(v: &mut Vehicle) -> usize {
    std::iter::from_fn(|| v.poll_event())
        .filter(|e| matches!(e, VehicleEvent::Ignored { .. }))
        .count()
}

#[test]
fn a_keyed_vehicle_obeys_signed_commands_and_ignores_unsigned_ones() {
    let mut v = vehicle(true);
    let mut gcs = Signer::new(key(), 0, 0);
    let t = Duration::from_secs(1);
    let arm = encode(GCS, &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0));
    assert!(feed(&mut v, t, &arm).is_empty(), "unsigned: no answer at all");
    assert_eq!(ignored(&mut v), 1);
    let signed = gcs.sign(&arm, gcs_time(t)).unwrap();
    assert_eq!(feed(&mut v, t, &signed), vec![MavResult::MAV_RESULT_ACCEPTED]);
    // The same signed frame again is a replay; a flipped payload bit is a bad signature.
    assert!(feed(&mut v, t, &signed).is_empty());
    // Tampered: a payload bit flipped (param1's sign: a disarm), the CRC made good again
    // as an attacker would; only the signature shows it.
    let mut tampered = gcs.sign(&arm, gcs_time(t)).unwrap();
    tampered[13] ^= 0x80;
    let len = usize::from(tampered[1]);
    let id = u32::from_le_bytes([tampered[7], tampered[8], tampered[9], 0]);
    let crc = mavlink::calculate_crc(
        &tampered[1..10 + len],
        <MavMessage as mavlink::Message>::extra_crc(id),
    );
    tampered[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
    assert!(feed(&mut v, t, &tampered).is_empty());
    assert!(v.armed(), "not disarmed by the tampered frame");
    let mut wrong = Signer::new(SecretKey::from_bytes([1; 32]), 0, 0);
    assert!(feed(&mut v, t, &wrong.sign(&arm, gcs_time(t)).unwrap()).is_empty());
    let c = v.signing().unwrap().rejected();
    assert_eq!((c.unsigned, c.replay, c.bad_signature), (1, 1, 2), "{c:?}");
    // RADIO_STATUS comes unsigned from radios: PX4 lets it through.
    let radio = encode(GCS, &MavMessage::RADIO_STATUS(RADIO_STATUS_DATA::default()));
    feed(&mut v, t, &radio);
    assert_eq!(
        ignored(&mut v),
        3,
        "the replay, the tampered, the wrong key; not the radio"
    );
}

#[test]
fn what_a_keyed_vehicle_sends_is_signed_with_its_key() {
    let mut v = vehicle(true);
    let mut gcs = Verifier::new(key(), &[]);
    let now = Duration::from_secs(2);
    v.step(now);
    let mut n = 0;
    while let Some(t) = v.poll_transmit(now) {
        let frame = v.seal(encode(t.header, &t.message));
        assert_eq!(
            gcs.check(&frame, gcs_time(now)),
            Verdict::Signed,
            "{:?}",
            t.message
        );
        n += 1;
    }
    assert!(n > 3, "telemetry went out");
    // Unkeyed, nothing is signed.
    let mut plain = vehicle(false);
    plain.step(now);
    let t = plain.poll_transmit(now).unwrap();
    let frame = plain.seal(encode(t.header, &t.message));
    assert_eq!(frame[2] & 1, 0);
}

fn setup(key: [u8; 32]) -> MavMessage {
    MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
        target_system: 1,
        target_component: 1,
        secret_key: key,
        initial_timestamp: 0,
    })
}

#[test]
fn setup_signing_is_taken_unsigned_only_without_a_key_and_never_while_armed() {
    let t = Duration::from_secs(1);
    let disarm = encode(GCS, &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0));
    // Armed (the SITL's vehicles start in flight): refused.
    let mut v = vehicle(false);
    feed(&mut v, t, &encode(GCS, &setup([0x5a; 32])));
    assert!(!v.signing().unwrap().has_key());
    assert_eq!(v.signing().unwrap().setups_refused, 1);
    // Disarmed and unkeyed: taken unsigned, and from then on unsigned commands are not.
    assert_eq!(feed(&mut v, t, &disarm), vec![MavResult::MAV_RESULT_ACCEPTED]);
    feed(&mut v, t, &encode(GCS, &setup([0x5a; 32])));
    assert!(v.signing().unwrap().has_key());
    let arm = encode(GCS, &command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0));
    assert!(feed(&mut v, t, &arm).is_empty());
    // Keyed: an unsigned SETUP_SIGNING cannot change the key…
    feed(&mut v, t, &encode(GCS, &setup([0x11; 32])));
    let mut gcs = Signer::new(key(), 0, 0);
    assert_eq!(
        feed(&mut v, t, &gcs.sign(&arm, gcs_time(t)).unwrap()),
        vec![MavResult::MAV_RESULT_ACCEPTED],
        "still the first key"
    );
    // …and once armed, neither can a signed one.
    let rekey = gcs.sign(&encode(GCS, &setup([0x11; 32])), gcs_time(t)).unwrap();
    feed(&mut v, t, &rekey);
    assert_eq!(v.signing().unwrap().setups_refused, 2);
    let next = gcs.sign(&disarm, gcs_time(t)).unwrap();
    assert_eq!(
        feed(&mut v, t, &next),
        vec![MavResult::MAV_RESULT_ACCEPTED],
        "the key held"
    );
}
