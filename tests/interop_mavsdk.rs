//! MAVSDK (the `mavsdk` 4.x wheel from PyPI, which ships its native library) discovers a
//! SITL vehicle, reads its position, arms, and flies an offboard attitude setpoint.

use std::time::Duration;

mod common;

#[test]
fn mavsdk_discovers_arms_and_flies_offboard() {
    let python = common::interop_python("mavsdk", "mavsdk==4.1.0");
    let dir = tempfile::tempdir().unwrap();
    // Vehicle 1's own link goes to MAVSDK, as PX4 SITL's offboard link goes to 14540.
    let port = common::free_udp_port();
    let base = common::free_udp_port();
    let scenario = common::sitl_scenario(dir.path(), [port, base + 2, base + 3, base + 4], "none");
    let (status, stdout, stderr) = common::run_against_sitl(
        &scenario,
        &python,
        "mavsdk_offboard.py",
        &port.to_string(),
        Duration::from_secs(60),
    );
    assert!(
        status.is_some_and(|s| s.success()),
        "MAVSDK script failed:\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("ok:"), "{stdout}");
    eprintln!("{stdout}");
}
