//! Issue #31: Skein flies real autopilots. Four real PX4 SIH airplanes (PX4 main 02e73e3b,
//! airframe 10041) and four real ArduPlane 4.5.7 SITL aircraft are started, taken off and
//! spaced along the runway heading by `tests/interop/autopilots.py` (a ground station on
//! each instance's own GCS link), then handed to `skein fly` on their offboard links during
//! the climb-out. The ground station watches them throughout: modes, heights, airspeeds,
//! bank, rudder, the fleet's closest approach.
//!
//! The builds are found through `SKEIN_PX4_SITL` (the `px4` binary of a `px4_sitl_default`
//! build with SIH; `etc/` beside its `bin/`) and `SKEIN_ARDUPLANE_SITL` (the `arduplane`
//! SITL binary, `plane.parm` beside it). `../shared/autopilots/install.sh DEST` unpacks ours;
//! a user points them at their own build. Without them the tests say so in one line and
//! pass; `SKEIN_REQUIRE_AUTOPILOTS=1` (set by `.ci/run`) makes them mandatory.
//!
//! Loopback only: PX4 instances 0–3 (UDP 18570+i for the ground station, 14580+i → 14540+i
//! for Skein), ArduPlane instances 0–3 (TCP 5760+10i and 5762+10i). Every wait is bounded.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

mod common;

/// The build named by `var`, or `None` (with the one line saying how to give it) when it is
/// not set and not required.
fn build(var: &str, what: &str) -> Option<PathBuf> {
    let required = std::env::var_os("SKEIN_REQUIRE_AUTOPILOTS").is_some_and(|v| v == "1");
    match std::env::var_os(var).filter(|v| !v.is_empty()) {
        Some(p) => {
            let p = PathBuf::from(p);
            assert!(p.is_file(), "{var}={} is not a file", p.display());
            Some(p)
        }
        None if required => panic!("SKEIN_REQUIRE_AUTOPILOTS=1 but {var} is not set ({what})"),
        None => {
            eprintln!(
                "skipped: no real {what}; set {var}=/path/to/it (../shared/autopilots/install.sh DEST unpacks ours, or use your own build)"
            );
            None
        }
    }
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

fn num(v: &serde_json::Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} in {v}"))
}

/// The ground station's stdout, line by line, on a thread: reading it never blocks a wait.
fn lines_of(out: ChildStdout) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// What one flight left: the bridge's metrics.json, the ground station's lines, and the
/// text of both for a failure's message.
struct Flight {
    duration_s: f64,
    metrics: serde_json::Value,
    vehicles: BTreeMap<u64, serde_json::Value>,
    fleet: serde_json::Value,
    fly_ok: bool,
    context: String,
}

struct Fleet<'a> {
    autopilot: &'a str,
    bin: &'a Path,
    /// The scenario, from the crate's root.
    scenario: &'a str,
    harness: &'a [&'a str],
}

/// One fleet at a time: eight autopilots and two bridges on two cores would fly neither
/// fleet as it flies alone.
static ONE_FLEET: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn fly(fleet: &Fleet, dir: &Path) -> Flight {
    let _alone = ONE_FLEET.lock().unwrap_or_else(|e| e.into_inner());
    let template = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(fleet.scenario);
    let python = common::interop_python("pymavlink", "pymavlink==2.4.50");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/autopilots.py");
    let work = dir.join("autopilots");
    let gcs_log = dir.join("gcs.log");
    let mut gcs: Child = Command::new(python)
        .arg(&script)
        .args(["--autopilot", fleet.autopilot, "--bin"])
        .arg(fleet.bin)
        .arg("--work")
        .arg(&work)
        .args(fleet.harness)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(File::create(&gcs_log).unwrap())
        .spawn()
        .unwrap();
    let lines = lines_of(gcs.stdout.take().unwrap());
    let mut seen = Vec::new();
    let start = Instant::now();
    // Boot, EKF settling, takeoff and climb-out: bounded by the ground station's own
    // --timeout-s, and here.
    let ready = loop {
        match lines.recv_timeout(Duration::from_secs(1)) {
            Ok(l) => {
                let done = l.contains("\"ready\"") || l.starts_with("FAIL");
                seen.push(l);
                if done {
                    break seen.last().unwrap().contains("\"ready\"");
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) if start.elapsed() < Duration::from_secs(300) => {}
            Err(_) => break false,
        }
    };
    if !ready {
        let _ = gcs.kill();
        let _ = gcs.wait();
        panic!(
            "the {} fleet never got airborne:\n{}\n{}",
            fleet.autopilot,
            seen.join("\n"),
            read(&gcs_log)
        );
    }
    eprintln!(
        "{} fleet airborne after {:.0} s: {}",
        fleet.autopilot,
        start.elapsed().as_secs_f64(),
        seen.join(" | ")
    );
    let handed = serde_json::from_str(seen.last().unwrap()).unwrap();
    let scenario = centred(&template, &handed, dir);

    let out = dir.join("out");
    let fly_log = dir.join("fly.log");
    let mut fly = Command::new(env!("CARGO_BIN_EXE_skein"))
        .args(["fly", scenario.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .stdout(File::create(&fly_log).unwrap())
        .stderr(Stdio::from(File::create(dir.join("fly.err")).unwrap()))
        .spawn()
        .unwrap();
    let t: toml::Table = read(&scenario).parse().unwrap();
    let duration_s = t["scenario"]["duration_s"].as_float().unwrap();
    let status = common::wait_within(
        &mut fly,
        Duration::from_secs_f64(duration_s + 90.0),
        Duration::from_millis(200),
        || gcs.try_wait().unwrap().is_none(),
    );
    // A few seconds more of watching: what each aircraft does once Skein lets go.
    std::thread::sleep(Duration::from_secs(4));
    drop(gcs.stdin.take());
    let gcs_status = common::wait_within(
        &mut gcs,
        Duration::from_secs(30),
        Duration::from_millis(100),
        || true,
    );
    let rest: Vec<String> = lines.try_iter().collect();
    seen.extend(rest);
    let context = format!(
        "skein fly ({status:?}):\n{}\n{}\nground station ({gcs_status:?}):\n{}\n{}",
        read(&fly_log),
        read(&dir.join("fly.err"))
            .lines()
            .rev()
            .take(40)
            .collect::<Vec<_>>()
            .join("\n"),
        seen.join("\n"),
        read(&gcs_log)
    );
    assert!(
        gcs_status.is_some_and(|s| s.success()),
        "the ground station failed\n{context}"
    );
    let json: Vec<serde_json::Value> = seen.iter().filter_map(|l| serde_json::from_str(l).ok()).collect();
    let vehicles = json
        .iter()
        .filter(|v| v["kind"] == "vehicle")
        .map(|v| (v["sysid"].as_u64().unwrap(), v.clone()))
        .collect();
    let fleet_line = json
        .iter()
        .find(|v| v["kind"] == "fleet")
        .cloned()
        .unwrap_or_default();
    let metrics = serde_json::from_str(&read(&out.join("metrics.json")))
        .unwrap_or_else(|e| panic!("metrics.json: {e}\n{context}"));
    Flight {
        duration_s,
        metrics,
        vehicles,
        fleet: fleet_line,
        fly_ok: status.is_some_and(|s| s.success()),
        context,
    }
}

/// How long after the ground station's "ready" the formation's centre sets off, s: the
/// bridge's start, discovery and engagement (about 1.5 s measured), rounded up.
const HANDOVER_LEAD_S: f64 = 2.0;

/// `scenario` with its line trajectory starting where the fleet was handed over: the
/// horizontal centroid of the aircraft as the ground station saw them at "ready", moved
/// on for [`HANDOVER_LEAD_S`], at the scenario's own height and speed along the fleet's mean
/// course then (a takeoff does not hold the runway heading exactly); and
/// each vehicle's initial state (what the rehearsal flies from) the one it was handed over
/// in. The harness's takeoff decides where the fleet is; the formation is built around it,
/// as an operator would place it after a takeoff.
fn centred(scenario: &Path, ready: &serde_json::Value, dir: &Path) -> PathBuf {
    let mut t: toml::Table = read(scenario).parse().unwrap();
    let traj = t["trajectory"].as_table_mut().unwrap();
    let v: Vec<f64> = traj["velocity_mps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_float().unwrap())
        .collect();
    let up = traj["start_m"][2].as_float().unwrap();
    let vehicles = ready["vehicles"].as_array().unwrap();
    let mean = |axis: usize| {
        vehicles
            .iter()
            .map(|p| p["pos_neu_m"][axis].as_f64().unwrap())
            .sum::<f64>()
            / vehicles.len() as f64
    };
    // Along the fleet's mean course at handover, at the scenario's speed.
    let course = |axis: usize| {
        vehicles
            .iter()
            .map(|p| p["vel_neu_mps"][axis].as_f64().unwrap())
            .sum::<f64>()
            / vehicles.len() as f64
    };
    let (n, e) = (course(0), course(1));
    let speed = v[0].hypot(v[1]);
    let v = [speed * n / n.hypot(e), speed * e / n.hypot(e), v[2]];
    let start = [
        mean(0) + v[0] * HANDOVER_LEAD_S,
        mean(1) + v[1] * HANDOVER_LEAD_S,
        up,
    ];
    traj.insert(
        "start_m".into(),
        toml::Value::Array(start.iter().map(|&x| x.into()).collect()),
    );
    traj.insert(
        "velocity_mps".into(),
        toml::Value::Array(v.iter().map(|&x| x.into()).collect()),
    );
    for (v, seen) in t["vehicle"].as_array_mut().unwrap().iter_mut().zip(vehicles) {
        let v = v.as_table_mut().unwrap();
        v.insert(
            "pos_m".into(),
            seen["pos_neu_m"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect::<Vec<_>>()
                .into(),
        );
        v.insert(
            "vel_mps".into(),
            seen["vel_neu_mps"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect::<Vec<_>>()
                .into(),
        );
    }
    let out = dir.join("scenario.toml");
    std::fs::write(&out, toml::to_string(&t).unwrap()).unwrap();
    eprintln!("formation centre at handover: {start:?}, velocity {v:?}");
    out
}

/// The checks both fleets share: the bridge's own (every vehicle engaged, no bad setpoint,
/// no guard trip), each aircraft commanded by Skein for the whole mission and safe, and the
/// numbers printed.
fn judge(f: &Flight, commanded_mode: &str, released_mode: &str) {
    let duration_s = f.duration_s;
    let ctx = &f.context;
    for e in f.metrics["expectations"].as_array().unwrap() {
        assert!(e["passed"] == true, "{e}\n{ctx}");
    }
    assert!(f.fly_ok, "skein fly failed\n{ctx}");
    assert_eq!(f.vehicles.len(), 4, "{ctx}");
    for (sysid, v) in &f.vehicles {
        let what = format!("vehicle {sysid}: {v}\n{ctx}");
        assert!(
            v["modes"].as_array().unwrap().iter().any(|m| m == commanded_mode),
            "{what}"
        );
        assert!(num(v, "time_commanded_s") > duration_s - 5.0, "{what}");
        assert_eq!(v["final_mode"], released_mode, "{what}");
        assert!(v["armed"] == true, "{what}");
        assert!(num(v, "min_rel_alt_m") > 15.0, "{what}");
    }
    // Both autopilots forward the ground station's traffic onto Skein's link: heard as a
    // ground station's, and nothing else unknown.
    let link = &f.metrics["link"];
    assert!(num(link, "ground_station_frames") > 0.0, "{link}\n{ctx}");
    assert_eq!(num(link, "unknown_systems"), 0.0, "{link}\n{ctx}");
    eprintln!(
        "flight: μ1 {:.1} → {:.2} m, formation error {:.2} m final ({:.2} m mean), min separation {:.1} m (pair {}); per vehicle: {}",
        num(&f.metrics, "mu1_initial_m"),
        num(&f.metrics, "mu1_final_m"),
        num(&f.metrics, "formation_error_final_m"),
        num(&f.metrics, "formation_error_m"),
        f.fleet["min_separation_m"].as_f64().unwrap_or(f64::NAN),
        f.fleet["min_separation_pair"],
        f.vehicles
            .values()
            .map(|v| format!(
                "{}: bank at limit {:.0} % after 30 s, max |roll| {:.0}°, rudder at limit {:.1} %, min airspeed {:.1} m/s, min height {:.0} m, modes {}",
                v["sysid"],
                100.0 * num(v, "bank_at_limit_fraction_after_30s"),
                num(v, "max_abs_roll_deg"),
                100.0 * num(v, "rudder_at_limit_fraction"),
                v["min_airspeed_mps"].as_f64().unwrap_or(f64::NAN),
                num(v, "min_rel_alt_m"),
                v["modes"]
            ))
            .collect::<Vec<_>>()
            .join("; ")
    );
}

#[test]
fn skein_flies_four_real_px4_sih_airplanes() {
    let Some(bin) = build("SKEIN_PX4_SITL", "PX4 SITL (px4_sitl_default with SIH)") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let f = fly(
        &Fleet {
            autopilot: "px4",
            bin: &bin,
            scenario: "configs/airframes/px4-sih.toml",
            harness: &[
                "--takeoff-alt-m",
                "80",
                "--ready-alt-m",
                "25",
                "--stagger-s",
                "3",
                "--bank-limit-deg",
                "35",
            ],
        },
        dir.path(),
    );
    // Skein hands each one to its hold (AUTO.LOITER) at the end of the mission.
    judge(&f, "offboard", "auto.loiter");
}

#[test]
fn skein_flies_four_real_ardu_planes() {
    let Some(bin) = build(
        "SKEIN_ARDUPLANE_SITL",
        "ArduPlane SITL (arduplane, plane.parm beside it)",
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let f = fly(
        &Fleet {
            autopilot: "ardu_plane",
            bin: &bin,
            scenario: "configs/airframes/arduplane-sitl.toml",
            harness: &[
                // One home for all (their local frames then coincide); `=` since it starts with '-'.
                "--home=-35.363261,149.165230,584.0,0.0",
                "--takeoff-alt-m",
                "100",
                "--ready-alt-m",
                "25",
                "--stagger-s",
                "2",
                "--bank-limit-deg",
                "35",
            ],
        },
        dir.path(),
    );
    judge(&f, "guided", "loiter");
    for (sysid, v) in &f.vehicles {
        // The rudder is ArduPlane's own (mask 0x84): never driven to its stop.
        assert!(num(v, "rudder_samples") > 100.0, "vehicle {sysid}: {v}");
        assert_eq!(
            num(v, "rudder_at_limit"),
            0.0,
            "vehicle {sysid}: {v}\n{}",
            f.context
        );
    }
}
