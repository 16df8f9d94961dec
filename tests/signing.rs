//! MAVLink 2 signing in the bridge (issue #16 §2): forged, tampered, replayed, stale and
//! unsigned frames are each refused and counted by reason, an unsigned HEARTBEAT proves
//! only liveness, and the paper mission flies signed under `skein run`.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavState, MavType, COMMAND_LONG_DATA, HEARTBEAT_DATA,
    LOCAL_POSITION_NED_DATA,
};
use mavlink::MavHeader;
use skein::bridge::core::{Core, CoreConfig};
use skein::bridge::service::{self, ServiceOptions, SigningOptions};
use skein_protocol::codec::encode;
use skein_protocol::connection::Connection;
use skein_protocol::signing::{
    timestamp_from_unix_us, SecretKey, Signer, Verdict, Verifier, NEW_STREAM_MAX_AGE,
};

mod common;

const VEHICLE: MavHeader = MavHeader {
    system_id: 1,
    component_id: 1,
    sequence: 0,
};

fn key() -> SecretKey {
    SecretKey::from_bytes([0x42; 32])
}

fn now_ts() -> u64 {
    let us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_micros() as u64;
    timestamp_from_unix_us(us)
}

fn sample(t_ms: u32) -> MavMessage {
    MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
        time_boot_ms: t_ms,
        ..Default::default()
    })
}

fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: (4 << 16) | (3 << 24),
        mavtype: MavType::MAV_TYPE_FIXED_WING,
        autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// `frame` with one bit of its first payload byte flipped (MAVLink 2 trims trailing zero
/// bytes, so it may be the only one) and its CRC made good again, as an attacker who lacks
/// the key but knows MAVLink would.
fn tampered(mut frame: Vec<u8>) -> Vec<u8> {
    frame[10] ^= 0x01;
    let len = usize::from(frame[1]);
    let id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
    let crc = mavlink::calculate_crc(
        &frame[1..10 + len],
        <MavMessage as mavlink::Message>::extra_crc(id),
    );
    frame[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
    frame
}

/// The shipped config `name` on free ports, signing on with [`key`], written to `dir`
/// beside its key file.
fn signed_paper(dir: &Path, name: &str) -> std::path::PathBuf {
    common::write_key_file(dir, "fleet.key", &key().to_hex());
    let (mut t, _) = skein::scenario::load_table(&common::config_path(name), 0).unwrap();
    common::use_free_ports(&mut t, false);
    common::sign_scenario(&mut t, "fleet.key");
    let file = dir.join(format!("{name}-signed.toml"));
    std::fs::write(&file, toml::to_string(&t).unwrap()).unwrap();
    file
}

#[tokio::test]
async fn the_bridge_refuses_each_bad_frame_for_its_reason_and_counts_it() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper-backstepping.toml");
    let s = skein::scenario::load(&path).unwrap();
    let (mut cfg, links) = CoreConfig::for_scenario(&s, None);
    // This vehicle sends only samples; it is placed by its local frame (placement by
    // origin is tested in tests/mission_frame.rs).
    cfg.sessions[0].placement = skein::link::Placement::SharedLocal;
    let port = common::free_udp_port();
    let links: Vec<Connection> = (0..links.len())
        .map(|k| {
            let p = if k == 0 { port } else { 0 };
            Connection::parse(&format!("udpin:127.0.0.1:{p}")).unwrap()
        })
        .collect();
    let options = ServiceOptions {
        duration: Some(Duration::from_millis(1500)),
        status_every: Duration::from_secs(3600),
        signing: Some(SigningOptions {
            keys: vec![Some(key()); links.len()],
            state_files: Vec::new(),
        }),
        ..Default::default()
    };
    let vehicle = tokio::spawn(async move {
        let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let to = format!("127.0.0.1:{port}");
        let mut good = Signer::new(key(), 0, 0);
        let mut forger = Signer::new(SecretKey::from_bytes([0x43; 32]), 0, 0);
        let mut old = Signer::new(key(), 9, 0);
        tokio::time::sleep(Duration::from_millis(200)).await;
        let mut sent = Vec::new();
        // An unsigned HEARTBEAT first: it must not discover the vehicle.
        sock.send_to(&encode(VEHICLE, &heartbeat()), &to).await.unwrap();
        for k in 0..10u32 {
            let t = 100 * (k + 1);
            let ok = good.sign(&encode(VEHICLE, &sample(t)), now_ts()).unwrap();
            sock.send_to(&ok, &to).await.unwrap();
            sent.push(ok.clone());
            // Wrong key, tampered, replayed, unsigned, and a new stream a minute stale.
            let forged = forger.sign(&encode(VEHICLE, &sample(t + 1)), now_ts()).unwrap();
            sock.send_to(&forged, &to).await.unwrap();
            let changed = tampered(good.sign(&encode(VEHICLE, &sample(t + 2)), now_ts()).unwrap());
            sock.send_to(&changed, &to).await.unwrap();
            sock.send_to(&ok, &to).await.unwrap();
            let command = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                ..Default::default()
            });
            sock.send_to(&encode(VEHICLE, &command), &to).await.unwrap();
            let stale = old
                .sign(
                    &encode(VEHICLE, &sample(t + 3)),
                    now_ts() - 2 * NEW_STREAM_MAX_AGE,
                )
                .unwrap();
            sock.send_to(&stale, &to).await.unwrap();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    let report = service::serve(
        Core::new(&s, cfg),
        &links,
        &options,
        std::future::pending(),
        |_, _| {},
    )
    .await
    .unwrap();
    vehicle.await.unwrap();
    let c = report.stats.signing.expect("signing counts");
    assert_eq!(
        (c.bad_signature, c.replay, c.unsigned, c.stale),
        (20, 10, 10, 10),
        "{c:?}"
    );
    // Only the ten good samples reached the session, and the unsigned HEARTBEAT did not
    // discover the vehicle.
    let session = report.core.session(0);
    assert_eq!(session.stats().samples, 10);
    assert!(
        !report
            .events
            .iter()
            .any(|(_, k, e)| *k == 0 && matches!(e, skein::link::Event::Discovered { .. })),
        "an unsigned HEARTBEAT discovered the vehicle"
    );
}

/// The paper mission, SITL and bridge both signing: it passes, no frame is refused, and
/// every frame of the tlog, in and out, is signed.
/// `skein run FILE --speedup 5 --out OUT`, which must pass; its stdout.
fn run_at_5x(file: &Path, out: &Path) -> String {
    let mut c = Command::new(env!("CARGO_BIN_EXE_skein"));
    c.args(["-q", "run"])
        .arg(file)
        .args(["--speedup", "5", "--out"])
        .arg(out);
    let (code, stdout) = common::finish(c, Duration::from_secs(120));
    assert_eq!(code, Some(0), "{stdout}");
    stdout
}

#[test]
fn the_paper_mission_flies_signed_under_skein_run() {
    let dir = tempfile::tempdir().unwrap();
    let file = signed_paper(dir.path(), "paper-fault-tolerant");
    let out = dir.path().join("out");
    let stdout = run_at_5x(&file, &out);
    assert!(stdout.contains("signing: frames refused 0"), "{stdout}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let refused = &m["link"]["signing_refused"];
    for reason in ["unsigned", "bad_signature", "replay", "stale"] {
        assert_eq!(refused[reason], 0, "{reason}: {refused}");
    }
    // Every frame of the tlog (8-byte stamp, then the frame) carries the signed flag.
    let tlog = std::fs::read(out.join("flight.tlog")).unwrap();
    let (mut at, mut frames) = (0, 0);
    while at + 8 < tlog.len() {
        let f = &tlog[at + 8..];
        assert_eq!(f[0], 0xFD, "frame {frames}");
        assert_eq!(f[2] & 1, 1, "frame {frames} is unsigned");
        at += 8 + 10 + usize::from(f[1]) + 2 + 13;
        frames += 1;
    }
    assert!(frames > 10_000, "{frames} frames");
    // And the state file keeps the bridge's timestamps for its next start.
    assert!(dir.path().join("fleet.key.state").exists());
}

/// `skein keys new` makes a private key; `skein keys setup` refuses armed vehicles,
/// provisions disarmed ones over their links with SETUP_SIGNING, confirms each then
/// signs, and finds them signing the next time.
#[test]
fn keys_new_and_setup_provision_an_unkeyed_signing_sitl() {
    let dir = tempfile::tempdir().unwrap();
    let key_file = dir.path().join("fleet.key");
    let skein = |args: &[&str], limit: u64| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_skein"));
        c.arg("-q").args(args);
        common::finish(c, Duration::from_secs(limit))
    };
    let (code, out) = skein(&["keys", "new", key_file.to_str().unwrap()], 10);
    assert_eq!(code, Some(0), "{out}");
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&key_file).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
    }
    let (code, _) = skein(&["keys", "new", key_file.to_str().unwrap()], 10);
    assert_ne!(code, Some(0), "never overwrites a key");

    // Four vehicles with signing on and no key yet.
    let paper = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper-backstepping.toml");
    let (mut t, _) = skein::scenario::load_table(&paper, 0).unwrap();
    common::use_free_ports(&mut t, false);
    let sitl = t["sitl"].as_table_mut().unwrap();
    sitl.insert("signing".into(), true.into());
    sitl.insert("signing_provisioned".into(), false.into());
    let file = dir.path().join("unkeyed.toml");
    std::fs::write(&file, toml::to_string(&t).unwrap()).unwrap();
    let s = skein::scenario::load(&file).unwrap();
    let mut sitl = Command::new(env!("CARGO_BIN_EXE_skein"))
        .args(["-q", "sitl"])
        .arg(&file)
        .args(["--duration", "60"])
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let setup = || {
        skein(
            &[
                "keys",
                "setup",
                file.to_str().unwrap(),
                "--key-file",
                key_file.to_str().unwrap(),
                "--timeout",
                "3",
            ],
            60,
        )
    };
    // In flight (the SITL's vehicles start armed): refused, each by name.
    let (code, out) = setup();
    assert_eq!(code, Some(1), "{out}");
    assert_eq!(out.matches("armed; not provisioned").count(), 4, "{out}");
    // Disarmed on the ground (unsigned: no key yet), then provisioned.
    for v in &s.vehicles {
        let Connection::UdpIn(addr) = v.connection else {
            panic!()
        };
        let socket = std::net::UdpSocket::bind(addr).unwrap();
        socket.set_read_timeout(Some(Duration::from_secs(3))).unwrap();
        let mut buf = [0u8; 2048];
        let (_, from) = socket.recv_from(&mut buf).unwrap();
        let disarm = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 0.0,
            target_system: v.system_id,
            target_component: 1,
            ..Default::default()
        });
        let gcs = MavHeader {
            system_id: 245,
            component_id: 190,
            sequence: 0,
        };
        socket.send_to(&encode(gcs, &disarm), from).unwrap();
    }
    let (code, out) = setup();
    assert_eq!(code, Some(0), "{out}");
    assert_eq!(out.matches("it now signs with the key").count(), 4, "{out}");
    let (code, out) = setup();
    assert_eq!(code, Some(0), "{out}");
    assert_eq!(out.matches("already signs with this key").count(), 4, "{out}");
    let _ = sitl.kill();
    let _ = sitl.wait();
}

/// A signed bridge killed mid-flight (SIGKILL) and restarted at once is not taken for a
/// replay: the signing SITL obeys the new one, which engages every vehicle again.
#[test]
fn a_bridge_killed_and_restarted_at_once_is_obeyed_again() {
    let dir = tempfile::tempdir().unwrap();
    let file = signed_paper(dir.path(), "paper-backstepping");
    let skein = |args: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_skein"));
        c.arg("-q").args(args).arg(&file);
        c
    };
    let mut sitl = skein(&["sitl"])
        .args(["--duration", "60"])
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut first = skein(&["fly"])
        .args(["--duration", "30"])
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(5));
    first.kill().unwrap(); // SIGKILL: no shutdown, no state written at the end
    let _ = first.wait();
    std::thread::sleep(Duration::from_millis(300));
    let mut second = skein(&["fly"]);
    second.args(["--duration", "4"]);
    let (code, stdout) = common::finish(second, Duration::from_secs(60));
    let _ = sitl.kill();
    let _ = sitl.wait();
    assert_eq!(code, Some(0), "{stdout}");
    assert!(
        stdout.contains("every commanded vehicle engaged (4/4)"),
        "{stdout}"
    );
    assert!(stdout.contains("signing: frames refused 0"), "{stdout}");
}

/// What the README says of the key: `skein check` never prints it, and `keys setup`
/// refuses a vehicle on a link that is not UDP, naming it.
#[test]
fn check_never_prints_the_key_and_setup_refuses_stream_links() {
    let dir = tempfile::tempdir().unwrap();
    let file = signed_paper(dir.path(), "paper-backstepping");
    let skein = |args: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_skein"));
        c.arg("-q").args(args);
        common::finish(c, Duration::from_secs(60))
    };
    let (_, stdout) = skein(&["check", file.to_str().unwrap()]);
    assert!(!stdout.contains(&key().to_hex()), "{stdout}");
    // The same fleet on TCP links.
    let (mut t, _) = skein::scenario::load_table(&file, 0).unwrap();
    for v in t["vehicle"].as_array_mut().unwrap().iter_mut() {
        let port = common::free_udp_port();
        let v = v.as_table_mut().unwrap();
        v.insert("connection".into(), format!("tcpin:127.0.0.1:{port}").into());
        v.insert(
            "sitl_connection".into(),
            format!("tcpout:127.0.0.1:{port}").into(),
        );
    }
    let tcp = dir.path().join("tcp.toml");
    std::fs::write(&tcp, toml::to_string(&t).unwrap()).unwrap();
    let (code, stdout) = skein(&["keys", "setup", tcp.to_str().unwrap(), "--timeout", "0.5"]);
    assert_eq!(code, Some(1), "{stdout}");
    assert_eq!(
        stdout.matches("is not UDP; keys setup speaks UDP only").count(),
        4,
        "{stdout}"
    );
    assert!(!stdout.contains(&key().to_hex()), "{stdout}");
}

/// Issue #16 §2, a key per vehicle where vehicles have their own links: each vehicle
/// names its own `key_file`. The paper mission flies under `skein run` with four keys;
/// every frame each vehicle sent is signed with its own key and no other one's; the
/// bridge answers each link with that link's key and keeps a state file beside each.
#[test]
fn each_vehicle_signs_with_its_own_key() {
    let dir = tempfile::tempdir().unwrap();
    let keys: Vec<SecretKey> = (1..=4u8).map(|k| SecretKey::from_bytes([0x50 + k; 32])).collect();
    let (mut t, _) = skein::scenario::load_table(&common::config_path("paper-backstepping"), 0).unwrap();
    common::use_free_ports(&mut t, false);
    common::table(&mut t, &["sitl"]).insert("signing".into(), true.into());
    common::table(&mut t, &["scenario"]).insert("duration_s".into(), 10.0.into());
    for (k, v) in common::vehicles(&mut t).iter_mut().enumerate() {
        let name = format!("v{}.key", k + 1);
        common::write_key_file(dir.path(), &name, &keys[k].to_hex());
        v.as_table_mut().unwrap().insert("key_file".into(), name.into());
    }
    let file = dir.path().join("per-vehicle.toml");
    std::fs::write(&file, toml::to_string(&t).unwrap()).unwrap();
    let out = dir.path().join("out");
    let stdout = run_at_5x(&file, &out);
    assert!(
        stdout.contains("every commanded vehicle engaged (4/4)"),
        "{stdout}"
    );
    assert!(stdout.contains("signing: frames refused 0"), "{stdout}");
    // The tlog: each vehicle's frames verify with its key only; the bridge's to vehicle k
    // (targeted frames) with k's key.
    let tlog = std::fs::read(out.join("flight.tlog")).unwrap();
    let mut verifiers: Vec<Verifier> = keys.iter().map(|k| Verifier::new(k.clone(), &[])).collect();
    let mut at = 0;
    let mut checked = [0u32; 4];
    while at + 8 < tlog.len() {
        let f = &tlog[at + 8..];
        let len = 10 + usize::from(f[1]) + 2 + 13;
        let frame = &f[..len];
        let sysid = frame[5];
        if (1..=4).contains(&sysid) {
            let k = usize::from(sysid - 1);
            for (j, v) in verifiers.iter_mut().enumerate() {
                let verdict = v.check(frame, 0);
                if j == k {
                    assert!(
                        !matches!(
                            verdict,
                            Verdict::Rejected(skein_protocol::signing::Rejection::BadSignature)
                        ),
                        "vehicle {sysid}'s frame fails its own key"
                    );
                } else {
                    assert!(
                        matches!(
                            verdict,
                            Verdict::Rejected(skein_protocol::signing::Rejection::BadSignature)
                        ),
                        "vehicle {sysid}'s frame passes vehicle {}'s key",
                        j + 1
                    );
                }
            }
            checked[k] += 1;
        }
        at += 8 + len;
    }
    assert!(checked.iter().all(|&n| n > 1_000), "{checked:?}");
    for k in 1..=4 {
        assert!(
            dir.path().join(format!("v{k}.key.state")).exists(),
            "v{k}.key.state"
        );
    }
}

/// One link signs with one key: two vehicles sharing a connection with different keys
/// are refused, naming the second one's `key_file`.
#[test]
fn vehicles_sharing_a_link_must_share_its_key() {
    let dir = tempfile::tempdir().unwrap();
    common::write_key_file(dir.path(), "a.key", &SecretKey::from_bytes([1; 32]).to_hex());
    common::write_key_file(dir.path(), "b.key", &SecretKey::from_bytes([2; 32]).to_hex());
    let (mut t, _) = skein::scenario::load_table(&common::config_path("paper-backstepping"), 0).unwrap();
    common::use_free_ports(&mut t, true);
    for (k, v) in common::vehicles(&mut t).iter_mut().enumerate() {
        let name = if k == 2 { "b.key" } else { "a.key" };
        v.as_table_mut().unwrap().insert("key_file".into(), name.into());
    }
    let file = dir.path().join("shared.toml");
    std::fs::write(&file, toml::to_string(&t).unwrap()).unwrap();
    let err = skein::scenario::load(&file).unwrap_err().to_string();
    assert!(err.contains("vehicle[3].key_file"), "{err}");
    assert!(err.contains("one link signs with one key"), "{err}");
}

/// Issue #30 §2: a bridge that signs, against vehicles that do not, no longer waits for
/// ever. At the discovery deadline every vehicle is given up with its reason and the count
/// of refused frames; nothing is left to fly, so the run ends there, fails, and still
/// writes its logs; its summary has no NaN.
#[test]
fn a_signed_bridge_with_unsigned_vehicles_ends_at_the_discovery_deadline_saying_why() {
    let dir = tempfile::tempdir().unwrap();
    common::write_key_file(dir.path(), "fleet.key", &key().to_hex());
    let (mut t, _) = skein::scenario::load_table(&common::config_path("paper-backstepping"), 0).unwrap();
    common::use_free_ports(&mut t, false);
    common::table(&mut t, &["security"]).insert("key_file".into(), "fleet.key".into());
    common::table(&mut t, &["bridge"]).insert("discovery_timeout_s".into(), 6.0.into());
    let file = dir.path().join("unsigned-vehicles.toml");
    std::fs::write(&file, toml::to_string(&t).unwrap()).unwrap();
    let out = dir.path().join("out");
    let mut c = Command::new(env!("CARGO_BIN_EXE_skein"));
    c.args(["-q", "run"])
        .arg(&file)
        .args(["--speedup", "2", "--out"])
        .arg(&out);
    // 6 s of bridge time at ×2 is 3 s; the shutdown bound and the outputs add a few.
    let stdout = common::run_given_up(c, Duration::from_secs(30), 4, "heard but unsigned: ");
    assert!(
        stdout.contains("every commanded vehicle engaged (0/4)"),
        "{stdout}"
    );
    for f in ["metrics.json", "flight.tlog"] {
        assert!(out.join(f).exists(), "{f} written");
    }
}
