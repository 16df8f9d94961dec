//! `skein sweep` as a user runs it: reproducible, shardable, and strict about its keys.

mod common;

use std::path::Path;
use std::process::{Command, Output};

fn skein() -> Command {
    Command::new(env!("CARGO_BIN_EXE_skein"))
}

fn config(name: &str) -> String {
    common::config_path(name).display().to_string()
}

const MASS: &str = "vehicle[*].mass_kg=1.5..2.5";

/// `skein sweep` of the paper scenario with `extra` arguments (3 s per run unless they
/// give a `--duration`).
fn sweep(out: &Path, extra: &[&str]) -> Output {
    let short = if extra.contains(&"--duration") {
        &[][..]
    } else {
        &["--duration", "3"][..]
    };
    let o = skein()
        .args(["sweep", &config("paper-backstepping"), "--out"])
        .arg(out)
        .args(short)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "sweep {extra:?} failed:\n{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn read(dir: &Path, file: &str) -> String {
    std::fs::read_to_string(dir.join(file)).unwrap_or_else(|e| panic!("{}/{file}: {e}", dir.display()))
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&read(dir, "summary.json")).unwrap()
}

/// The rows of runs.csv as maps from column to cell.
fn rows(dir: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let mut r = csv::Reader::from_path(dir.join("runs.csv")).unwrap();
    let header: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    r.records()
        .map(|rec| {
            header
                .iter()
                .cloned()
                .zip(rec.unwrap().iter().map(String::from))
                .collect()
        })
        .collect()
}

#[test]
fn same_seeds_give_identical_outputs_on_any_thread_count() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let args = ["--runs", "4", "--seed", "11", "--vary", MASS];
    sweep(a.path(), &[&args[..], &["--jobs", "1"]].concat());
    sweep(b.path(), &[&args[..], &["--jobs", "2"]].concat());
    assert_eq!(read(a.path(), "runs.csv"), read(b.path(), "runs.csv"));
    assert_eq!(read(a.path(), "summary.json"), read(b.path(), "summary.json"));
    let r = rows(a.path());
    assert_eq!(r.len(), 4);
    let seeds: std::collections::HashSet<&String> = r.iter().map(|r| &r["seed"]).collect();
    assert_eq!(seeds.len(), 4, "every run has its own seed");
    let s = summary(a.path());
    assert_eq!(s["sweep"]["base_seed"], 11);
    assert_eq!(s["runs_done"], 4);
    assert_eq!(s["sweep"]["columns"].as_array().unwrap().len(), 4);
}

#[test]
fn three_shards_merge_to_the_unsharded_sweep_byte_for_byte() {
    let root = tempfile::tempdir().unwrap();
    let dir = |name: &str| root.path().join(name);
    let args = [
        "--runs",
        "7",
        "--vary",
        MASS,
        "--vary",
        "controller.k1=0.15..0.25",
    ];
    let whole = sweep(&dir("whole"), &args);
    for i in 1..=3 {
        sweep(
            &dir(&format!("s{i}")),
            &[&args[..], &["--shard", &format!("{i}/3")]].concat(),
        );
    }
    assert_eq!(rows(&dir("s1")).len(), 3, "runs 0, 3, 6");
    assert_eq!(summary(&dir("s2"))["sweep"]["shard"]["index"], 2);

    let merge = |dirs: &[&str], out: &str| {
        let mut c = skein();
        c.args(["sweep", "--merge"]);
        for d in dirs {
            c.arg(dir(d));
        }
        c.arg("--out").arg(dir(out)).output().unwrap()
    };
    let merged = merge(&["s3", "s1", "s2"], "merged");
    assert!(
        merged.status.success(),
        "{}",
        String::from_utf8_lossy(&merged.stderr)
    );
    for file in ["runs.csv", "summary.json"] {
        assert_eq!(read(&dir("whole"), file), read(&dir("merged"), file), "{file}");
    }
    // The printed summaries agree too (up to the last line: timing vs "merged").
    let body = |o: &Output| {
        let s = String::from_utf8_lossy(&o.stdout).to_string();
        s.lines()
            .filter(|l| !l.contains(" runs in ") && !l.starts_with("merged "))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(body(&whole), body(&merged));

    let refused = |o: Output, needle: &str| {
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "expected `{needle}` in: {err}");
    };
    refused(merge(&["s1", "s2", "s1"], "dup"), "run 0 is in both");
    refused(
        merge(&["s1", "s2"], "missing"),
        "in none of the directories (runs 2, 5)",
    );
    sweep(
        &dir("other"),
        &["--runs", "7", "--vary", MASS, "--seed", "99", "--shard", "3/3"],
    );
    refused(merge(&["s1", "s2", "other"], "mixed"), "different sweeps");
}

#[test]
fn an_unknown_or_bad_vary_key_is_a_config_error_naming_it() {
    let out = tempfile::tempdir().unwrap();
    let run = |vary: &str| {
        skein()
            .args([
                "sweep",
                &config("paper-backstepping"),
                "--runs",
                "2",
                "--duration",
                "1",
            ])
            .args(["--vary", vary])
            .arg("--out")
            .arg(out.path())
            .output()
            .unwrap()
    };
    for (vary, needles) in [
        (
            "vehicle[*].mas_kg=1..2",
            &["--vary vehicle[*].mas_kg=1..2", "no key `mas_kg`", "mass_kg"][..],
        ),
        ("controler.k1=1..2", &["no key `controler` at the top level"][..]),
        ("vehicle[9].mass_kg=1..2", &["has 4 elements"][..]),
        ("vehicle[*].mass_kg=2..1", &["empty"][..]),
        // A value the scenario's validation refuses: named as validation names it.
        (
            "vehicle[*].mass_kg=-2..-1",
            &["vehicle[1].mass_kg", "must be > 0", "run 0"][..],
        ),
        (
            "controller.variant=backwards",
            &["controller.variant", "backwards"][..],
        ),
        ("scenario.seed=1..9", &["own seed"][..]),
    ] {
        let o = run(vary);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{vary}: {err}");
        for n in needles {
            assert!(err.contains(n), "{vary}: expected `{n}` in: {err}");
        }
    }
    assert!(
        !out.path().join("runs.csv").exists(),
        "nothing flies on a config error"
    );
}

#[test]
fn a_mass_variation_changes_the_settle_times() {
    let (plain, varied) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    // Long enough for μ1 to settle below 1 m: about 20 s with the paper's masses, 23–26 s
    // at 3–4 kg.
    sweep(plain.path(), &["--runs", "3", "--duration", "30"]);
    let heavy = [
        "--runs",
        "3",
        "--duration",
        "30",
        "--vary",
        "vehicle[*].mass_kg=3..4",
    ];
    sweep(varied.path(), &heavy);
    let (p, v) = (rows(plain.path()), rows(varied.path()));
    for (a, b) in p.iter().zip(&v) {
        assert_eq!(a["seed"], b["seed"], "same base seed, same run seeds");
        let mass: f64 = b["vehicle[2].mass_kg"].parse().unwrap();
        assert!((3.0..=4.0).contains(&mass), "{mass}");
        assert_ne!(a["mu1_final_m"], b["mu1_final_m"]);
        let settle =
            |r: &std::collections::HashMap<String, String>| -> f64 { r["mu1_settle_1m_s"].parse().unwrap() };
        assert!(settle(b) > settle(a) + 1.0, "{} vs {}", settle(a), settle(b));
    }
    // Different seeds alone (no variation) still give different runs: sensor noise.
    assert_ne!(p[0]["mu1_final_m"], p[1]["mu1_final_m"]);
    // The masses differ between runs and between vehicles.
    assert_ne!(v[0]["vehicle[1].mass_kg"], v[1]["vehicle[1].mass_kg"]);
    assert_ne!(v[0]["vehicle[1].mass_kg"], v[0]["vehicle[2].mass_kg"]);
}

/// Splits a printed command line into its words (single quotes only, as printed).
fn words(command: &str) -> Vec<String> {
    let (mut out, mut word, mut quoted, mut any) = (Vec::new(), String::new(), false, false);
    for c in command.chars() {
        match c {
            '\'' => {
                quoted = !quoted;
                any = true;
            }
            ' ' if !quoted => {
                if any {
                    out.push(std::mem::take(&mut word));
                }
                any = false;
            }
            c => {
                word.push(c);
                any = true;
            }
        }
    }
    if any {
        out.push(word);
    }
    out
}

#[test]
fn the_printed_command_reproduces_a_worst_case() {
    let out = tempfile::tempdir().unwrap();
    let o = sweep(
        out.path(),
        &[
            "--runs",
            "3",
            "--duration",
            "25",
            "--vary",
            MASS,
            "--vary",
            "controller.k1=0.15..0.25",
        ],
    );
    let s = summary(out.path());
    let case = &s["slowest_mu1_settle_1m"][0];
    let command = case["command"].as_str().unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains(command));
    let w = words(command);
    assert_eq!(w[..2], ["skein", "sim"]);
    assert!(w.contains(&"--set".to_string()) && w.iter().any(|a| a.starts_with("vehicle[3].mass_kg=")));
    let sim_out = tempfile::tempdir().unwrap();
    let sim = skein()
        .args(&w[1..])
        .arg("--out")
        .arg(sim_out.path())
        .output()
        .unwrap();
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    let m: serde_json::Value = serde_json::from_str(&read(sim_out.path(), "metrics.json")).unwrap();
    let row = rows(out.path())
        .into_iter()
        .find(|r| r["run"].parse::<u64>().ok() == case["run"].as_u64())
        .unwrap();
    assert_eq!(m["seed"].to_string(), row["seed"]);
    for key in [
        "mu1_final_m",
        "mu1_settle_1m_s",
        "saturated_until_s",
        "min_speed_mps",
    ] {
        let sim_value = m[key].as_f64().map_or(String::new(), |x| format!("{x}"));
        assert_eq!(sim_value, row[key], "{key}");
    }
}

#[test]
fn failed_runs_exit_1_unless_allowed_and_are_listed_with_their_command() {
    // The paper scenario with its divergence bound written out, so that it can be varied.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("bounded.toml");
    let text = std::fs::read_to_string(common::config_path("paper-backstepping")).unwrap();
    let text = text.replacen(
        "trace_rate_hz = 100.0",
        "trace_rate_hz = 100.0\ndivergence_bound_m = 1000.0",
        1,
    );
    std::fs::write(&file, text).unwrap();
    let run = |extra: &[&str]| {
        let out = dir.path().join(format!("out{}", extra.len()));
        let o = skein()
            .arg("sweep")
            .arg(&file)
            .args(["--runs", "3", "--duration", "1"])
            // μ1 starts at 63 m: a 10 m bound fails every run at once.
            .args(["--vary", "scenario.divergence_bound_m=10.0|2000.0"])
            .args(extra)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        (o, summary(&out), rows(&out))
    };
    let (o, s, r) = run(&[]);
    let failed = r.iter().filter(|r| r["failed"] == "true").count();
    assert!(failed > 0, "the seeds pick a 10 m bound at least once");
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(s["failed"], failed);
    assert_eq!(s["diverged"], failed);
    for row in &r {
        let small = row["scenario.divergence_bound_m"] == "10.0";
        assert_eq!(row["diverged"] == "true", small, "{row:?}");
    }
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("failed runs:") && stdout.contains("--set scenario.divergence_bound_m=10.0"),
        "{stdout}"
    );
    let (o, _, _) = run(&["--max-failures", "3"]);
    assert_eq!(o.status.code(), Some(0));
}
