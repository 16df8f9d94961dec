//! Restarts (issue "Trust and faults", section 4): the bridge SIGKILLed mid-flight and
//! started again, against `skein sitl` at real time.
//!
//! A ground station of the test's own listens on the SITL's shared GCS link, asks every
//! vehicle for HEARTBEAT at 20 Hz (as a GCS may), and times each mode change from there:
//! the autopilot's side of the story, not the bridge's.
//!
//! - Every vehicle falls to its hold within `COM_OF_LOSS_T` + 0.5 s of the kill.
//! - The killed bridge's `flight.tlog` reads to its end in pymavlink, and its last frame is
//!   within 100 ms of the kill (`tlog::FLUSH_EVERY` is 50 ms).
//! - A bridge started again rediscovers every vehicle, has it back in OFFBOARD within 2 s
//!   of discovering it, and re-converges.

mod common;

use std::collections::HashMap;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use mavlink::dialects::common::MavMessage;
use mavlink::MavHeader;
use skein_protocol::codec::{decode_datagram, encode, DecodeStats};
use skein_protocol::command::{set_message_interval, Interval};
use skein_protocol::mode::{Flavour, Mode};

/// Every HEARTBEAT the ground station heard: (when, sysid, mode).
type Heard = Arc<Mutex<Vec<(Instant, u8, Option<Mode>)>>>;

/// A ground station on `socket` for the SITL's shared link: it asks each of `sysids` for
/// HEARTBEAT at 20 Hz (again every second, the way a GCS re-requests after a reboot) and
/// records every HEARTBEAT, until `stop`.
fn ground_station(
    socket: UdpSocket,
    sysids: Vec<u8>,
    stop: Arc<AtomicBool>,
) -> (Heard, std::thread::JoinHandle<()>) {
    let heard: Heard = Arc::default();
    let log = heard.clone();
    socket.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
    let handle = std::thread::spawn(move || {
        let mut buf = [0u8; 65_536];
        let mut asked_at: Option<Instant> = None;
        let mut sitl = None;
        let gcs = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        while !stop.load(Ordering::Relaxed) {
            if let Ok((n, from)) = socket.recv_from(&mut buf) {
                sitl = Some(from);
                let at = Instant::now();
                for (h, m) in decode_datagram(&buf[..n], &mut DecodeStats::default()) {
                    if let MavMessage::HEARTBEAT(hb) = m {
                        let mode = Flavour::Px4.mode_of(hb.custom_mode);
                        log.lock().unwrap().push((at, h.system_id as u8, mode));
                    }
                }
            }
            if let Some(to) = sitl {
                if asked_at.is_none_or(|t| t.elapsed() > Duration::from_secs(1)) {
                    asked_at = Some(Instant::now());
                    for &s in &sysids {
                        let ask = set_message_interval((s, 1), 0, Interval::Micros(50_000));
                        let _ = socket.send_to(&encode(gcs, &MavMessage::COMMAND_LONG(ask)), to);
                    }
                }
            }
        }
    });
    (heard, handle)
}

fn skein(args: &[&str], file: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_skein"));
    c.arg("-q").args(args).arg(file);
    c
}

/// The paper scenario on free ports, with the SITL's GCS link to `gcs_port`, mission time
/// from the vehicles' boot (so that a second bridge flies the same mission on), and
/// `duration_s` long.
fn scenario(dir: &Path, gcs_port: u16, duration_s: f64) -> PathBuf {
    let mut t = common::config_table("paper-backstepping");
    common::use_free_ports(&mut t, false);
    common::table(&mut t, &["sitl"]).insert("gcs".into(), format!("udpout:127.0.0.1:{gcs_port}").into());
    common::table(&mut t, &["bridge"]).insert("epoch".into(), "boot".into());
    common::table(&mut t, &["scenario"]).insert("duration_s".into(), duration_s.into());
    let path = dir.join("restart.toml");
    std::fs::write(&path, toml::to_string(&t).unwrap()).unwrap();
    path
}

/// `events.csv` of a finished flight: (bridge s, slot, event text).
fn events(out: &Path) -> Vec<(f64, usize, String)> {
    let text = std::fs::read_to_string(out.join("events.csv")).expect("events.csv written");
    text.lines()
        .skip(1)
        .map(|l| {
            let mut f = l.splitn(4, ',');
            let t = f.next().unwrap().parse().unwrap();
            let slot = f.next().unwrap().parse().unwrap();
            let _sysid = f.next();
            (t, slot, f.next().unwrap().trim_matches('"').to_string())
        })
        .collect()
}

#[test]
fn a_bridge_killed_mid_flight_leaves_every_vehicle_holding_and_a_new_one_takes_them_back() {
    let dir = tempfile::tempdir().unwrap();
    let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
    let file = scenario(dir.path(), gcs.local_addr().unwrap().port(), 30.0);
    let s = skein::scenario::load(&file).unwrap();
    let loss = Duration::from_secs_f64(s.sitl.offboard_loss_s);
    let stop = Arc::new(AtomicBool::new(false));
    let (heard, station) = ground_station(gcs, (1..=4).collect(), stop.clone());
    let mut sitl = skein(&["sitl"], &file)
        .args(["--duration", "120"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let first_out = dir.path().join("first");
    let mut first = skein(&["fly"], &file)
        .arg("--out")
        .arg(&first_out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(8));
    let killed_unix_us = SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_micros() as u64;
    let killed = Instant::now();
    first.kill().unwrap(); // SIGKILL
    let _ = first.wait();
    // Long enough for every failsafe to act, then a new bridge.
    std::thread::sleep(loss + Duration::from_secs(1));
    let second_out = dir.path().join("second");
    let mut second = skein(&["fly"], &file);
    second.arg("--out").arg(&second_out);
    let (code, stdout) = common::finish(second, Duration::from_secs(60));
    stop.store(true, Ordering::Relaxed);
    station.join().unwrap();
    let _ = sitl.kill();
    let _ = sitl.wait();

    // The autopilots' side: in OFFBOARD up to the kill, in hold within COM_OF_LOSS_T + 0.5 s.
    let heard = heard.lock().unwrap().clone();
    let mut fell = HashMap::new();
    for sysid in 1..=4u8 {
        let mine: Vec<_> = heard.iter().filter(|h| h.1 == sysid).collect();
        let before = mine
            .iter()
            .rev()
            .find(|h| h.0 < killed)
            .expect("heard before the kill");
        assert_eq!(before.2, Some(Mode::External), "vehicle {sysid} before the kill");
        let held = mine
            .iter()
            .find(|h| h.0 > killed && h.2 == Some(Mode::Hold))
            .unwrap_or_else(|| panic!("vehicle {sysid} never held"));
        let after = held.0 - killed;
        assert!(
            after <= loss + Duration::from_millis(500),
            "vehicle {sysid} held {after:?} after the kill (COM_OF_LOSS_T {loss:?})"
        );
        fell.insert(sysid, after);
    }

    // The killed bridge's tlog, read by pymavlink to its end.
    let python = common::interop_python("pymavlink", "pymavlink");
    let tail = Command::new(&python)
        .arg(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/tlog_tail.py"))
        .arg(first_out.join("flight.tlog"))
        .output()
        .unwrap();
    let tail = String::from_utf8_lossy(&tail.stdout).into_owned();
    let field = |name: &str| -> u64 {
        let at = tail.find(name).unwrap_or_else(|| panic!("{name} in {tail}")) + name.len() + 1;
        tail[at..].split_whitespace().next().unwrap().parse().unwrap()
    };
    assert!(field("messages") > 10_000, "{tail}");
    assert!(
        tail.contains("SET_ATTITUDE_TARGET") && tail.contains("LOCAL_POSITION_NED"),
        "{tail}"
    );
    let lost_ms = (killed_unix_us as f64 - field("last_us") as f64) * 1e-3;
    assert!(
        lost_ms < 100.0,
        "the tlog ends {lost_ms:.1} ms before the kill\n{tail}"
    );

    // The new bridge: every vehicle rediscovered and in OFFBOARD within 2 s, converging.
    assert_eq!(code, Some(0), "{stdout}");
    assert!(
        stdout.contains("every commanded vehicle engaged (4/4)"),
        "{stdout}"
    );
    let ev = events(&second_out);
    let mut took_back = Vec::new();
    for slot in 1..=4 {
        let at = |kind: &str| {
            ev.iter()
                .find(|e| e.1 == slot && e.2.starts_with(kind))
                .map(|e| e.0)
        };
        let found = at("Discovered").expect("rediscovered");
        let obeying = [at("ModeAccepted"), at("Engaged")]
            .into_iter()
            .flatten()
            .fold(f64::INFINITY, f64::min);
        assert!(
            obeying - found <= 2.0,
            "slot {slot}: in OFFBOARD {:.2} s after discovery",
            obeying - found
        );
        took_back.push(obeying - found);
    }
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(second_out.join("metrics.json")).unwrap()).unwrap();
    let (mu1_0, mu1) = (
        m["mu1_initial_m"].as_f64().unwrap(),
        m["mu1_final_m"].as_f64().unwrap(),
    );
    assert!(
        mu1 < 0.25 * mu1_0 && mu1 < 5.0,
        "μ1 {mu1_0} m → {mu1} m\n{stdout}"
    );
    eprintln!(
        "held after {fell:?}; tlog ends {lost_ms:.1} ms before the kill; back in OFFBOARD after {took_back:.2?} s; μ1 {mu1_0:.2} → {mu1:.3} m"
    );
}
