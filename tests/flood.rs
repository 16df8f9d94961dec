//! A flood on one vehicle's link while `skein run` flies the paper mission (issue "Trust
//! and faults", section 4): 50 000 frames a second for 10 s towards the bridge's port for
//! vehicle 2, a third each of junk, well-formed frames from unknown systems, and
//! well-formed frames that claim vehicle 2's sysid from a second source.
//!
//! It must hold: every vehicle stays engaged; at least 99 % of setpoints reach their SITL
//! vehicle before its next sample (the SITL's own measure, `latency.csv`), over the
//! seconds the flood covers; the process's resident memory stays within 10 % of the same
//! flight's without the flood (a live run's records grow its memory anyway, about
//! 0.3 MB/s here, so a before-and-after comparison would measure those); and the bridge
//! says what it refuses at most once a second.
//!
//! This is wall-clock work (a flood is a rate), so it runs at real time with generous
//! margins, one flight per test binary.

mod common;

use std::io::Read;
use std::net::{SocketAddr, UdpSocket};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA,
};
use mavlink::MavHeader;
use skein_protocol::codec::encode;

const FLOODED: usize = 2;
const RATE_PER_S: u64 = 50_000;
const FLOOD_FROM: Duration = Duration::from_secs(3);
const FLOOD_FOR: Duration = Duration::from_secs(10);

/// The frames the flood cycles through: (from the second source, bytes).
fn flood_frames() -> Vec<(bool, Vec<u8>)> {
    let mut frames = Vec::new();
    let heartbeat = |custom_mode| {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode,
            mavtype: MavType::MAV_TYPE_FIXED_WING,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    };
    let position = |t: u32| {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: t,
            x: 500.0,
            y: -500.0,
            z: -20.0,
            vx: 0.0,
            vy: 30.0,
            vz: 0.0,
        })
    };
    for k in 0..64u32 {
        // Junk: a MAVLink 2 magic and a length, then noise (no valid CRC).
        let mut junk = vec![0xFD, 40];
        junk.extend((0..48).map(|j| (k.wrapping_mul(31).wrapping_add(j * 7) % 251) as u8));
        frames.push((false, junk));
        // A well-formed frame from a system the scenario does not have.
        let unknown = MavHeader {
            system_id: 100 + k % 100,
            component_id: 1,
            sequence: k as u8,
        };
        frames.push((false, encode(unknown, &heartbeat(0))));
        // Vehicle 2's sysid from a second source: a plausible hold mode (PX4 AUTO.LOITER
        // is main mode 4, sub mode 3) and positions far from the truth.
        let claim = MavHeader {
            system_id: FLOODED as u32,
            component_id: 1,
            sequence: k as u8,
        };
        let message = if k % 2 == 0 {
            heartbeat((4 << 16) | (3 << 24))
        } else {
            position(1_000_000 + k)
        };
        frames.push((true, encode(claim, &message)));
    }
    frames
}

/// Floods `to` at [`RATE_PER_S`] for [`FLOOD_FOR`] from two sockets; returns the frames sent.
fn flood(to: SocketAddr) -> u64 {
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    let impostor = UdpSocket::bind("127.0.0.1:0").unwrap();
    let frames = flood_frames();
    let start = Instant::now();
    let mut sent = 0u64;
    while start.elapsed() < FLOOD_FOR {
        let due = (start.elapsed().as_secs_f64() * RATE_PER_S as f64) as u64;
        while sent < due {
            let (second_source, bytes) = &frames[(sent % frames.len() as u64) as usize];
            let socket = if *second_source { &impostor } else { &stranger };
            let _ = socket.send_to(bytes, to);
            sent += 1;
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    sent
}

/// One `skein run` of the paper mission, 14 s long, with or without the flood on vehicle 2's
/// link.
struct Flight {
    code: Option<i32>,
    stdout: String,
    stderr: String,
    out: std::path::PathBuf,
    /// Peak resident memory while the flood runs (or would run), KiB.
    peak_in_flood_kib: u64,
    sent: u64,
    _dir: tempfile::TempDir,
}

fn fly(flooded: bool) -> Flight {
    let dir = tempfile::tempdir().unwrap();
    let mut t = common::config_table("paper-backstepping");
    common::use_free_ports(&mut t, false);
    common::table(&mut t, &["scenario"]).insert("duration_s".into(), 14.0.into());
    let bridge: SocketAddr = common::vehicles(&mut t)[FLOODED - 1]["connection"]
        .as_str()
        .unwrap()
        .trim_start_matches("udpin:")
        .parse()
        .unwrap();
    let path = dir.path().join("flood.toml");
    std::fs::write(&path, toml::to_string(&t).unwrap()).unwrap();
    let out = dir.path().join("out");
    let mut child = Command::new(env!("CARGO_BIN_EXE_skein"))
        .arg("-q")
        .arg("run")
        .arg(&path)
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let spawned = Instant::now();
    let pid = child.id();
    let mut stdout = child.stdout.take().unwrap();
    let mut stderr = child.stderr.take().unwrap();
    let out_thread = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stdout.read_to_string(&mut s);
        s
    });
    let err_thread = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stderr.read_to_string(&mut s);
        s
    });
    let flooder = std::thread::spawn(move || {
        std::thread::sleep(FLOOD_FROM);
        if flooded {
            flood(bridge)
        } else {
            0
        }
    });
    let mut peak = 0u64;
    let status = common::wait_within(
        &mut child,
        Duration::from_secs(60),
        Duration::from_millis(20),
        || {
            let t = spawned.elapsed();
            if t >= FLOOD_FROM && t < FLOOD_FROM + FLOOD_FOR {
                peak = peak.max(common::rss_kib(pid).unwrap_or(0));
            }
            true
        },
    );
    Flight {
        code: status.and_then(|s| s.code()),
        sent: flooder.join().unwrap(),
        stdout: out_thread.join().unwrap(),
        stderr: err_thread.join().unwrap(),
        out,
        peak_in_flood_kib: peak,
        _dir: dir,
    }
}

#[test]
fn a_flood_on_one_link_changes_nothing_for_the_fleet() {
    // The same flight without the flood first: a live run's memory grows with its
    // records (the trace and the report's series), so "flat" is against this one.
    let calm = fly(false);
    assert_eq!(calm.code, Some(0), "{}\n{}", calm.stdout, calm.stderr);
    let Flight {
        code,
        stdout,
        stderr,
        out,
        peak_in_flood_kib: during,
        sent,
        _dir,
    } = fly(true);
    let base = calm.peak_in_flood_kib;
    let log = format!("{stdout}\n{stderr}");
    assert_eq!(code, Some(0), "{log}");
    assert!(
        sent >= RATE_PER_S * 10 * 9 / 10,
        "the flood sent {sent} frames\n{log}"
    );

    // Every vehicle engaged and stayed so.
    assert!(stdout.contains("every commanded vehicle engaged (4/4)"), "{log}");
    let events = std::fs::read_to_string(out.join("events.csv")).unwrap();
    for bad in ["Released", "LinkLost", "OwnTelemetryStale", "EngageFailed"] {
        assert!(!events.contains(bad), "{bad} during the flood\n{events}");
    }
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let link = &m["link"];
    let counted =
        ["frames_rejected", "unknown_systems", "duplicate_sysids"].map(|k| link[k].as_u64().unwrap());
    assert!(
        counted.iter().all(|&c| c >= sent / 3 - 1),
        "each third of the flood refused and counted: {counted:?} of {sent}\n{log}"
    );
    // Converging as without the flood: the paper's μ1 falls from about 70 m to about 3 m
    // in these 14 s.
    let (mu1_0, mu1) = (
        m["mu1_initial_m"].as_f64().unwrap(),
        m["mu1_final_m"].as_f64().unwrap(),
    );
    assert!(mu1 < 0.1 * mu1_0, "μ1 {mu1_0} m → {mu1} m\n{log}");

    // On time, over the seconds the flood covered whole (the probe starts a little after
    // the process: the margins are a second at each end).
    let latency = std::fs::read_to_string(out.join("latency.csv")).unwrap();
    let first = FLOOD_FROM.as_secs() as usize + 1;
    let last = (FLOOD_FROM + FLOOD_FOR).as_secs() as usize - 2;
    let (samples, on_time) = latency
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<u64> = l.split(',').take(3).map(|x| x.parse().unwrap()).collect();
            (first..=last).contains(&(f[0] as usize)).then_some((f[1], f[2]))
        })
        .fold((0, 0), |(a, b), (s, o)| (a + s, b + o));
    let share = on_time as f64 / samples.max(1) as f64;
    assert!(
        samples > 4 * 50 * 6,
        "{samples} samples in seconds {first}..={last}\n{latency}"
    );
    assert!(
        share >= 0.99,
        "on time {:.3} % under the flood\n{latency}\n{log}",
        share * 100.0
    );

    // Memory flat: within 10 % of the calm flight's over the same seconds.
    assert!(base > 0 && during > 0, "memory sampled");
    assert!(
        during as f64 <= base as f64 * 1.10,
        "resident memory up to {base} KiB without the flood, {during} KiB with it\n{log}"
    );

    // Told, but at most once a second: the flood lasts 10 s.
    let noise_lines = stderr.lines().filter(|l| l.contains("ingress noise")).count();
    let warnings = stderr.lines().filter(|l| l.contains("WARN")).count();
    assert!(
        (5..=13).contains(&noise_lines),
        "{noise_lines} noise lines\n{stderr}"
    );
    assert!(warnings <= noise_lines + 4, "{warnings} warnings\n{stderr}");
    eprintln!(
        "flood: {sent} frames; on time {:.3} % of {samples}; peak RSS {base} KiB calm, {during} KiB flooded; {noise_lines} noise lines",
        share * 100.0
    );
}
