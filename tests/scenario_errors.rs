//! Bad scenario files are rejected with the file, the field and the reason.

mod common;

use common::*;

fn rejects(edit: impl FnOnce(&mut toml::Table), field: &str, reason_has: &str) {
    rejects_file("paper-fault-tolerant", edit, field, reason_has);
}

fn rejects_file(name: &str, edit: impl FnOnce(&mut toml::Table), field: &str, reason_has: &str) {
    let mut t = config_table(name);
    edit(&mut t);
    let err = parse_table(&t, "bad.toml").expect_err("must be rejected");
    assert_eq!(err.file, "bad.toml");
    assert_eq!(err.field, field, "{err}");
    assert!(err.reason.contains(reason_has), "{err}");
    let shown = err.to_string();
    assert!(
        shown.starts_with("bad.toml: ") && shown.contains(field),
        "{shown}"
    );
}

fn weights(t: &mut toml::Table) -> &mut Vec<toml::Value> {
    table(t, &["graph"])
        .get_mut("weights")
        .unwrap()
        .as_array_mut()
        .unwrap()
}

fn set_weight(t: &mut toml::Table, i: usize, j: usize, w: f64) {
    weights(t)[i].as_array_mut().unwrap()[j] = w.into();
}

#[test]
fn asymmetric_graph_names_the_entry() {
    rejects(
        |t| set_weight(t, 0, 1, 1.1),
        "graph.weights",
        "[1][2] = 1.1 but [2][1] = 1.2",
    );
}

#[test]
fn negative_weight_names_the_entry() {
    rejects(
        |t| {
            set_weight(t, 2, 3, -0.8);
            set_weight(t, 3, 2, -0.8);
        },
        "graph.weights",
        "[3][4] = -0.8 is negative",
    );
}

#[test]
fn unknown_key_is_named() {
    rejects(
        |t| {
            table(t, &["controller"]).insert("k4".into(), 1.0.into());
        },
        "controller.k4",
        "unknown field `k4`",
    );
    rejects(
        |t| {
            table(t, &["plant", "noise"]).insert("pos_sigma".into(), 1.0.into());
        },
        "plant.noise.pos_sigma",
        "unknown field `pos_sigma`",
    );
    // Serde's own errors count vehicles from 1 too, like every other message.
    rejects(
        |t| {
            vehicles(t)[0]
                .as_table_mut()
                .unwrap()
                .insert("mass".into(), 1.0.into());
        },
        "vehicle[1].mass",
        "unknown field `mass`",
    );
}

#[test]
fn vehicle_count_must_match_offsets() {
    rejects(
        |t| {
            vehicles(t).pop();
        },
        "formation.offsets_m",
        "has 4 offsets but there are 3",
    );
}

#[test]
fn nan_gain_is_named() {
    rejects(
        |t| {
            table(t, &["controller"]).insert("k3".into(), f64::NAN.into());
        },
        "controller.k3",
        "not a finite number",
    );
}

#[test]
fn zero_mass_is_named() {
    rejects(
        |t| {
            vehicles(t)[1]
                .as_table_mut()
                .unwrap()
                .insert("mass_kg".into(), 0.0.into());
        },
        "vehicle[2].mass_kg",
        "must be > 0",
    );
}

#[test]
fn unreadable_expression_is_named() {
    rejects(
        |t| {
            let exprs = toml::Value::Array(vec!["0".into(), "2*i*cos(0.2*t) +".into(), "0".into()]);
            table(t, &["plant"]).insert("disturbance".into(), exprs);
        },
        "plant.disturbance[1]",
        "cannot read expression",
    );
    rejects(
        |t| {
            let exprs = toml::Value::Array(vec!["1".into(), "1 - 0.1*x".into(), "1".into()]);
            table(t, &["plant"]).insert("effectiveness".into(), exprs);
        },
        "plant.effectiveness[1]",
        "unknown variable `x`",
    );
    rejects(
        |t| {
            table(t, &["plant"]).insert("effectiveness".into(), "papr".into());
        },
        "plant.effectiveness",
        "unknown preset `papr`",
    );
}

#[test]
fn effectiveness_outside_unit_interval_is_rejected() {
    rejects(
        |t| {
            let exprs = toml::Value::Array(vec!["1".into(), "if(t > 30, 0, 1)".into(), "1".into()]);
            table(t, &["plant"]).insert("effectiveness".into(), exprs);
        },
        "plant.effectiveness[1]",
        "0 < δ ≤ 1",
    );
}

#[test]
fn syntax_errors_give_the_line() {
    let err = skein::scenario::parse("[scenario]\nname = \"x\"\nduration_s = \n", "broken.toml").unwrap_err();
    assert_eq!(err.file, "broken.toml");
    assert!(err.reason.contains("line 3"), "{err}");
}

#[test]
fn missing_file_is_a_clear_error() {
    let err = skein::scenario::load(std::path::Path::new("/nonexistent/x.toml")).unwrap_err();
    assert!(
        err.to_string().contains("/nonexistent/x.toml: cannot read"),
        "{err}"
    );
}

#[test]
fn every_shipped_config_is_valid() {
    for entry in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/configs")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            skein::scenario::load(&path).unwrap_or_else(|e| panic!("{e}"));
        }
    }
}

/// Replaces `[trajectory]` by the TOML table `text`.
fn set_trajectory(t: &mut toml::Table, text: &str) {
    t.insert("trajectory".into(), toml::Value::Table(text.parse().unwrap()));
}

/// Four waypoints at 100 m/s with 600 m turns: a left turn at waypoint 2 that holds
/// 100/600 rad/s (59.5° of bank) and a 20° right turn at waypoint 3.
const TIGHT_WAYPOINTS: &str = r#"
kind = "waypoints"
waypoints = [[0, 0, 500], [0, 5000, 500], [5000, 5000, 500], [9698.46, 6710.10, 500]]
speed_mps = 100.0
turn_radius_m = 600.0
"#;

#[test]
fn trajectory_kinds_load() {
    for text in [
        TIGHT_WAYPOINTS,
        "kind = \"waypoints\"\nwaypoints = [[0, 0, 500], [0, 10000, 520], [10000, 10000, 600], [10000, 0, 500]]\nspeed_mps = 100.0\nloop = true",
        "kind = \"climb\"\nstart_m = [0, 0, 500]\nheading_deg = 90\nspeed_mps = 100\nend_altitude_m = 650\nclimb_rate_mps = 4",
        "kind = \"circle\"\ncentre_m = [0, 0, 500]\nradius_m = 2000\nspeed_mps = 100",
    ] {
        let mut t = config_table("paper-fault-tolerant");
        set_trajectory(&mut t, text);
        let s = parse_table(&t, "ok.toml").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(s.trajectory.sample(0.0).vel_neu_mps.norm().round(), 100.0);
    }
}

#[test]
fn bad_waypoint_names_the_waypoint() {
    rejects(
        |t| {
            set_trajectory(
                t,
                "kind = \"waypoints\"\nwaypoints = [[0, 0, 500], [0, 0, 600]]\nspeed_mps = 100.0",
            )
        },
        "trajectory.waypoints[2]",
        "same horizontal position as waypoints[1]",
    );
    rejects(
        |t| {
            set_trajectory(
                t,
                "kind = \"waypoints\"\nwaypoints = [[0, 0, 500], [0, 1000, 500]]\nspeed_mps = 100.0\nturn_radius = 5.0",
            )
        },
        "trajectory",
        "unknown field `turn_radius`",
    );
}

#[test]
fn too_fast_line_is_rejected_with_the_thrust_it_needs() {
    rejects(
        |t| {
            set_trajectory(
                t,
                "kind = \"line\"\nstart_m = [0.0, 0.0, 500.0]\nvelocity_mps = [0.0, 140.0, 0.0]",
            )
        },
        "trajectory",
        "the thrust needed at 140.0 m/s is 328.9 N",
    );
}

#[test]
fn too_tight_turn_is_rejected_naming_its_waypoint() {
    rejects(
        |t| {
            set_trajectory(t, TIGHT_WAYPOINTS);
            table(t, &["limits"]).insert("max_bank_deg".into(), 45.0.into());
        },
        "trajectory.waypoints[2]",
        "the turn needs 59.5° of bank at 100.0 m/s; the airframe allows 45.0° (limits.max_bank_deg) \
         (raise the turn radius to ≥ 1019 m)",
    );
}

#[test]
fn check_trajectory_false_flies_an_infeasible_path() {
    let mut t = config_table("paper-fault-tolerant");
    set_trajectory(&mut t, TIGHT_WAYPOINTS);
    table(&mut t, &["limits"]).insert("max_bank_deg".into(), 45.0.into());
    table(&mut t, &["limits"]).insert("check_trajectory".into(), false.into());
    let s = parse_table(&t, "x.toml").unwrap();
    // The check itself still says why. Bank does not depend on mass, and every slot flies the
    // centre's ṗ and p̈, so the first vehicle is named.
    let problems = s.check_trajectory(&s.trajectory, 1.0).unwrap_err();
    assert!(
        problems[0]
            .to_string()
            .contains("near waypoints[2], vehicle 1 (2.00 kg): the turn needs"),
        "{}",
        problems[0]
    );
}

/// The mission engineer's question: does a lasting 50 % thrust loss leave 100 m/s cruise
/// flyable within y0 = 300 N? It does not: 168 N are needed, 150 N are left.
#[test]
fn lasting_thrust_fault_makes_papers_cruise_infeasible() {
    let s = load("paper-fault-tolerant");
    s.check_trajectory(&s.trajectory, 1.0).unwrap();
    let problems = s.check_trajectory(&s.trajectory, 0.5).unwrap_err();
    assert_eq!(problems.len(), 1, "{problems:?}");
    let text = problems[0].to_string();
    assert!(
        text.contains("the thrust needed at 100.0 m/s is 167.8 N") && text.contains("> available 150.0 N"),
        "{text}"
    );
    assert!(
        text.contains("fastest sustainable level speed is 94.5 m/s"),
        "{text}"
    );
    // The heaviest vehicle (its estimate 2.2 kg) is named: it needs the most induced drag.
    assert!(text.contains("vehicle 3 (2.20 kg)"), "{text}");
}

/// A thrust table as TOML: throttle points, airspeeds, and one row per airspeed.
fn thrust_curve(rows: &[&[f64]]) -> toml::Value {
    let mut c = toml::Table::new();
    c.insert("throttle".into(), vec![0.0, 0.5, 1.0].into());
    let speeds: Vec<f64> = (0..rows.len()).map(|j| 20.0 + 10.0 * j as f64).collect();
    c.insert("airspeed_mps".into(), speeds.into());
    c.insert(
        "thrust_n".into(),
        rows.iter()
            .map(|r| toml::Value::from(r.to_vec()))
            .collect::<Vec<_>>()
            .into(),
    );
    c.into()
}

#[test]
fn a_thrust_curve_that_falls_with_throttle_is_refused() {
    rejects(
        |t| {
            table(t, &["limits"]).insert(
                "thrust_curve".into(),
                thrust_curve(&[&[0.0, 150.0, 300.0], &[0.0, 200.0, 120.0]]),
            );
        },
        "limits.thrust_curve",
        "row 2 (airspeed 30 m/s) is not monotonic in throttle",
    );
}

#[test]
fn a_negative_lift_slope_is_refused() {
    rejects(
        |t| {
            table(t, &["limits"]).insert("cl_alpha_per_rad".into(), (-4.9).into());
        },
        "limits.cl_alpha_per_rad",
        "",
    );
}

#[test]
fn lift_at_zero_alpha_beyond_the_stall_is_refused() {
    rejects(
        |t| {
            table(t, &["limits"]).insert("cl0".into(), 1.6.into());
        },
        "limits.cl0",
        "below the stall C_L (1.4)",
    );
}

#[test]
fn a_negative_lift_floor_is_refused() {
    rejects(
        |t| {
            table(t, &["limits"]).insert("min_lift_n".into(), (-3.0).into());
        },
        "limits.min_lift_n",
        "must be ≥ 0",
    );
}

#[test]
fn the_paper_plant_has_no_lift_curve_of_its_own() {
    rejects(
        |t| {
            table(t, &["plant", "airframe"]).insert("cl0".into(), 0.28.into());
        },
        "plant.airframe.cl0",
        "only the airframe plant",
    );
}

#[test]
fn the_airframe_plant_checks_its_own_thrust_table() {
    rejects(
        |t| {
            table(t, &["plant"]).insert("model".into(), "airframe".into());
            table(t, &["plant", "airframe"])
                .insert("thrust_curve".into(), thrust_curve(&[&[0.0, 300.0, 200.0]]));
        },
        "plant.airframe.thrust_curve",
        "not monotonic in throttle",
    );
}

#[test]
fn a_trim_whose_thrust_gain_range_misses_one_is_refused() {
    rejects(
        |t| {
            table(t, &["limits", "trim"]).insert(
                "thrust_gain".into(),
                toml::Value::Array(vec![2.0.into(), 3.0.into()]),
            );
        },
        "limits.trim.thrust_gain",
        "must hold 1",
    );
}

#[test]
fn a_trim_with_a_zero_time_constant_is_refused() {
    rejects(
        |t| {
            table(t, &["limits", "trim"]).insert("lift_tau_s".into(), 0.0.into());
        },
        "limits.trim.lift_tau_s",
        "",
    );
}

#[test]
fn per_axis_gains_on_controller_26_are_refused() {
    rejects_file(
        "paper-fault-tolerant",
        |t| {
            table(t, &["controller"]).insert(
                "k3_axes".into(),
                toml::Value::Array(vec![10.0.into(), 150.0.into(), 150.0.into()]),
            );
        },
        "controller.k3_axes",
        "controller (20)",
    );
}

#[test]
fn a_zero_per_axis_gain_is_refused() {
    rejects_file(
        "paper-backstepping",
        |t| {
            table(t, &["controller"]).insert(
                "k2_axes".into(),
                toml::Value::Array(vec![1.0.into(), 0.0.into(), 8.0.into()]),
            );
        },
        "controller.k2_axes[1]",
        "",
    );
}

/// Issue #16 §3, found by mutating a shipped config: a day is the longest run, and
/// `duration_s = 1e12` is refused before anything loops over it (it made `check` hang).
#[test]
fn an_absurd_duration_is_refused_before_any_work() {
    let started = std::time::Instant::now();
    rejects(
        |t| {
            table(t, &["scenario"]).insert("duration_s".into(), 1e12.into());
        },
        "scenario.duration_s",
        "beyond 86400 s",
    );
    assert!(started.elapsed() < std::time::Duration::from_secs(5));
}

/// `plant_rate_hz = 1e308` passed validation, and `sim` never ended.
#[test]
fn an_absurd_rate_is_refused() {
    rejects(
        |t| {
            table(t, &["scenario"]).insert("plant_rate_hz".into(), 1e308.into());
        },
        "scenario.plant_rate_hz",
        "beyond 100000 Hz",
    );
}

/// Each field in range, but together more plant steps than a run may take.
#[test]
fn the_work_a_run_implies_is_bounded_as_a_whole() {
    rejects(
        |t| {
            let s = table(t, &["scenario"]);
            s.insert("duration_s".into(), 86_400.0.into());
            s.insert("plant_rate_hz".into(), 100_000.0.into());
            s.insert("control_rate_hz".into(), 50.0.into());
        },
        "scenario.plant_rate_hz",
        "plant steps, over the budget",
    );
}

#[test]
fn an_hour_bounds_the_bridges_timeouts() {
    rejects(
        |t| {
            table(t, &["bridge"]).insert("shutdown_timeout_s".into(), 1e9.into());
        },
        "bridge.shutdown_timeout_s",
        "beyond 3600 s",
    );
}

/// `[safety]`: each bad setting is refused with its field and why.
#[test]
fn bad_safety_settings_are_named() {
    let safety = |t: &mut toml::Table, pairs: &[(&str, toml::Value)]| {
        let s = table(t, &["safety"]);
        for (k, v) in pairs {
            s.insert(k.to_string(), v.clone());
        }
    };
    rejects(
        |t| safety(t, &[("gamma", 1e-3.into())]),
        "safety.min_separation_m",
        "missing",
    );
    rejects(
        |t| safety(t, &[("min_separation_m", (-1.0).into())]),
        "safety.min_separation_m",
        "must be > 0",
    );
    rejects(
        |t| safety(t, &[("min_separation_m", 10.0.into()), ("gamma", 0.0.into())]),
        "safety.gamma",
        "must be > 0",
    );
    rejects(
        |t| safety(t, &[("min_separation_m", 50.0.into()), ("range_m", 40.0.into())]),
        "safety.range_m",
        "beyond min_separation_m",
    );
    rejects(
        |t| {
            safety(
                t,
                &[("min_separation_m", 10.0.into()), ("max_age_s", f64::NAN.into())],
            )
        },
        "safety.max_age_s",
        "not a finite number",
    );
    rejects(
        |t| safety(t, &[("min_separation_m", 10.0.into()), ("radius_m", 3.0.into())]),
        "safety.radius_m",
        "unknown field",
    );
}

/// Vehicles without a `connection` listen where PX4 SITL sends: 14540 + instance, and
/// 14549 for every instance above 9 (`px4-rc.mavlink`), sharing that one link by sysid.
#[test]
fn default_connections_follow_px4_sitl_ports_above_instance_nine() {
    let s = edited("paper-backstepping", |t| {
        for (v, sysid) in vehicles(t).iter_mut().zip([3, 11, 12, 40]) {
            let v = v.as_table_mut().unwrap();
            v.remove("connection");
            v.remove("sitl_connection");
            v.insert("sysid".into(), toml::Value::Integer(sysid));
        }
    });
    let ports: Vec<String> = s.vehicles.iter().map(|v| v.connection.to_string()).collect();
    assert_eq!(
        ports,
        [
            "udpin:0.0.0.0:14542",
            "udpin:0.0.0.0:14549",
            "udpin:0.0.0.0:14549",
            "udpin:0.0.0.0:14549"
        ]
    );
}

/// Vehicles from different homes need the mission frame's origin said, and it must be on
/// the globe.
#[test]
fn homes_apart_need_a_mission_origin_on_the_globe() {
    rejects_file(
        "paper-backstepping",
        |t| {
            vehicles(t)[2].as_table_mut().unwrap().insert(
                "home_m".into(),
                toml::Value::Array(vec![300.0.into(), 0.0.into(), 0.0.into()]),
            );
        },
        "vehicle[2].home_m",
        "[bridge] origin",
    );
    rejects_file(
        "paper-backstepping",
        |t| {
            table(t, &["bridge"]).insert(
                "origin".into(),
                toml::Value::Array(vec![95.0.into(), 8.0.into(), 400.0.into()]),
            );
        },
        "bridge.origin",
        "latitude",
    );
    rejects_file(
        "paper-backstepping",
        |t| {
            table(t, &["bridge"]).insert("frame".into(), "global".into());
        },
        "bridge.frame",
        "shared_local",
    );
}
