//! The mission suite (`tests/missions/*.toml`), flown as a user would: `skein run` against the
//! SITL over loopback MAVLink (and `skein sim` headless), each judged by its own
//! expectations. Then the proof that the expectations have teeth: with a mission's key
//! mechanism disabled, the same mission fails, naming the expectation.
//!
//! Flights share the two cores (and live timing is real), so they run one at a time.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::RwLock;
use std::time::Duration;

/// Live missions fly against the clock (at `--speedup 5`, a millisecond the machine spends
/// elsewhere is five of simulated link delay): they run alone, while the headless runs,
/// which only take CPU, may share it among themselves.
static CPU: RwLock<()> = RwLock::new(());

fn live_alone() -> std::sync::RwLockWriteGuard<'static, ()> {
    CPU.write().unwrap_or_else(|e| e.into_inner())
}

fn headless_shared() -> std::sync::RwLockReadGuard<'static, ()> {
    CPU.read().unwrap_or_else(|e| e.into_inner())
}

fn missions_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("missions")
}

/// Every mission file of the suite.
fn suite() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(missions_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    files
}

/// Mission `path` resolved (extends merged), with free loopback ports and no GCS link,
/// then `edit`; written into `dir`.
fn prepared(dir: &Path, path: &Path, edit: impl FnOnce(&mut toml::Table)) -> PathBuf {
    let (mut t, _) = skein::scenario::load_table(path, 0).unwrap();
    common::use_free_ports(&mut t, false);
    edit(&mut t);
    let out = dir.join(path.file_name().unwrap());
    std::fs::write(&out, toml::to_string(&t).unwrap()).unwrap();
    out
}

/// Runs `skein ARGS` to completion within `limit`; returns (exit code, stdout).
fn skein(args: &[&str], limit: Duration) -> (Option<i32>, String) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_skein"));
    c.arg("-q").args(args);
    common::finish(c, limit)
}

/// (text, passed, detail) of every expectation in `dir/metrics.json`.
fn expectations(dir: &Path) -> Vec<(String, bool, String)> {
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    m["expectations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["text"].as_str().unwrap().to_string(),
                e["passed"].as_bool().unwrap(),
                e["detail"].as_str().unwrap_or("").to_string(),
            )
        })
        .collect()
}

/// The suite has what the issue asks for, each with expectations of its own.
#[test]
fn the_suite_covers_the_required_missions() {
    let names: Vec<String> = suite()
        .iter()
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    for required in [
        "paper-backstepping",
        "paper-fault-tolerant",
        "six-v-ring",
        "six-line-complete",
        "eight-v-complete",
        "eight-line-ring",
        "shape-change",
        "vehicle-loss",
        "link-cut",
        "link-cut-reengage",
        "lossy-link",
        "thrust-fault-infeasible",
        "join-leave",
        "pilot-override",
        "reboot",
        "slot-swap",
        "head-on-pass",
        "join-occupied-slot",
        "gust-towards-neighbour",
    ] {
        assert!(names.iter().any(|n| n == required), "missing mission {required}");
    }
    for p in suite() {
        let s = skein::scenario::load(&p).unwrap_or_else(|e| panic!("{e}"));
        assert!(!s.expects.is_empty(), "{} expects nothing", p.display());
    }
}

/// Every mission passes headless too: the simulator carries out the same events.
#[test]
fn every_mission_passes_headless() {
    let _cpu = headless_shared();
    let tmp = tempfile::tempdir().unwrap();
    for p in suite().iter() {
        let out = tmp.path().join(p.file_stem().unwrap());
        let (code, stdout) = skein(
            &["sim", p.to_str().unwrap(), "--out", out.to_str().unwrap()],
            Duration::from_secs(120),
        );
        assert_eq!(code, Some(0), "{}:\n{stdout}", p.display());
        assert!(expectations(&out).iter().all(|e| e.1), "{}", p.display());
    }
}

/// Every mission passes against the SITL over loopback MAVLink, at 5× real time.
#[test]
fn every_mission_passes_against_the_sitl() {
    let _cpu = live_alone();
    let tmp = tempfile::tempdir().unwrap();
    let mut failures = Vec::new();
    for p in suite() {
        let file = prepared(tmp.path(), &p, |_| {});
        let out = tmp
            .path()
            .join(format!("out-{}", p.file_stem().unwrap().to_string_lossy()));
        let (code, stdout) = skein(
            &[
                "run",
                file.to_str().unwrap(),
                "--speedup",
                "5",
                "--out",
                out.to_str().unwrap(),
            ],
            Duration::from_secs(180),
        );
        if code != Some(0) {
            failures.push(format!("{} exited {code:?}:\n{stdout}", p.display()));
            continue;
        }
        let e = expectations(&out);
        // The built-in three (engaged, setpoints, guard) plus the mission's own.
        let own = skein::scenario::load(&p).unwrap().expects.len();
        assert_eq!(e.len(), own + 3, "{}", p.display());
        if let Some(bad) = e.iter().find(|e| !e.1) {
            failures.push(format!("{}: {bad:?}", p.display()));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Runs mission `name` headless with `edit` applied; returns its expectations.
fn headless_with(
    name: &str,
    edit: impl FnOnce(&mut toml::Table),
) -> (Option<i32>, Vec<(String, bool, String)>) {
    let tmp = tempfile::tempdir().unwrap();
    let file = prepared(tmp.path(), &missions_dir().join(format!("{name}.toml")), edit);
    let out = tmp.path().join("out");
    let (code, _) = skein(
        &["sim", file.to_str().unwrap(), "--out", out.to_str().unwrap()],
        Duration::from_secs(120),
    );
    (code, expectations(&out))
}

fn failed<'a>(e: &'a [(String, bool, String)], text: &str) -> &'a (String, bool, String) {
    let hit = e
        .iter()
        .find(|x| x.0.contains(text))
        .unwrap_or_else(|| panic!("no `{text}` in {e:?}"));
    assert!(!hit.1, "`{text}` should have failed: {hit:?}");
    hit
}

/// Allowing re-engagement makes the link-cut mission's "never taken back" fail.
#[test]
fn link_cut_fails_when_the_override_may_reengage() {
    let _cpu = headless_shared();
    let (code, e) = headless_with("link-cut", |t| {
        common::table(t, &["bridge"]).insert("reengage".into(), true.into());
    });
    assert_eq!(code, Some(1));
    let hit = failed(&e, "never external after the end of cut");
    assert!(hit.2.contains("external"), "{hit:?}");
}

/// Without information exchange (c_ij = 0) the fault-tolerant mission's μ2 bound fails.
#[test]
fn paper_fault_tolerant_fails_without_information_exchange() {
    let _cpu = headless_shared();
    let (code, e) = headless_with("paper-fault-tolerant", |t| {
        common::table(t, &["controller"]).insert("information_exchange".into(), false.into());
    });
    assert_eq!(code, Some(1));
    let hit = failed(&e, "μ2 below 1 m after 10 s");
    assert!(hit.2.contains("over"), "{hit:?}");
}

/// Without its thrust fault the infeasible mission is judged feasible and its vehicle
/// holds its slot: both of its expectations fail, so the finding is not decoration.
#[test]
fn the_infeasible_mission_fails_without_its_fault() {
    let _cpu = headless_shared();
    let (code, e) = headless_with("thrust-fault-infeasible", |t| {
        t.insert("event".into(), toml::Value::Array(Vec::new()));
    });
    assert_eq!(code, Some(1));
    failed(&e, "judged infeasible");
    failed(&e, "vehicle 2 error above 30 m");
}

/// Live, too: a pilot override that the bridge may take back fails "never external".
#[test]
fn pilot_override_fails_live_when_reengage_is_allowed() {
    let _cpu = live_alone();
    let tmp = tempfile::tempdir().unwrap();
    let file = prepared(tmp.path(), &missions_dir().join("pilot-override.toml"), |t| {
        common::table(t, &["bridge"]).insert("reengage".into(), true.into());
        common::table(t, &["scenario"]).insert("duration_s".into(), 35.0.into());
    });
    let out = tmp.path().join("out");
    let (code, stdout) = skein(
        &[
            "run",
            file.to_str().unwrap(),
            "--speedup",
            "5",
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(120),
    );
    assert_eq!(code, Some(1), "{stdout}");
    failed(
        &expectations(&out),
        "vehicle 2 never external after the start of pilot",
    );
}

/// The separation missions of issue #18: each flies opposite slots, reciprocal tracks, a
/// join or a push into conflict.
const SEPARATION: [&str; 4] = [
    "slot-swap",
    "head-on-pass",
    "join-occupied-slot",
    "gust-towards-neighbour",
];

fn filter_off(t: &mut toml::Table) {
    common::table(t, &["safety"]).insert("enabled".into(), false.into());
}

/// The closest approach `metrics.json` reports, and whether "separation above" passed.
fn separation_of(dir: &Path) -> (f64, bool) {
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("metrics.json")).unwrap()).unwrap();
    let closest = m["separation"]["closest_m"].as_f64().unwrap();
    let passed = expectations(dir)
        .iter()
        .find(|e| e.0.starts_with("separation above"))
        .map(|e| e.1)
        .unwrap();
    (closest, passed)
}

/// Flies every separation mission with the safety filter disabled, `skein ARGS FILE --out
/// OUT` (`sim`, or `run` against the SITL); those that pass closer than D_s must fail
/// their "separation above" expectation, and there must be at least three of them.
fn separation_fails_without_the_filter(args: &[&str]) {
    let mut below = Vec::new();
    for name in SEPARATION {
        let tmp = tempfile::tempdir().unwrap();
        let file = prepared(
            tmp.path(),
            &missions_dir().join(format!("{name}.toml")),
            filter_off,
        );
        let out = tmp.path().join("out");
        let mut all: Vec<&str> = args.to_vec();
        all.extend([file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        let (code, stdout) = skein(&all, Duration::from_secs(180));
        let (closest, passed) = separation_of(&out);
        if closest < 15.0 {
            assert!(
                !passed && code == Some(1),
                "{name}: {closest} m, yet passed:\n{stdout}"
            );
            below.push((name, closest));
        }
    }
    assert!(below.len() >= 3, "below D_s without the filter: {below:?}");
}

/// Headless, with the safety filter disabled, today's controller brings the vehicles
/// closer than D_s on the separation missions; with it, the same missions keep D_s
/// (`every_mission_passes_headless`).
#[test]
fn separation_missions_fail_headless_without_the_filter() {
    let _cpu = headless_shared();
    separation_fails_without_the_filter(&["sim"]);
}

/// Live, the same: `skein run` against the SITL, at 5× real time.
#[test]
fn separation_missions_fail_live_without_the_filter() {
    let _cpu = live_alone();
    separation_fails_without_the_filter(&["run", "--speedup", "5"]);
}

/// With no conflict the filter is inert bit for bit: the separation base (four vehicles
/// in their slots, no event) flies the same trace with the filter on and off.
#[test]
fn with_no_conflict_the_filter_changes_nothing() {
    let _cpu = headless_shared();
    let tmp = tempfile::tempdir().unwrap();
    let base = missions_dir().join("separation").join("in-slots.toml");
    let mut traces = Vec::new();
    for enabled in [true, false] {
        let dir = tmp.path().join(format!("{enabled}"));
        std::fs::create_dir_all(&dir).unwrap();
        let file = prepared(&dir, &base, |t| {
            common::table(t, &["safety"]).insert("enabled".into(), enabled.into());
        });
        let out = dir.join("out");
        let (code, stdout) = skein(
            &["sim", file.to_str().unwrap(), "--out", out.to_str().unwrap()],
            Duration::from_secs(120),
        );
        assert_eq!(code, Some(0), "{stdout}");
        let m: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
        assert_eq!(m["separation"]["active_steps"], 0, "{enabled}");
        traces.push(std::fs::read(out.join("trace.csv")).unwrap());
    }
    assert!(traces[0] == traces[1], "the traces differ");
}

/// A mission file with an unknown event kind, an event on a missing vehicle or an
/// expectation on an unknown metric is refused, naming the field.
#[test]
fn bad_missions_are_refused_with_the_field_named() {
    let tmp = tempfile::tempdir().unwrap();
    let base = common::config_path("paper-backstepping");
    let cases = [
        (
            "[[event]]\nkind = \"teleport\"\nat_s = 1.0\nvehicle = 1\n",
            "event[1].kind",
            "unknown event kind `teleport`",
        ),
        (
            "[[event]]\nkind = \"link_cut\"\nat_s = 1.0\nvehicle = 7\nduration_s = 2.0\n",
            "event[1].vehicle",
            "7 is not a vehicle",
        ),
        (
            "[[expect]]\nmetric = \"mu3\"\nbelow = 1.0\n",
            "expect[1].metric",
            "unknown metric `mu3`",
        ),
        (
            "[[event]]\nid = \"a\"\nkind = \"vehicle_loss\"\nat_s = 1.0\nvehicle = 2\n[[expect]]\nmode = \"hold\"\nvehicle = 2\nof = \"b\"\nwithin_s = 1.0\n",
            "expect[1].of",
            "`b` is not an event's id",
        ),
        (
            "[[event]]\nkind = \"link_cut\"\nat_s = 1.0\nvehicle = 2\nmode = \"hold\"\n",
            "event[1].mode",
            "not used by a `link_cut` event",
        ),
    ];
    for (k, (text, field, reason)) in cases.iter().enumerate() {
        let path = tmp.path().join(format!("bad{k}.toml"));
        std::fs::write(&path, format!("extends = {:?}\n{text}", base.to_str().unwrap())).unwrap();
        let err = skein::scenario::load(&path).unwrap_err();
        assert_eq!(err.field, *field, "{err}");
        assert!(err.reason.contains(reason), "{err}");
        assert!(err.to_string().contains(path.to_str().unwrap()), "{err}");
        // The CLI says it too, and exits 2.
        let (code, _) = skein(&["check", path.to_str().unwrap()], Duration::from_secs(30));
        assert_eq!(code, Some(2));
    }
}

/// The SITL and the headless simulator carry out a plant event identically: the same
/// compiled profile, evaluated at the same mission time.
#[test]
fn plant_events_compile_into_the_profiles_both_sides_evaluate() {
    let s = skein::scenario::load(&missions_dir().join("thrust-fault-infeasible.toml")).unwrap();
    let g = s.plant.effectiveness.bind_vehicle(2);
    assert_eq!(g.eval(19.99).x, 1.0);
    assert_eq!(g.eval(20.0).x, 0.5);
    assert_eq!(s.plant.effectiveness.bind_vehicle(1).eval(30.0).x, 1.0);
    // The SITL's vehicles carry the same profile; the director moves its t = 0 to mission
    // zero (tested live by every_mission_passes_against_the_sitl).
    assert_eq!(s.sitl_vehicles().len(), 4);
}
