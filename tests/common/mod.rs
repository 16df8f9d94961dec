//! Shared test harness: load shipped configs, edit them as TOML tables, run them.
#![allow(dead_code)]

use std::path::PathBuf;

use skein::report::RunResult;
use skein::scenario::{self, Scenario, ScenarioError};
use skein::sim::{self, RunOptions};

pub fn config_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("configs")
        .join(format!("{name}.toml"))
}

/// The shipped config `name` as a TOML table.
pub fn config_table(name: &str) -> toml::Table {
    let text = std::fs::read_to_string(config_path(name)).expect("config exists");
    text.parse().expect("shipped config is valid TOML")
}

/// Parses an edited table as a scenario named `file` in errors.
pub fn parse_table(table: &toml::Table, file: &str) -> Result<Scenario, ScenarioError> {
    scenario::parse(&toml::to_string(table).unwrap(), file)
}

/// The shipped config `name` after `edit`.
pub fn edited(name: &str, edit: impl FnOnce(&mut toml::Table)) -> Scenario {
    let mut t = config_table(name);
    edit(&mut t);
    parse_table(&t, name).unwrap_or_else(|e| panic!("edited {name} is invalid: {e}"))
}

pub fn load(name: &str) -> Scenario {
    scenario::load(&config_path(name)).unwrap()
}

pub fn run(s: &Scenario) -> RunResult {
    sim::run(
        s,
        &RunOptions {
            record_trace: false,
            ..Default::default()
        },
    )
}

/// `t[a][b]…` as a mutable table.
pub fn table<'a>(t: &'a mut toml::Table, path: &[&str]) -> &'a mut toml::Table {
    let mut cur = t;
    for key in path {
        cur = cur
            .entry(key.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()))
            .as_table_mut()
            .unwrap();
    }
    cur
}

pub fn vehicles(t: &mut toml::Table) -> &mut Vec<toml::Value> {
    t.get_mut("vehicle").unwrap().as_array_mut().unwrap()
}

/// The interop venv's python (`target/interop-venv`) with `pip_spec` importable as
/// `module`. `.ci/run` creates it; a missing venv or package is installed here from PyPI.
pub fn interop_python(module: &str, pip_spec: &str) -> PathBuf {
    use std::process::Command;
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/interop-venv");
    let python = venv.join("bin/python");
    let importable = |p: &PathBuf| {
        Command::new(p)
            .args(["-c", &format!("import {module}")])
            .status()
            .map(|s| s.success())
            .unwrap_or(false)
    };
    if !python.exists() {
        let ok = Command::new("python3")
            .arg("-m")
            .arg("venv")
            .arg(&venv)
            .status()
            .expect("python3 runs");
        assert!(ok.success(), "python3 -m venv failed");
    }
    if !importable(&python) {
        let ok = Command::new(&python)
            .args(["-m", "pip", "install", "--quiet", pip_spec])
            .status()
            .expect("pip runs");
        assert!(ok.success(), "pip install {pip_spec} failed");
    }
    assert!(
        importable(&python),
        "{module} is not importable after installing {pip_spec}"
    );
    python
}

/// A UDP port that was free a moment ago.
pub fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The paper's backstepping scenario with vehicle k's own link sent to `ports[k]` and the
/// shared GCS link set to `gcs` (a `[sitl] gcs` value), written into `dir`.
pub fn sitl_scenario(dir: &std::path::Path, ports: [u16; 4], gcs: &str) -> PathBuf {
    let mut t = config_table("paper-backstepping");
    for (k, v) in vehicles(&mut t).iter_mut().enumerate() {
        v.as_table_mut().unwrap().insert(
            "sitl_connection".into(),
            format!("udpout:127.0.0.1:{}", ports[k]).into(),
        );
    }
    table(&mut t, &["sitl"]).insert("gcs".into(), gcs.into());
    let path = dir.join("interop.toml");
    std::fs::write(&path, toml::to_string(&t).unwrap()).unwrap();
    path
}

/// Runs `skein sitl SCENARIO` and, alongside, `python SCRIPT ARGS` (`arg` split at
/// whitespace); returns the script's
/// exit status (None if it overran `limit`) and its stdout and stderr.
pub fn run_against_sitl(
    scenario: &std::path::Path,
    python: &std::path::Path,
    script: &str,
    arg: &str,
    limit: std::time::Duration,
) -> (Option<std::process::ExitStatus>, String, String) {
    use std::process::{Command, Stdio};
    let mut sitl = Command::new(env!("CARGO_BIN_EXE_skein"))
        .arg("sitl")
        .arg(scenario)
        .args(["--duration", "90"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/interop")
        .join(script);
    let mut child = Command::new(python)
        .arg(&script)
        .args(arg.split_whitespace())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let status = wait_within(&mut child, limit, std::time::Duration::from_millis(100), || true);
    let _ = sitl.kill();
    let _ = sitl.wait();
    let out = child.wait_with_output().unwrap();
    (
        status,
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Waits for `child` to exit, polling every `poll`; kills it once `limit` has passed or
/// `each` (run at every poll) returns false. The exit status, or `None` if it was killed.
pub fn wait_within(
    child: &mut std::process::Child,
    limit: std::time::Duration,
    poll: std::time::Duration,
    mut each: impl FnMut() -> bool,
) -> Option<std::process::ExitStatus> {
    let start = std::time::Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return Some(s);
        }
        if start.elapsed() > limit || !each() {
            let _ = child.kill();
            return None;
        }
        std::thread::sleep(poll);
    }
}

/// Runs to completion within `limit`; returns (exit code, stdout).
pub fn finish(mut c: std::process::Command, limit: std::time::Duration) -> (Option<i32>, String) {
    let mut child = c
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit())
        .spawn()
        .unwrap();
    wait_within(&mut child, limit, std::time::Duration::from_millis(50), || true);
    let out = child.wait_with_output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

/// Runs `c`, a `run` or `fly` whose every vehicle the discovery deadline gives up, and
/// checks that it ended within `within` and failed (exit 1), naming each of the `n`
/// vehicles with `reason` ("vehicle k: REASON…") and printing no NaN; its stdout.
pub fn run_given_up(c: std::process::Command, within: std::time::Duration, n: usize, reason: &str) -> String {
    let started = std::time::Instant::now();
    let (code, stdout) = finish(c, within * 2);
    assert!(started.elapsed() < within, "ended after {:?}", started.elapsed());
    assert_eq!(code, Some(1), "{stdout}");
    for k in 1..=n {
        assert!(
            stdout.contains(&format!("vehicle {k}: {reason}")),
            "vehicle {k}'s reason: {stdout}"
        );
    }
    assert!(stdout.contains("μ1: not measured"), "{stdout}");
    assert!(!stdout.contains("NaN m") && !stdout.contains("NaN s"), "{stdout}");
    stdout
}

/// Puts every vehicle of scenario table `t` on its own free loopback port (or all on one,
/// `shared`) with a free `peer` port, and switches the SITL's GCS link off.
pub fn use_free_ports(t: &mut toml::Table, shared: bool) {
    let one = free_udp_port();
    for v in vehicles(t).iter_mut() {
        let port = if shared { one } else { free_udp_port() };
        let v = v.as_table_mut().unwrap();
        v.insert("connection".into(), format!("udpin:127.0.0.1:{port}").into());
        v.insert("peer".into(), format!("127.0.0.1:{}", free_udp_port()).into());
    }
    table(t, &["sitl"]).insert("gcs".into(), "none".into());
}
pub mod browser;
pub mod cdp;
pub mod relay;

/// Writes `key_hex` as a key file `name` in `dir`, mode 0600, and returns its path.
pub fn write_key_file(dir: &std::path::Path, name: &str, key_hex: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let path = dir.join(name);
    std::fs::write(&path, key_hex).unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
    path
}

/// Turns signing on in scenario table `t`: the SITL signs (keyed) and `[security]` names
/// `key_file`, relative to where the scenario is written.
pub fn sign_scenario(t: &mut toml::Table, key_file: &str) {
    table(t, &["sitl"]).insert("signing".into(), true.into());
    table(t, &["security"]).insert("key_file".into(), key_file.into());
}

/// A process's resident memory now, KiB (`/proc/PID/status`).
pub fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// One HTTP/1.1 request to a console (`Connection: close`, `Host` its address unless
/// `headers` has one); (status, body).
pub fn http(
    addr: std::net::SocketAddr,
    method: &str,
    path: &str,
    headers: &[(&str, &str)],
    body: Option<&str>,
) -> (u16, String) {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect_timeout(&addr, std::time::Duration::from_secs(2))
        .expect("console reachable");
    s.set_read_timeout(Some(std::time::Duration::from_secs(5)))
        .unwrap();
    // The console's own address as Host, unless the caller sends one (a rebinding page's).
    let mut req = format!("{method} {path} HTTP/1.1\r\nConnection: close\r\n");
    if !headers.iter().any(|(k, _)| k.eq_ignore_ascii_case("host")) {
        req.push_str(&format!("Host: {addr}\r\n"));
    }
    for (k, v) in headers {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    if let Some(b) = body {
        req.push_str(&format!(
            "Content-Type: application/json\r\nContent-Length: {}\r\n",
            b.len()
        ));
    }
    req.push_str("\r\n");
    req.push_str(body.unwrap_or(""));
    s.write_all(req.as_bytes()).unwrap();
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    let status = out
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = out.split_once("\r\n\r\n").map_or("", |(_, b)| b).to_string();
    (status, body)
}
