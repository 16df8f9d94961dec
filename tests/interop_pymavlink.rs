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

/// Issue #16 §2: with `sitl.signing` on, pymavlink signed with the vehicle's key arms it,
/// starts offboard the PX4 way and turns it with a held bank, and sets RTL; the same client
/// unsigned gets no ack for a disarm, an offboard start or a mode, and changes nothing; and
/// pymavlink's own signing finds the SITL's signatures good.
#[test]
fn only_a_signed_pymavlink_ground_station_commands_a_signing_sitl() {
    let python = common::interop_python("pymavlink", "pymavlink==2.4.50");
    let dir = tempfile::tempdir().unwrap();
    let port = common::free_udp_port();
    let base = common::free_udp_port();
    let scenario = common::sitl_scenario(
        dir.path(),
        [base + 1, base + 2, base + 3, base + 4],
        &format!("udpout:127.0.0.1:{port}"),
    );
    let key = "5a".repeat(32);
    common::write_key_file(dir.path(), "fleet.key", &key);
    let mut t: toml::Table = std::fs::read_to_string(&scenario).unwrap().parse().unwrap();
    common::sign_scenario(&mut t, "fleet.key");
    std::fs::write(&scenario, toml::to_string(&t).unwrap()).unwrap();
    let (status, stdout, stderr) = common::run_against_sitl(
        &scenario,
        &python,
        "pymavlink_signed.py",
        &format!("{port} {key}"),
        Duration::from_secs(45),
    );
    assert!(
        status.is_some_and(|s| s.success()),
        "pymavlink script failed:\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("ok:"), "{stdout}");
    eprintln!("{stdout}");
}
