//! `skein sim` and `skein check` as a user runs them.

mod common;

use std::path::Path;
use std::process::Command;

fn skein() -> Command {
    Command::new(env!("CARGO_BIN_EXE_skein"))
}

fn config(name: &str) -> String {
    common::config_path(name).display().to_string()
}

#[test]
fn sim_writes_the_metrics_contract_trace_and_figures() {
    let out = tempfile::tempdir().unwrap();
    let status = skein()
        .args(["sim", &config("paper-backstepping"), "--out"])
        .arg(out.path())
        .args(["--duration", "12", "--seed", "5"])
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    let stdout = String::from_utf8_lossy(&status.stdout);
    assert!(
        stdout.contains("paper-backstepping") && stdout.contains("μ1"),
        "{stdout}"
    );

    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.path().join("metrics.json")).unwrap()).unwrap();
    for key in [
        "scenario",
        "duration_s",
        "vehicles",
        "max_abs_force_n",
        "saturated_until_s",
        "mu1_final_m",
        "mu2_final_m",
        "mu1_settle_1m_s",
        "mu1_settle_0p1m_s",
        "mu2_settle_1m_s",
        "mu2_settle_0p1m_s",
        "checkpoints",
        "diverged",
        "expectations",
        "formation_error_m",
    ] {
        assert!(m.get(key).is_some(), "metrics.json lacks {key}");
    }
    assert_eq!(m["scenario"], "paper-backstepping");
    assert_eq!(m["duration_s"], 12.0);
    assert_eq!(m["seed"], 5);
    assert_eq!(m["vehicles"], 4);
    assert_eq!(m["diverged"], false);
    assert_eq!(m["max_abs_force_n"].as_array().unwrap().len(), 3);
    // Checkpoints inside the 12 s run only.
    let cps: Vec<f64> = m["checkpoints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["t_s"].as_f64().unwrap())
        .collect();
    assert_eq!(cps, vec![1.0, 5.0, 10.0]);
    assert!(m["expectations"].as_array().unwrap().is_empty());

    let trace = std::fs::read_to_string(out.path().join("trace.csv")).unwrap();
    let header = trace.lines().next().unwrap();
    assert!(header.starts_with("t_s,v1_e1_x_m,"), "{header}");
    for col in ["v4_force_lc_n", "v2_xi_z_n", "v3_m_hat_kg", "v1_z_x_mps"] {
        assert!(header.contains(col), "trace lacks {col}");
    }
    // 100 Hz for 12 s, plus the header.
    assert_eq!(trace.lines().count(), 1 + 1200);

    for stem in [
        "position_errors",
        "velocity_errors",
        "mu",
        "mu_log",
        "command_filter",
        "forces",
        "estimates",
    ] {
        assert_png(&out.path().join(format!("{stem}.png")));
        let svg = std::fs::read_to_string(out.path().join(format!("{stem}.svg"))).unwrap();
        assert!(
            svg.contains("<svg") && svg.contains("<polyline"),
            "{stem}.svg has no curves"
        );
    }
}

fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
        "{} is not a PNG",
        path.display()
    );
    assert!(bytes.len() > 10_000, "{} is suspiciously small", path.display());
}

#[test]
fn compare_draws_both_runs_on_shared_axes() {
    let out = tempfile::tempdir().unwrap();
    let status = skein()
        .args([
            "sim",
            &config("paper-fault-tolerant"),
            "--compare",
            &config("paper-fault-tolerant-no-exchange"),
        ])
        .arg("--out")
        .arg(out.path())
        .args(["--duration", "8"])
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "{}",
        String::from_utf8_lossy(&status.stderr)
    );
    assert_png(&out.path().join("compare_mu1.png"));
    assert_png(&out.path().join("compare_mu2.png"));
    let svg = std::fs::read_to_string(out.path().join("compare_mu2.svg")).unwrap();
    assert!(
        svg.contains("paper-fault-tolerant-no-exchange"),
        "legend names the second run"
    );
    assert!(out
        .path()
        .join("compare-paper-fault-tolerant-no-exchange/metrics.json")
        .exists());
}

#[test]
fn check_prints_the_plan_without_running() {
    let o = skein()
        .args(["check", &config("paper-fault-tolerant")])
        .output()
        .unwrap();
    assert!(o.status.success());
    let s = String::from_utf8_lossy(&o.stdout);
    for needle in [
        "fault-tolerant (26)",
        "k3 = 150",
        "1–2 (1.2)",
        "vehicle 4: m = 1.6 kg",
        "exp(-(t-10))",
    ] {
        assert!(s.contains(needle), "check output lacks {needle}:\n{s}");
    }
}

#[test]
fn a_bad_scenario_exits_2_naming_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let text = std::fs::read_to_string(common::config_path("paper-backstepping")).unwrap();
    std::fs::write(&bad, text.replace("k3 = 150.0", "k3 = nan")).unwrap();
    for cmd in ["check", "sim"] {
        let o = skein().arg(cmd).arg(&bad).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{cmd}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            err.contains("bad.toml") && err.contains("controller.k3") && err.contains("not a finite number"),
            "{err}"
        );
    }
    let o = skein().args(["sim", "--frobnicate"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let o = skein()
        .args(["sim", &config("paper-backstepping"), "--duration", "-1"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn a_closed_stdout_pipe_ends_quietly() {
    use std::io::{BufRead, BufReader};
    let mut child = skein()
        .args(["check", &config("paper-fault-tolerant")])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    // The reader (and with it the pipe) is gone now, as with `skein check … | head -1`.
    let out = child.wait_with_output().unwrap();
    assert!(first.starts_with("scenario paper-fault-tolerant"), "{first}");
    assert!(out.status.success());
    assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
}

/// Issue #15, finding 1: a scenario that passes every number check but, flown headless on
/// its airframe plant, saturates, diverges and trips the guard is refused by `skein check` and by the pre-flight check of `run`, with its
/// numbers, before any vehicle is commanded (no SITL is started, nothing is written).
#[test]
fn the_rehearsal_refuses_a_scenario_that_asks_for_more_than_the_airframe_has() {
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/rehearsal/heavy-diverging.toml"
    );
    let o = skein().args(["check", file]).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("rehearsal refuses")
            && err.contains("diverges at")
            && err.contains("force stays at its bounds for")
            && err.contains("[2200, 15000, 15000] N")
            && err.contains("the envelope guard would release vehicles in flight"),
        "{err}"
    );
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let started = std::time::Instant::now();
    let o = skein()
        .args(["-q", "run", file, "--speedup", "10", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert_ne!(o.status.code(), Some(0));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("pre-flight check failed") && err.contains("rehearsal:"),
        "{err}"
    );
    assert!(!out.join("flight.tlog").exists(), "nothing flew");
    assert!(started.elapsed() < std::time::Duration::from_secs(30));
    // The paper's own scenario is fit to fly.
    let o = skein()
        .args(["check", &config("paper-backstepping")])
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stdout).contains("fit to fly"));
}

/// `skein check` on the airframe plant also rehearses with the engine 1.5× slower than
/// calibrated, and says so when that fails: light-aircraft.toml's gains (which held
/// JSBSim's Cessna 172P throttle in a limit cycle) get the note; the gains `skein tune`
/// proposed for the c172p, which flew it, do not. On the c172p's two-stage engine the
/// rehearsal refuses light-aircraft.toml's gains outright, as a limit cycle.
#[test]
fn check_notes_gains_that_fail_with_a_slower_engine() {
    let check = |file: &str| {
        let o = skein()
            .args(["check", &format!("{}/{file}", env!("CARGO_MANIFEST_DIR"))])
            .output()
            .unwrap();
        assert!(o.status.success());
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    let light = check("configs/airframes/light-aircraft.toml");
    assert!(
        light.contains("with the engine 1.5× slower than calibrated (τ = 2.25 s) the rehearsal fails")
            && light.contains("a limit cycle on the thrust axis"),
        "{light}"
    );
    let tuned = check("configs/airframes/jsbsim-c172.toml");
    assert!(!tuned.contains("slower than calibrated"), "{tuned}");
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("c172-light-aircraft-gains.toml");
    let base = std::fs::read_to_string(format!(
        "{}/configs/airframes/jsbsim-c172.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let mut t: toml::Table = base.parse().unwrap();
    t["controller"]["k1"] = toml::Value::Float(0.3);
    let weights = t["graph"]["weights"].as_array_mut().unwrap();
    for row in weights.iter_mut() {
        for w in row.as_array_mut().unwrap() {
            *w = toml::Value::Float(w.as_float().unwrap() * 20.0);
        }
    }
    std::fs::write(&file, toml::to_string(&t).unwrap()).unwrap();
    let o = skein().arg("check").arg(&file).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("a limit cycle on the thrust axis"), "{err}");
}

/// Issue #15: flown anyway (`--force`) on its airframe plant (a Cessna-like wing, engine
/// and attitude loop, the mapping uncalibrated), the same scenario diverges, and its
/// envelope guard releases each vehicle that breaks its envelope (geofence, divergence)
/// before any reaches the altitude floor; the run exits 1: a run in which the guard acted
/// never passes.
#[test]
fn under_force_the_guard_releases_vehicles_and_the_run_fails() {
    let file = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/rehearsal/heavy-diverging.toml"
    );
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let o = skein()
        .args(["-q", "run", file, "--force", "--speedup", "5", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("[FAIL] no envelope guard tripped"), "{stdout}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let guard = m["expectations"]
        .as_array()
        .unwrap()
        .iter()
        .find(|e| {
            e["text"]
                .as_str()
                .unwrap()
                .starts_with("no envelope guard tripped")
        })
        .expect("the guard's expectation");
    assert_eq!(guard["passed"], false);
    // No vehicle goes below the 20 m floor: the guard acted first (the autopilot's own
    // hold, with its true calibration, recovers each one).
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let mut rows = trace.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let z: Vec<usize> = (0..header.len())
        .filter(|&i| header[i].ends_with("_pos_z_m"))
        .collect();
    assert_eq!(z.len(), 4);
    let lowest = rows
        .flat_map(|r| {
            let v: Vec<f64> = r.split(',').map(|x| x.parse().unwrap()).collect();
            z.iter().map(move |&i| v[i]).collect::<Vec<_>>()
        })
        .fold(f64::INFINITY, f64::min);
    assert!(lowest > 20.0, "lowest {lowest} m above home");
}

/// `skein tune` on the heavy aircraft with a calibrated mapping proposes gains and weights
/// that pass the rehearsal (and `check` then accepts them); with the mapping left
/// uncalibrated no candidate passes, and it says to calibrate.
#[test]
fn tune_proposes_what_passes_the_rehearsal_or_says_why_not() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/rehearsal/");
    let o = skein()
        .args(["tune", &format!("{dir}heavy-calibrated.toml")])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{out}");
    let lines = out.split("# proposed by skein tune").nth(1).expect("a proposal");
    let lines = &lines[lines.find('\n').unwrap() + 1..];
    assert!(
        lines.contains("[controller]") && lines.contains("weights = ["),
        "{lines}"
    );
    // This airframe has far less authority along its path than across it: the second
    // pass's per-axis gains win (μ1 < 1 m after 20.8 s, against 25.8 s with scalars).
    assert!(lines.contains("k3_axes = ["), "{lines}");
    // Paste the lines over the scenario's own and check it.
    let base = std::fs::read_to_string(format!("{dir}heavy-calibrated.toml")).unwrap();
    let mut t: toml::Table = base.parse().unwrap();
    let proposal: toml::Table = lines.parse().unwrap();
    for (section, values) in proposal {
        let target = t.get_mut(&section).unwrap().as_table_mut().unwrap();
        for (k, v) in values.as_table().unwrap() {
            target.insert(k.clone(), v.clone());
        }
    }
    let tmp = tempfile::tempdir().unwrap();
    let tuned = tmp.path().join("tuned.toml");
    std::fs::write(&tuned, toml::to_string(&t).unwrap()).unwrap();
    let o = skein().arg("check").arg(&tuned).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = skein()
        .args(["tune", &format!("{dir}heavy-diverging.toml")])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("skein calibrate"));
}

/// A `--duration` beyond a day is refused at once, naming the flag, by `sim` and `run`
/// alike (issue #16 §3).
#[test]
fn an_absurd_duration_flag_is_refused_at_once() {
    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/paper-backstepping.toml");
    for command in ["sim", "run"] {
        let started = std::time::Instant::now();
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_skein"))
            .args(["-q", command, config, "--duration", "1e12"])
            .output()
            .unwrap();
        assert!(!out.status.success(), "{command}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("--duration") && err.contains("86400"),
            "{command}: {err}"
        );
        assert!(
            started.elapsed() < std::time::Duration::from_secs(10),
            "{command}"
        );
    }
}

/// Issue #30 §2: `skein fly` with no vehicle on its links ends at the discovery deadline,
/// naming each vehicle not heard, instead of waiting for a mission that never starts.
#[test]
fn fly_with_no_vehicle_ends_at_the_discovery_deadline() {
    let dir = tempfile::tempdir().unwrap();
    let (mut t, _) = skein::scenario::load_table(&common::config_path("paper-backstepping"), 0).unwrap();
    common::use_free_ports(&mut t, false);
    common::table(&mut t, &["bridge"]).insert("discovery_timeout_s".into(), 2.0.into());
    let file = dir.path().join("nobody.toml");
    std::fs::write(&file, toml::to_string(&t).unwrap()).unwrap();
    let mut c = skein();
    c.args(["-q", "fly"]).arg(&file).args(["--speedup", "2"]);
    // 2 s of bridge time at ×2 is 1 s; the shutdown bound adds a little.
    common::run_given_up(c, std::time::Duration::from_secs(20), 4, "not heard in 2 s");
}
