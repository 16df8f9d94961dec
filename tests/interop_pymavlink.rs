//! pymavlink (from PyPI) as a ground station against `skein sitl` over loopback UDP.
//! The venv lives in `target/interop-venv`; see `common::interop_python`.

use std::time::Duration;

mod common;

#[test]
fn pymavlink_ground_station_flies_the_sitl() {
    let python = common::interop_python("pymavlink", "pymavlink==2.4.50");
    let dir = tempfile::tempdir().unwrap();
    // Own links to ports nobody listens on; the shared GCS link to the script.
    let port = common::free_udp_port();
    let base = common::free_udp_port();
    let scenario = common::sitl_scenario(
        dir.path(),
        [base + 1, base + 2, base + 3, base + 4],
        &format!("udpout:127.0.0.1:{port}"),
    );
    let (status, stdout, stderr) = common::run_against_sitl(
        &scenario,
        &python,
        "pymavlink_gcs.py",
        &port.to_string(),
        Duration::from_secs(45),
    );
    assert!(
        status.is_some_and(|s| s.success()),
        "pymavlink script failed:\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("ok:"), "{stdout}");
    eprintln!("{stdout}");
}
