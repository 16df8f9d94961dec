//! Issue #15's flight, live: `skein fly` (PX4 OFFBOARD, 50 Hz) flies four JSBSim Cessna 172P
//! (the `jsbsim` wheel's c172p, a full 6-DOF model) over loopback UDP. Each aircraft sits
//! behind `tests/interop/jsbsim_px4.py`, a PX4-like MAVLink 2 autopilot modelled on Skein's
//! SITL: discovery, stream rates, the OFFBOARD handshake and COM_OF_LOSS_T, an attitude loop
//! in PX4's shape on ailerons, elevator and rudder, the thrust field straight to the
//! throttle. The scenario is `configs/airframes/jsbsim-c172.toml` (light-aircraft.toml's
//! calibration and formation at the c172p's mass, the online trim on, and the gains
//! `skein tune` proposes for it) on free ports.
//!
//! Judged from the bridge's `metrics.json` and `trace.csv` and from the shim's own account
//! of what it flew (one JSON line per aircraft, one for the fleet): every aircraft engaged
//! and stayed in OFFBOARD to the end of the mission, no bad setpoint, no guard trip, none
//! below a safe height or slow, apart, and the formation closed to a bound measured on
//! this flight. About 70 s of wall time (60 s of mission).

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod common;

/// The c172p as JSBSim loads it: 1880 lb (`inertia/weight-lbs`).
const C172P_MASS_KG: f64 = 852.75;

// Bounds: issue #15's must-hold for its airframes (μ1 and the formation error below 2 m
// after 60 s, the throttle at a limit in under 10 % of samples after 30 s, m̂ within 15 %
// of the mass), on a 6-DOF aircraft that is not Skein's model. Measured in the flights
// recorded in CHANGELOG.md (eleventh stop).
const MU1_FINAL_MAX_M: f64 = 2.0;
const FORMATION_ERROR_FINAL_MAX_M: f64 = 2.0;
/// The largest μ1 over the last 10 s of the mission, from the controller's own errors
/// (trace.csv).
const MU1_LAST_10S_MAX_M: f64 = 2.0;
/// Worst |m̂/m − 1| after 30 s.
const MASS_ERROR_MAX: f64 = 0.15;
/// The share of setpoints after 30 s of OFFBOARD with the throttle at 0 or 1. With the
/// gains of light-aircraft.toml the thrust axis limit-cycles against the c172p's engine
/// (30–42 %); see the scenario's `[controller]`.
const THROTTLE_AT_LIMIT_MAX: f64 = 0.10;
/// The aircraft start 285–320 m above home; the guard's floor is 20 m.
const MIN_HEIGHT_M: f64 = 250.0;
/// 1.3 × the c172p's 1 g stall (its table's C_L,max 1.47: 24.3 m/s at 852 kg and ρ 1.19),
/// rounded up, m/s.
const MIN_AIRSPEED_MPS: f64 = 32.0;
const MIN_SEPARATION_M: f64 = 40.0;

fn scenario(dir: &Path) -> PathBuf {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("configs/airframes/jsbsim-c172.toml");
    let mut t: toml::Table = std::fs::read_to_string(path).unwrap().parse().unwrap();
    common::use_free_ports(&mut t, false);
    let out = dir.join("jsbsim-c172.toml");
    std::fs::write(&out, toml::to_string(&t).unwrap()).unwrap();
    out
}

/// The UDP ports the scenario's vehicles are reached on.
fn ports(path: &Path) -> Vec<u16> {
    let t: toml::Table = std::fs::read_to_string(path).unwrap().parse().unwrap();
    t["vehicle"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| {
            let c = v["connection"].as_str().unwrap();
            c.rsplit(':').next().unwrap().parse().unwrap()
        })
        .collect()
}

/// The local ports of the host's UDP sockets (Linux's `/proc/net/udp`): looking, unlike a
/// trial bind, cannot take a port from under the bridge as it opens it.
fn bound_udp_ports() -> Option<Vec<u16>> {
    let text = std::fs::read_to_string("/proc/net/udp").ok()?;
    Some(
        text.lines()
            .skip(1)
            .filter_map(|l| l.split_whitespace().nth(1)?.rsplit(':').next())
            .filter_map(|hex| u16::from_str_radix(hex, 16).ok())
            .collect(),
    )
}

/// Waits until the bridge has every port open, at most `limit`; stops `fly` and panics if
/// it does not.
fn wait_listening(ports: &[u16], fly: &mut Child, limit: Duration) {
    let start = Instant::now();
    loop {
        match bound_udp_ports() {
            Some(bound) if ports.iter().all(|p| bound.contains(p)) => return,
            Some(_) => {}
            // No /proc: give it the time its rehearsal takes, with room.
            None if start.elapsed() > Duration::from_secs(3) => return,
            None => {}
        }
        let exited = fly.try_wait().unwrap();
        if exited.is_some() || start.elapsed() > limit {
            let _ = fly.kill();
            let _ = fly.wait();
            panic!("skein fly is not listening on {ports:?} (exit: {exited:?})");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// One trace.csv row: mission time, and per vehicle the controller's e1 and m̂.
struct Row {
    t_s: f64,
    e1_m: Vec<[f64; 3]>,
    m_hat_kg: Vec<f64>,
}

fn trace(out: &Path, vehicles: usize) -> Vec<Row> {
    let text = read(&out.join("trace.csv"));
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("trace.csv has a header").split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("{name}"))
    };
    let e1: Vec<[usize; 3]> = (1..=vehicles)
        .map(|k| ["x", "y", "z"].map(|a| col(&format!("v{k}_e1_{a}_m"))))
        .collect();
    let m_hat: Vec<usize> = (1..=vehicles).map(|k| col(&format!("v{k}_m_hat_kg"))).collect();
    lines
        .map(|line| {
            let row: Vec<f64> = line.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect();
            Row {
                t_s: row[0],
                e1_m: e1.iter().map(|c| c.map(|i| row[i])).collect(),
                m_hat_kg: m_hat.iter().map(|&i| row[i]).collect(),
            }
        })
        .collect()
}

fn norm(v: &[f64; 3]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn num(v: &serde_json::Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} in {v}"))
}

#[test]
fn skein_flies_four_jsbsim_cessnas_in_formation() {
    common::interop_python("pymavlink", "pymavlink==2.4.50");
    let python = common::interop_python("jsbsim", "jsbsim==1.3.3");
    let dir = tempfile::tempdir().unwrap();
    let path = scenario(dir.path());
    let out = dir.path().join("out");
    let (fly_log, shim_log) = (dir.path().join("fly.log"), dir.path().join("shim.log"));

    // The bridge first: it listens (udpin), and the aircraft fly from the moment the shim
    // starts, so it should find them at once.
    let mut fly = Command::new(env!("CARGO_BIN_EXE_skein"))
        .args(["fly", path.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .stdout(File::create(&fly_log).unwrap())
        .stderr(Stdio::from(File::create(dir.path().join("fly.err")).unwrap()))
        .spawn()
        .unwrap();
    wait_listening(&ports(&path), &mut fly, Duration::from_secs(20));
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/jsbsim_px4.py");
    let mut shim = Command::new(&python)
        .arg(&script)
        .arg(&path)
        .args(["--stop-on-eof", "--duration", "150", "--log"])
        .arg(dir.path().join("shim.csv"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(File::create(&shim_log).unwrap())
        .spawn()
        .unwrap();
    let status = common::wait_within(
        &mut fly,
        Duration::from_secs(110),
        Duration::from_millis(200),
        || shim.try_wait().unwrap().is_none(),
    );
    // EOF on its stdin ends the shim, which then prints what it flew.
    drop(shim.stdin.take());
    let shim_status = common::wait_within(
        &mut shim,
        Duration::from_secs(15),
        Duration::from_millis(100),
        || true,
    );
    let shim_out = shim.wait_with_output().unwrap();
    let shim_stdout = String::from_utf8_lossy(&shim_out.stdout).into_owned();
    let context = format!(
        "skein fly:\n{}\n{}\nshim:\n{shim_stdout}\n{}",
        read(&fly_log),
        read(&dir.path().join("fly.err")),
        read(&shim_log)
    );
    assert!(
        status.is_some_and(|s| s.success()),
        "skein fly failed or overran ({status:?})\n{context}"
    );
    assert!(
        shim_status.is_some_and(|s| s.success()),
        "the shim failed\n{context}"
    );
    eprintln!("{}", read(&fly_log));
    eprintln!("{shim_stdout}");

    // The bridge's account: its built-in checks (every vehicle engaged, no NaN or
    // out-of-limit setpoint, no envelope guard tripped) and the formation.
    let m: serde_json::Value = serde_json::from_str(&read(&out.join("metrics.json"))).expect("metrics.json");
    for e in m["expectations"].as_array().unwrap() {
        assert!(e["passed"] == true, "{e}\n{context}");
    }
    let (mu1_initial, mu1_final) = (num(&m, "mu1_initial_m"), num(&m, "mu1_final_m"));
    let formation_final = num(&m, "formation_error_final_m");
    assert!(
        mu1_initial > 40.0,
        "the flight starts {mu1_initial} m from the formation"
    );
    assert!(
        mu1_final < MU1_FINAL_MAX_M,
        "μ1 {mu1_initial:.1} → {mu1_final:.2} m (bound {MU1_FINAL_MAX_M})\n{context}"
    );
    assert!(
        formation_final < FORMATION_ERROR_FINAL_MAX_M,
        "formation error {formation_final:.2} m (bound {FORMATION_ERROR_FINAL_MAX_M})\n{context}"
    );
    let duration = num(&m, "duration_s");
    let rows = trace(&out, 4);
    let late: Vec<f64> = rows
        .iter()
        .filter(|r| r.t_s >= duration - 10.0)
        .map(|r| r.e1_m.iter().map(norm).sum::<f64>() / 4.0)
        .collect();
    let worst_late = late.iter().copied().fold(0.0, f64::max);
    assert!(
        !late.is_empty() && worst_late < MU1_LAST_10S_MAX_M,
        "μ1 up to {worst_late:.2} m over the last 10 s (bound {MU1_LAST_10S_MAX_M})\n{context}"
    );
    let settled: Vec<&Row> = rows.iter().filter(|r| r.t_s >= 30.0).collect();
    let worst_mass: Vec<f64> = (0..4)
        .map(|k| {
            settled
                .iter()
                .map(|r| (r.m_hat_kg[k] / C172P_MASS_KG - 1.0).abs())
                .fold(0.0, f64::max)
        })
        .collect();
    // The along-track error (e1 along the path's velocity; negative: behind the slot).
    let t: toml::Table = read(&path).parse().unwrap();
    let v: Vec<f64> = t["trajectory"]["velocity_mps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_float().unwrap())
        .collect();
    let speed = norm(&[v[0], v[1], v[2]]);
    let along: Vec<f64> = (0..4)
        .map(|k| {
            let e = |r: &&Row| r.e1_m[k].iter().zip(&v).map(|(e, v)| e * v).sum::<f64>() / speed;
            settled.iter().map(e).sum::<f64>() / settled.len().max(1) as f64
        })
        .collect();
    eprintln!(
        "jsbsim flight: μ1 {mu1_initial:.1} → {mu1_final:.2} m, formation error {formation_final:.2} m, \
         μ1 over the last 10 s ≤ {worst_late:.2} m; after 30 s: worst |m̂/m − 1| {:?} %, \
         mean along-track error {:?} m; m̂ at the end {:?} kg",
        worst_mass
            .iter()
            .map(|x| (x * 1000.0).round() / 10.0)
            .collect::<Vec<_>>(),
        along
            .iter()
            .map(|x| (x * 100.0).round() / 100.0)
            .collect::<Vec<_>>(),
        rows.last()
            .map(|r| r.m_hat_kg.iter().map(|x| x.round()).collect::<Vec<_>>())
    );
    for (k, worst) in worst_mass.iter().enumerate() {
        assert!(
            *worst < MASS_ERROR_MAX,
            "vehicle {}: m̂ off the c172p's {C172P_MASS_KG} kg by {:.1} % after 30 s",
            k + 1,
            worst * 100.0
        );
    }

    // The aircraft's account.
    let lines: Vec<serde_json::Value> = shim_stdout
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let vehicles: BTreeMap<u64, &serde_json::Value> = lines
        .iter()
        .filter(|v| v["kind"] == "vehicle")
        .map(|v| (v["sysid"].as_u64().unwrap(), v))
        .collect();
    assert_eq!(vehicles.len(), 4, "{context}");
    for (sysid, v) in &vehicles {
        let what = format!("vehicle {sysid}: {v}");
        assert!(v["trimmed"] == true && v["crashed"] == false, "{what}");
        assert_eq!(v["offboard_entries"], 1, "{what}");
        assert_eq!(v["offboard_losses"], 0, "{what}");
        assert_eq!(v["nonfinite_setpoints"], 0, "{what}");
        assert_eq!(v["out_of_range_setpoints"], 0, "{what}");
        // In OFFBOARD for the whole mission, then handed to hold at its end.
        assert!(num(v, "time_offboard_s") > duration - 2.0, "{what}");
        assert_eq!(v["final_mode"], "hold", "{what}");
        assert!(num(v, "setpoints_offboard") > 45.0 * duration, "{what}");
        assert!(num(v, "min_agl_m") > MIN_HEIGHT_M, "{what}");
        assert!(num(v, "min_airspeed_mps") > MIN_AIRSPEED_MPS, "{what}");
        assert!(
            num(v, "throttle_at_limit_after_30s") < THROTTLE_AT_LIMIT_MAX,
            "{what}"
        );
    }
    let fleet = lines.iter().find(|v| v["kind"] == "fleet").expect("a fleet line");
    assert!(num(fleet, "min_separation_m") > MIN_SEPARATION_M, "{fleet}");
    assert_eq!(fleet["overruns"], 0, "the shim fell behind real time: {fleet}");
}
