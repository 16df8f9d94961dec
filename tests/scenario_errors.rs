//! Bad scenario files are rejected with the file, the field and the reason.

mod common;

use common::*;

fn rejects(edit: impl FnOnce(&mut toml::Table), field: &str, reason_has: &str) {
    let mut t = config_table("paper-fault-tolerant");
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
