//! Issue #31 item 6: one frame for the fleet. Vehicles that booted at four homes hundreds
//! of metres apart report positions in four local frames; the bridge places each by its
//! GPS_GLOBAL_ORIGIN and flies one formation. Judged against the vehicles' own global
//! positions in the tlog (GLOBAL_POSITION_INT, which the bridge never reads), projected here
//! with an independent flat-earth formula.

mod common;

use std::collections::BTreeMap;
use std::time::Duration;

use mavlink::dialects::common::MavMessage;

const ORIGIN: [f64; 3] = [47.397742, 8.545594, 488.0];
/// Homes (north, east, up from the mission origin, m): hundreds of metres apart, on ground
/// a few metres higher or lower.
const HOMES_M: [[f64; 3]; 4] = [
    [0.0, 0.0, 0.0],
    [350.0, -250.0, 4.0],
    [-300.0, 420.0, -6.0],
    [600.0, 300.0, 12.0],
];

/// North, east, up from the mission origin of a message's latitude and longitude (10⁻⁷°)
/// and altitude (mm): an equirectangular projection (not the bridge's azimuthal one; they
/// agree to millimetres over a kilometre).
fn local_m(lat_e7: i32, lon_e7: i32, alt_mm: i32) -> [f64; 3] {
    let r = 6_371_000.0;
    let n = (f64::from(lat_e7) * 1e-7 - ORIGIN[0]).to_radians() * r;
    let e = (f64::from(lon_e7) * 1e-7 - ORIGIN[1]).to_radians() * r * ORIGIN[0].to_radians().cos();
    [n, e, f64::from(alt_mm) * 1e-3 - ORIGIN[2]]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn vehicles_from_four_homes_hundreds_of_metres_apart_fly_one_formation() {
    let dir = tempfile::tempdir().unwrap();
    let mut t = common::config_table("paper-backstepping");
    common::use_free_ports(&mut t, false);
    common::table(&mut t, &["bridge"]).insert(
        "origin".into(),
        toml::Value::Array(ORIGIN.iter().map(|&x| x.into()).collect()),
    );
    for (v, home) in common::vehicles(&mut t).iter_mut().zip(HOMES_M) {
        v.as_table_mut().unwrap().insert(
            "home_m".into(),
            toml::Value::Array(home.iter().map(|&x| x.into()).collect()),
        );
    }
    let offsets: Vec<[f64; 3]> = t["formation"]["offsets_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|o| {
            let o = o.as_array().unwrap();
            [0, 1, 2].map(|k| o[k].as_float().unwrap())
        })
        .collect();
    let path = dir.path().join("homes.toml");
    std::fs::write(&path, toml::to_string(&t).unwrap()).unwrap();
    let out = dir.path().join("out");
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_skein"));
    c.args([
        "run",
        path.to_str().unwrap(),
        "--speedup",
        "5",
        "--out",
        out.to_str().unwrap(),
    ]);
    let (code, stdout) = common::finish(c, Duration::from_secs(150));
    assert_eq!(code, Some(0), "{stdout}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let settle = m["mu1_settle_1m_s"].as_f64().unwrap_or(f64::INFINITY);
    assert!(
        settle < 25.0,
        "μ1 < 1 m only after {settle} s of the mission\n{stdout}"
    );

    let frames = skein::bridge::tlog::frames(&std::fs::read(out.join("flight.tlog")).unwrap());
    // The origins the vehicles reported are the four homes: the test is what it says.
    let mut origins = BTreeMap::new();
    for (_, sysid, msg) in &frames {
        if let MavMessage::GPS_GLOBAL_ORIGIN(o) = msg {
            origins.insert(*sysid, local_m(o.latitude, o.longitude, o.altitude));
        }
    }
    assert_eq!(origins.len(), 4, "{origins:?}");
    for (k, home) in HOMES_M.iter().enumerate() {
        let o = origins[&(k as u8 + 1)];
        assert!(
            dist(o, *home) < 0.1,
            "vehicle {}: origin at {o:?}, home {home:?}",
            k + 1
        );
    }
    // The last setpoint the bridge sent, and each vehicle's global position just before:
    // the formation as the aircraft truly flew it.
    let last_setpoint_us = frames
        .iter()
        .filter(|(_, _, m)| matches!(m, MavMessage::SET_ATTITUDE_TARGET(_)))
        .map(|(t, _, _)| *t)
        .max()
        .unwrap();
    let mut truth: BTreeMap<u8, [f64; 3]> = BTreeMap::new();
    for (t, sysid, msg) in &frames {
        if let (true, MavMessage::GLOBAL_POSITION_INT(g)) = (*t <= last_setpoint_us, msg) {
            truth.insert(*sysid, local_m(g.lat, g.lon, g.alt));
        }
    }
    assert_eq!(truth.len(), 4, "{truth:?}");
    let mut worst = 0.0f64;
    for i in 0..4 {
        for j in i + 1..4 {
            let p = truth[&(i as u8 + 1)];
            let q = truth[&(j as u8 + 1)];
            let flown = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
            let meant = [
                offsets[i][0] - offsets[j][0],
                offsets[i][1] - offsets[j][1],
                offsets[i][2] - offsets[j][2],
            ];
            worst = worst.max(dist(flown, meant));
        }
    }
    eprintln!("origins {origins:?}; worst pair off its formation offset by {worst:.2} m");
    // Placed by their local frames alone, the pairs would be off by their homes' distances,
    // 300–700 m; the telemetry's own 20 ms of skew at the paper's speed is under 1.5 m.
    assert!(
        worst < 3.0,
        "pairs off their formation offsets by up to {worst} m\n{stdout}"
    );
}
