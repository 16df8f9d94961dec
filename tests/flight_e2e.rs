//! End to end over real loopback UDP: `skein run` (SITL and bridge in one process) and
//! `skein fly --only` (one bridge process per vehicle against `skein sitl`), run as a user
//! would, judged from the metrics.json they write.
//!
//! The flights share the two cores and their timing, so they run one at a time.

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::Duration;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// `name` with every vehicle on its own free port (or all on one, `shared`), no GCS link,
/// and `edit` applied; written into `dir`.
fn scenario(dir: &Path, name: &str, shared: bool, edit: impl FnOnce(&mut toml::Table)) -> PathBuf {
    let mut t = common::config_table(name);
    common::use_free_ports(&mut t, shared);
    edit(&mut t);
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, toml::to_string(&t).unwrap()).unwrap();
    path
}

fn skein(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_skein"));
    c.arg("-q").args(args);
    c
}

fn metrics(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("metrics.json")).expect("metrics.json written");
    serde_json::from_str(&text).unwrap()
}

fn f(m: &serde_json::Value, key: &str) -> f64 {
    m[key].as_f64().unwrap_or_else(|| panic!("{key} in {m}"))
}

fn max_force(m: &serde_json::Value) -> f64 {
    m["max_abs_force_n"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .fold(0.0, f64::max)
}

fn run(path: &Path, out: &Path, speedup: &str) -> (Option<i32>, String) {
    let c = skein(&[
        "run",
        path.to_str().unwrap(),
        "--speedup",
        speedup,
        "--out",
        out.to_str().unwrap(),
    ]);
    common::finish(c, Duration::from_secs(120))
}

#[test]
fn paper_backstepping_over_mavlink_and_its_tlog() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), "paper-backstepping", false, |_| {});
    let out = dir.path().join("out");
    let (code, stdout) = run(&path, &out, "5");
    assert_eq!(code, Some(0), "{stdout}");
    let m = metrics(&out);
    let settle = f(&m, "mu1_settle_1m_s") + f(&m, "mission_start_s");
    assert!(
        settle < 25.0,
        "μ1 < 1 m only at {settle} s of simulated time\n{stdout}"
    );
    assert!(max_force(&m) <= 300.0);
    assert!(m["expectations"]
        .as_array()
        .unwrap()
        .iter()
        .all(|e| e["passed"] == true));
    for file in ["trace.csv", "mu.png", "forces.svg", "flight.tlog"] {
        assert!(out.join(file).exists(), "{file}");
    }
    // pymavlink reads the tlog: the setpoint stream is in it, addressed to each vehicle.
    let python = common::interop_python("pymavlink", "pymavlink==2.4.50");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/read_tlog.py");
    let o = Command::new(python)
        .arg(&script)
        .arg(out.join("flight.tlog"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(text.contains("ok:"), "{text}");
}

#[test]
fn paper_fault_tolerant_over_mavlink() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), "paper-fault-tolerant", false, |_| {});
    let out = dir.path().join("out");
    let (code, stdout) = run(&path, &out, "5");
    assert_eq!(code, Some(0), "{stdout}");
    let m = metrics(&out);
    assert!(
        f(&m, "mu1_final_m") < 1.0 && f(&m, "mu2_final_m") < 1.0,
        "{stdout}"
    );
    assert!(
        m["mu1_settle_1m_s"].as_f64().is_some_and(|t| t < 40.0),
        "{stdout}"
    );
    assert!(max_force(&m) <= 300.0);
}

#[test]
fn the_small_uav_formation_at_50_hz_with_latency_and_lag() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), "small-uav", false, |_| {});
    let out = dir.path().join("out");
    let (code, stdout) = run(&path, &out, "4");
    assert_eq!(code, Some(0), "{stdout}");
    let m = metrics(&out);
    assert!(
        m["mu1_settle_1m_s"].as_f64().is_some_and(|t| t < 20.0),
        "{stdout}"
    );
    assert!(f(&m, "mu2_final_m") < 0.5, "{stdout}");
    assert!(f(&m, "min_speed_mps") > 10.0, "{stdout}");
    assert!(max_force(&m) <= 30.0);
}

#[test]
fn four_vehicles_share_one_udp_port() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), "small-uav", true, |t| {
        common::table(t, &["scenario"]).insert("duration_s".into(), 20.0.into());
    });
    let out = dir.path().join("out");
    let (code, stdout) = run(&path, &out, "4");
    assert_eq!(code, Some(0), "{stdout}");
    let m = metrics(&out);
    assert!(f(&m, "mu1_final_m") < 1.0, "{stdout}");
    assert!(stdout.contains("duplicate sysids 0"), "{stdout}");
}

#[test]
fn one_bridge_per_vehicle_reaches_the_same_formation() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path(), "small-uav", false, |t| {
        common::table(t, &["bridge"]).insert("epoch".into(), "boot".into());
        common::table(t, &["scenario"]).insert("duration_s".into(), 30.0.into());
    });
    let p = path.to_str().unwrap();
    let mut sitl = skein(&["sitl", p, "--speedup", "4", "--duration", "60"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let bridges: Vec<_> = (1..=4)
        .map(|k| {
            let out = dir.path().join(format!("out{k}"));
            let c = skein(&[
                "fly",
                p,
                "--only",
                &k.to_string(),
                "--speedup",
                "4",
                "--out",
                out.to_str().unwrap(),
            ]);
            (
                out,
                std::thread::spawn(move || common::finish(c, Duration::from_secs(60))),
            )
        })
        .collect();
    let mut finals = Vec::new();
    for (out, h) in bridges {
        let (code, stdout) = h.join().unwrap();
        assert_eq!(code, Some(0), "{stdout}");
        let m = metrics(&out);
        finals.push((f(&m, "mu1_final_m"), f(&m, "mu2_final_m")));
    }
    let _ = sitl.kill();
    let _ = sitl.wait();
    // Each bridge heard the whole fleet (relayed by the others) and saw it in formation.
    for (mu1, mu2) in &finals {
        assert!(*mu1 < 1.0 && *mu2 < 1.0, "{finals:?}");
    }
}

#[test]
fn the_ardupilot_template_flies_over_tcp() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    // The shipped template as is (TCP 5760 + 10i, ArduPlane flavour, GUIDED), shortened.
    let c = skein(&[
        "run",
        common::config_path("ardupilot-sitl-template").to_str().unwrap(),
        "--speedup",
        "4",
        "--duration",
        "15",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    let (code, stdout) = common::finish(c, Duration::from_secs(60));
    assert_eq!(code, Some(0), "{stdout}");
    let m = metrics(dir.path());
    assert!(f(&m, "mu2_final_m") < 1.0, "{stdout}");
}

/// Issue #31 item 9: Skein's SITL forwards its ground-station link onto each vehicle's own
/// link, as PX4 (`mavlink start -f`) and ArduPilot do; the bridge hears the station's
/// frames as a ground station's, not as unknown systems.
#[test]
fn a_ground_station_on_the_sitl_is_forwarded_to_the_bridge_and_known_as_one() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let gcs = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let gcs_port = gcs.local_addr().unwrap().port();
    let path = scenario(dir.path(), "paper-backstepping", false, |t| {
        common::table(t, &["sitl"]).insert("gcs".into(), format!("udpout:127.0.0.1:{gcs_port}").into());
        common::table(t, &["scenario"]).insert("duration_s".into(), 20.0.into());
    });
    // A ground station: answers whoever sends it telemetry with its HEARTBEAT (MAV_TYPE_GCS,
    // sysid 255), as QGroundControl does at 1 Hz; here every 250 ms, the run being ×5.
    gcs.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop = done.clone();
    let station = std::thread::spawn(move || {
        let mut buf = [0u8; 2048];
        let mut sent = 0u32;
        let mut last = std::time::Instant::now() - Duration::from_secs(1);
        let until = std::time::Instant::now() + Duration::from_secs(40);
        let mut sitl = None;
        while std::time::Instant::now() < until && !stop.load(std::sync::atomic::Ordering::Relaxed) {
            if let Ok((_, from)) = gcs.recv_from(&mut buf) {
                sitl = Some(from);
            }
            if let (Some(to), true) = (sitl, last.elapsed() >= Duration::from_millis(250)) {
                last = std::time::Instant::now();
                let heartbeat = mavlink::dialects::common::MavMessage::HEARTBEAT(
                    mavlink::dialects::common::HEARTBEAT_DATA {
                        mavtype: mavlink::dialects::common::MavType::MAV_TYPE_GCS,
                        autopilot: mavlink::dialects::common::MavAutopilot::MAV_AUTOPILOT_INVALID,
                        ..Default::default()
                    },
                );
                let mut frame = Vec::new();
                let header = mavlink::MavHeader {
                    system_id: 255,
                    component_id: 190,
                    sequence: sent as u8,
                };
                mavlink::write_v2_msg(&mut frame, header, &heartbeat).unwrap();
                let _ = gcs.send_to(&frame, to);
                sent += 1;
            }
        }
        sent
    });
    let out = dir.path().join("out");
    let (code, stdout) = run(&path, &out, "5");
    done.store(true, std::sync::atomic::Ordering::Relaxed);
    assert_eq!(code, Some(0), "{stdout}");
    let link = &metrics(&out)["link"];
    assert!(f(link, "ground_station_frames") > 0.0, "{link}\n{stdout}");
    assert_eq!(f(link, "unknown_systems"), 0.0, "{link}\n{stdout}");
    assert!(station.join().unwrap() > 5);
}
