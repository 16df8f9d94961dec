//! pymavlink (from PyPI) as a ground station against `skein sitl` over loopback UDP.
//!
//! The venv lives in `target/interop-venv`; `.ci/run` creates it, and this test creates it
//! too when it is missing, so `cargo test` alone works on a machine with python3 and pip.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;

const PYMAVLINK: &str = "pymavlink==2.4.50";

fn venv_python() -> PathBuf {
    let venv = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/interop-venv");
    let python = venv.join("bin/python");
    let has_pymavlink = |p: &Path| {
        Command::new(p)
            .args(["-c", "import pymavlink"])
            .status()
            .map(|s| s.success())
            .unwrap_or(false)
    };
    if !has_pymavlink(&python) {
        let ok = Command::new("python3")
            .arg("-m")
            .arg("venv")
            .arg(&venv)
            .status()
            .expect("python3 runs");
        assert!(ok.success(), "python3 -m venv failed");
        let ok = Command::new(&python)
            .args(["-m", "pip", "install", "--quiet", PYMAVLINK])
            .status()
            .expect("pip runs");
        assert!(ok.success(), "pip install {PYMAVLINK} failed");
    }
    assert!(has_pymavlink(&python));
    python
}

fn free_udp_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn pymavlink_ground_station_flies_the_sitl() {
    let python = venv_python();
    let port = free_udp_port();
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("interop.toml");
    let source = std::fs::read_to_string(common::config_path("paper-backstepping")).unwrap();
    // Own links to ports nobody listens on; the GCS link to the test's port.
    let base = free_udp_port();
    let mut parts = source.split("[[vehicle]]\n");
    let mut text = parts.next().unwrap().to_string();
    for (k, part) in parts.enumerate() {
        text.push_str(&format!(
            "[[vehicle]]\nconnection = \"udpout:127.0.0.1:{}\"\n{part}",
            base + 1 + k as u16
        ));
    }
    text.push_str(&format!("\n[sitl]\ngcs = \"udpout:127.0.0.1:{port}\"\n"));
    std::fs::write(&scenario, &text).unwrap();

    let mut sitl = Command::new(env!("CARGO_BIN_EXE_skein"))
        .arg("sitl")
        .arg(&scenario)
        .args(["--duration", "60"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/interop/pymavlink_gcs.py");
    let mut gcs = Command::new(&python)
        .arg(&script)
        .arg(port.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let status = loop {
        if let Some(s) = gcs.try_wait().unwrap() {
            break Some(s);
        }
        if start.elapsed() > Duration::from_secs(45) {
            let _ = gcs.kill();
            break None;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let _ = sitl.kill();
    let _ = sitl.wait();
    let output = gcs.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        status.is_some_and(|s| s.success()),
        "pymavlink script failed:\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("ok:"), "{stdout}");
    eprintln!("{stdout}");
}
