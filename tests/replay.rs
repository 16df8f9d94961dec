//! `skein replay` of a tlog that `skein run` recorded: the positions it shows at the
//! mission's end are the run's own final positions (its metrics, from the SITL's true
//! state) within 1 m; through the console it plays, pauses and seeks, and commands
//! nothing.

mod common;

use std::io::Read;
use std::net::{SocketAddr, TcpStream};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A request; (status, its JSON body or null). The seek's body goes as JSON.
fn http(addr: SocketAddr, method: &str, path: &str, body: Option<&str>) -> (u16, serde_json::Value) {
    // Play and pause are sent with an empty JSON body, as the page sends them.
    let (code, text) = common::http(addr, method, path, &[], Some(body.unwrap_or("")));
    (
        code,
        serde_json::from_str(&text).unwrap_or(serde_json::Value::Null),
    )
}

fn replay_t(addr: SocketAddr) -> f64 {
    let (code, v) = http(addr, "GET", "/api/v1/state", None);
    assert_eq!(code, 200);
    v["replay"]["t_s"].as_f64().expect("a replay's time")
}

#[test]
fn a_replay_ends_where_the_run_ended_and_plays_pauses_and_seeks() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = common::config_table("paper-backstepping");
    common::use_free_ports(&mut t, false);
    common::table(&mut t, &["scenario"]).insert("duration_s".into(), 20.0.into());
    let file = dir.path().join("replay.toml");
    std::fs::write(&file, toml::to_string(&t).unwrap()).unwrap();
    let out = dir.path().join("out");
    let run = Command::new(env!("CARGO_BIN_EXE_skein"))
        .args(["-q", "run"])
        .arg(&file)
        .args(["--speedup", "4", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stdout));
    let metrics: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let truth = metrics["final_pos_neu_m"].as_array().expect("final positions");
    assert_eq!(truth.len(), 4);

    // Without a console: straight to the end, and the summary.
    let tlog = out.join("flight.tlog");
    let replay = Command::new(env!("CARGO_BIN_EXE_skein"))
        .arg("replay")
        .arg(&tlog)
        .arg("--scenario")
        .arg(&file)
        .output()
        .unwrap();
    let summary = String::from_utf8_lossy(&replay.stdout).into_owned();
    assert!(
        replay.status.success(),
        "{summary}{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    for (k, p) in truth.iter().enumerate() {
        let line = summary
            .lines()
            .find(|l| l.contains(&format!("slot {} at the mission's end:", k + 1)))
            .unwrap_or_else(|| panic!("slot {} in\n{summary}", k + 1));
        let nums: Vec<f64> = line.split_whitespace().filter_map(|w| w.parse().ok()).collect();
        let (n, e, d) = (nums[nums.len() - 3], nums[nums.len() - 2], nums[nums.len() - 1]);
        let p: Vec<f64> = p
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let off = ((n - p[0]).powi(2) + (e - p[1]).powi(2) + (d + p[2]).powi(2)).sqrt();
        assert!(
            off < 1.0,
            "slot {}: {off:.3} m from the run's final position\n{summary}",
            k + 1
        );
    }

    // Through the console, at ×2: it plays, pauses, seeks; it commands nothing.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let addr: SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_skein"))
        .arg("replay")
        .arg(&tlog)
        .args(["--speed", "2", "--console", &addr.to_string()])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while TcpStream::connect(addr).is_err() {
        assert!(start.elapsed() < Duration::from_secs(10), "the replay's console");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(600));
    let a = replay_t(addr);
    std::thread::sleep(Duration::from_millis(500));
    let b = replay_t(addr);
    assert!(b > a + 0.5, "playing at ×2: {a} → {b}");
    assert_eq!(http(addr, "POST", "/api/v1/replay/pause", None).0, 200);
    let paused = replay_t(addr);
    std::thread::sleep(Duration::from_millis(400));
    assert_eq!(replay_t(addr), paused, "paused");
    assert_eq!(
        http(addr, "POST", "/api/v1/replay/seek", Some(r#"{"t_s": 1.5}"#)).0,
        200
    );
    std::thread::sleep(Duration::from_millis(250));
    let (_, v) = http(addr, "GET", "/api/v1/state", None);
    assert_eq!(v["replay"]["t_s"].as_f64(), Some(1.5), "{v}");
    assert_eq!(v["vehicles"].as_array().unwrap().len(), 4);
    assert!(v["vehicles"][0]["pos_ned_m"].is_array(), "{v}");
    let (code, err) = http(addr, "POST", "/api/v1/vehicles/1/hold", None);
    assert_eq!((code, err["field"].as_str()), (409, Some("replay")), "{err}");
    let (code, err) = http(addr, "POST", "/api/v1/replay/seek", Some(r#"{"t_s": -1}"#));
    assert_eq!((code, err["field"].as_str()), (400, Some("t_s")), "{err}");
    assert_eq!(http(addr, "POST", "/api/v1/replay/play", None).0, 200);
    std::thread::sleep(Duration::from_millis(500));
    assert!(replay_t(addr) > 1.5, "playing again");
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let status = common::wait_within(
        &mut child,
        Duration::from_secs(10),
        Duration::from_millis(50),
        || true,
    );
    assert_eq!(status.and_then(|s| s.code()), Some(0));
    let mut stdout = String::new();
    child.stdout.take().unwrap().read_to_string(&mut stdout).unwrap();
    assert!(
        stdout.contains("replay: ") && stdout.contains("4 vehicles"),
        "{stdout}"
    );
}
