//! Issue #31: Skein flies real autopilots. Four real PX4 SIH airplanes (PX4 main 02e73e3b,
//! airframe 10041) and four real ArduPlane 4.5.7 SITL aircraft are started, taken off and
//! spaced along the runway heading by `tests/interop/autopilots.py` (a ground station on
//! each instance's own GCS link), then handed to `skein fly` on their offboard links during
//! the climb-out. The ground station watches them throughout: modes, heights, airspeeds,
//! bank, rudder, the fleet's closest approach.
//!
//! The builds are found through `SKEIN_PX4_SITL` (the `px4` binary of a `px4_sitl_default`
//! build with SIH; `etc/` beside its `bin/`) and `SKEIN_ARDUPLANE_SITL` (the `arduplane`
//! SITL binary, `plane.parm` beside it). `../shared/autopilots/install.sh DEST` unpacks ours;
//! a user points them at their own build. Without them the tests say so in one line and
//! pass; `SKEIN_REQUIRE_AUTOPILOTS=1` (set by `.ci/run`) makes them mandatory.
//!
//! Loopback only: PX4 instances 0–3 (UDP 18570+i for the ground station, 14580+i → 14540+i
//! for Skein), ArduPlane instances 0–3 (TCP 5760+10i and 5762+10i). Every wait is bounded.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

mod common;

/// The build named by `var`, or `None` (with the one line saying how to give it) when it is
/// not set and not required.
fn build(var: &str, what: &str) -> Option<PathBuf> {
    let required = std::env::var_os("SKEIN_REQUIRE_AUTOPILOTS").is_some_and(|v| v == "1");
    match std::env::var_os(var).filter(|v| !v.is_empty()) {
        Some(p) => {
            let p = PathBuf::from(p);
            assert!(p.is_file(), "{var}={} is not a file", p.display());
            Some(p)
        }
        None if required => panic!("SKEIN_REQUIRE_AUTOPILOTS=1 but {var} is not set ({what})"),
        None => {
            eprintln!(
                "skipped: no real {what}; set {var}=/path/to/it (../shared/autopilots/install.sh DEST unpacks ours, or use your own build)"
            );
            None
        }
    }
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

fn num(v: &serde_json::Value, key: &str) -> f64 {
    v[key].as_f64().unwrap_or_else(|| panic!("{key} in {v}"))
}

/// The ground station's stdout, line by line, on a thread: reading it never blocks a wait.
fn lines_of(out: ChildStdout) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

/// What one flight left: the bridge's metrics.json, the ground station's lines, and the
/// text of both for a failure's message.
struct Flight {
    duration_s: f64,
    /// `Null` when `skein fly` was killed before it could write one.
    metrics: serde_json::Value,
    vehicles: BTreeMap<u64, serde_json::Value>,
    fleet: serde_json::Value,
    fly_ok: bool,
    /// The ground station's "ready" line.
    ready: serde_json::Value,
    context: String,
}

struct Fleet<'a> {
    autopilot: &'a str,
    bin: &'a Path,
    /// The scenario, from the crate's root.
    scenario: &'a str,
    harness: &'a [&'a str],
    /// Each aircraft's home, NEU m from the harness's shared `--home` (empty: all there);
    /// with homes, the formation is [`abreast`] of them.
    homes_m: &'a [[f64; 3]],
    /// The formation to fly instead of the scenario's (with `homes_m`).
    formation: Option<Vec<[f64; 3]>>,
    /// More arguments for `skein fly`.
    fly_args: &'a [&'a str],
    /// SIGKILL `skein fly` this long after it starts (and mark the instant for the
    /// ground station), instead of letting it end the mission.
    kill_after_s: Option<f64>,
}

/// Line abreast at the homes' east offsets, spaced along track as the takeoffs were
/// (`spacing_m` apart, the first ahead): the formation the fleet is nearly in as it
/// climbs out from homes side by side, so the flight judges the frame, not a long join.
fn abreast(homes_m: &[[f64; 3]], spacing_m: f64) -> Vec<[f64; 3]> {
    let mean_e = homes_m.iter().map(|h| h[1]).sum::<f64>() / homes_m.len() as f64;
    let mid = (homes_m.len() as f64 - 1.0) / 2.0;
    homes_m
        .iter()
        .enumerate()
        .map(|(k, h)| [(mid - k as f64) * spacing_m, h[1] - mean_e, 0.0])
        .collect()
}

impl<'a> Fleet<'a> {
    /// The fleet as the scenario has it: one home, its own formation, flown to the end.
    fn standard(autopilot: &'a str, bin: &'a Path, scenario: &'a str, harness: &'a [&'a str]) -> Self {
        Self {
            autopilot,
            bin,
            scenario,
            harness,
            homes_m: &[],
            formation: None,
            fly_args: &[],
            kill_after_s: None,
        }
    }
}

/// One fleet at a time: eight autopilots and two bridges on two cores would fly neither
/// fleet as it flies alone.
static ONE_FLEET: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn fly(fleet: &Fleet, dir: &Path) -> Flight {
    let _alone = ONE_FLEET.lock().unwrap_or_else(|e| e.into_inner());
    let template = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(fleet.scenario);
    let python = common::interop_python("pymavlink", "pymavlink==2.4.50");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/interop/autopilots.py");
    let work = dir.join("autopilots");
    let gcs_log = dir.join("gcs.log");
    let homes: Vec<String> = fleet
        .homes_m
        .iter()
        .map(|h| format!("{},{},{}", h[0], h[1], h[2]))
        .collect();
    let mut gcs_command = Command::new(python);
    gcs_command
        .arg(&script)
        .args(["--autopilot", fleet.autopilot, "--bin"])
        .arg(fleet.bin)
        .arg("--work")
        .arg(&work)
        .args(fleet.harness);
    if !homes.is_empty() {
        gcs_command.arg(format!("--home-offsets-m={}", homes.join(";")));
    }
    let mut gcs: Child = gcs_command
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(File::create(&gcs_log).unwrap())
        .spawn()
        .unwrap();
    let lines = lines_of(gcs.stdout.take().unwrap());
    let mut seen = Vec::new();
    let start = Instant::now();
    // Boot, EKF settling, takeoff and climb-out: bounded by the ground station's own
    // --timeout-s, and here.
    let ready = loop {
        match lines.recv_timeout(Duration::from_secs(1)) {
            Ok(l) => {
                let done = l.contains("\"ready\"") || l.starts_with("FAIL");
                seen.push(l);
                if done {
                    break seen.last().unwrap().contains("\"ready\"");
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) if start.elapsed() < Duration::from_secs(300) => {}
            Err(_) => break false,
        }
    };
    if !ready {
        let _ = gcs.kill();
        let _ = gcs.wait();
        panic!(
            "the {} fleet never got airborne:\n{}\n{}",
            fleet.autopilot,
            seen.join("\n"),
            read(&gcs_log)
        );
    }
    eprintln!(
        "{} fleet airborne after {:.0} s: {}",
        fleet.autopilot,
        start.elapsed().as_secs_f64(),
        seen.join(" | ")
    );
    let handed: serde_json::Value = serde_json::from_str(seen.last().unwrap()).unwrap();
    let scenario = centred(&template, &handed, dir, fleet.formation.as_deref());

    let out = dir.join("out");
    let fly_log = dir.join("fly.log");
    let mut fly = Command::new(env!("CARGO_BIN_EXE_skein"))
        .args(["fly", scenario.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .args(fleet.fly_args)
        .stdout(File::create(&fly_log).unwrap())
        .stderr(Stdio::from(File::create(dir.join("fly.err")).unwrap()))
        .spawn()
        .unwrap();
    let t: toml::Table = read(&scenario).parse().unwrap();
    let duration_s = t["scenario"]["duration_s"].as_float().unwrap();
    let limit = fleet.kill_after_s.unwrap_or(duration_s + 90.0);
    let status = common::wait_within(
        &mut fly,
        Duration::from_secs_f64(limit),
        Duration::from_millis(200),
        || gcs.try_wait().unwrap().is_none(),
    );
    if fleet.kill_after_s.is_some() {
        assert!(
            status.is_none(),
            "skein fly ended before it was to be killed: {status:?}"
        );
        // `Child::kill` is SIGKILL: no hold command, no goodbye; the ground station marks
        // the instant and watches what each aircraft does on its own.
        fly.kill().unwrap();
        let _ = fly.wait();
        use std::io::Write;
        let _ = writeln!(gcs.stdin.as_mut().unwrap(), "mark");
        std::thread::sleep(Duration::from_secs(8));
    }
    // A few seconds more of watching: what each aircraft does once Skein lets go.
    std::thread::sleep(Duration::from_secs(4));
    drop(gcs.stdin.take());
    let gcs_status = common::wait_within(
        &mut gcs,
        Duration::from_secs(30),
        Duration::from_millis(100),
        || true,
    );
    let rest: Vec<String> = lines.try_iter().collect();
    seen.extend(rest);
    let context = format!(
        "skein fly ({status:?}):\n{}\n{}\nground station ({gcs_status:?}):\n{}\n{}",
        read(&fly_log),
        read(&dir.join("fly.err"))
            .lines()
            .rev()
            .take(40)
            .collect::<Vec<_>>()
            .join("\n"),
        seen.join("\n"),
        read(&gcs_log)
    );
    assert!(
        gcs_status.is_some_and(|s| s.success()),
        "the ground station failed\n{context}"
    );
    let json: Vec<serde_json::Value> = seen.iter().filter_map(|l| serde_json::from_str(l).ok()).collect();
    let vehicles = json
        .iter()
        .filter(|v| v["kind"] == "vehicle")
        .map(|v| (v["sysid"].as_u64().unwrap(), v.clone()))
        .collect();
    let fleet_line = json
        .iter()
        .find(|v| v["kind"] == "fleet")
        .cloned()
        .unwrap_or_default();
    let metrics = if fleet.kill_after_s.is_some() {
        serde_json::Value::Null
    } else {
        serde_json::from_str(&read(&out.join("metrics.json")))
            .unwrap_or_else(|e| panic!("metrics.json: {e}\n{context}"))
    };
    Flight {
        duration_s,
        metrics,
        vehicles,
        fleet: fleet_line,
        fly_ok: status.is_some_and(|s| s.success()),
        ready: handed.clone(),
        context,
    }
}

/// How long after the ground station's "ready" the formation's centre sets off, s: the
/// bridge's start, discovery and engagement (about 1.5 s measured), rounded up.
const HANDOVER_LEAD_S: f64 = 2.0;

/// `scenario` with its line trajectory starting where the fleet was handed over: the
/// horizontal centroid of the aircraft as the ground station saw them at "ready", moved
/// on for [`HANDOVER_LEAD_S`], at the scenario's own height and speed along the fleet's mean
/// course then (a takeoff does not hold the runway heading exactly); and
/// each vehicle's initial state (what the rehearsal flies from) the one it was handed over
/// in. The harness's takeoff decides where the fleet is; the formation is built around it,
/// as an operator would place it after a takeoff.
fn centred(
    scenario: &Path,
    ready: &serde_json::Value,
    dir: &Path,
    formation: Option<&[[f64; 3]]>,
) -> PathBuf {
    let mut t: toml::Table = read(scenario).parse().unwrap();
    // Aircraft from several homes: the mission frame is the harness's shared home, where
    // its positions are measured from; and the formation is the one given.
    if let Some(offsets) = formation {
        let home: Vec<f64> = ready["home"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        t.entry("bridge")
            .or_insert_with(|| toml::Table::new().into())
            .as_table_mut()
            .unwrap()
            .insert("origin".into(), home.into());
        t["formation"].as_table_mut().unwrap().insert(
            "offsets_m".into(),
            offsets.iter().map(|o| o.to_vec()).collect::<Vec<_>>().into(),
        );
    }
    let traj = t["trajectory"].as_table_mut().unwrap();
    let v: Vec<f64> = traj["velocity_mps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_float().unwrap())
        .collect();
    let up = traj["start_m"][2].as_float().unwrap();
    let vehicles = ready["vehicles"].as_array().unwrap();
    let mean = |axis: usize| {
        vehicles
            .iter()
            .map(|p| p["pos_neu_m"][axis].as_f64().unwrap())
            .sum::<f64>()
            / vehicles.len() as f64
    };
    // Along the fleet's mean course at handover, at the scenario's speed.
    let course = |axis: usize| {
        vehicles
            .iter()
            .map(|p| p["vel_neu_mps"][axis].as_f64().unwrap())
            .sum::<f64>()
            / vehicles.len() as f64
    };
    let (n, e) = (course(0), course(1));
    let speed = v[0].hypot(v[1]);
    let v = [speed * n / n.hypot(e), speed * e / n.hypot(e), v[2]];
    let start = [
        mean(0) + v[0] * HANDOVER_LEAD_S,
        mean(1) + v[1] * HANDOVER_LEAD_S,
        up,
    ];
    traj.insert(
        "start_m".into(),
        toml::Value::Array(start.iter().map(|&x| x.into()).collect()),
    );
    traj.insert(
        "velocity_mps".into(),
        toml::Value::Array(v.iter().map(|&x| x.into()).collect()),
    );
    for (v, seen) in t["vehicle"].as_array_mut().unwrap().iter_mut().zip(vehicles) {
        let v = v.as_table_mut().unwrap();
        v.insert(
            "pos_m".into(),
            seen["pos_neu_m"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect::<Vec<_>>()
                .into(),
        );
        v.insert(
            "vel_mps".into(),
            seen["vel_neu_mps"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect::<Vec<_>>()
                .into(),
        );
    }
    let out = dir.join("scenario.toml");
    std::fs::write(&out, toml::to_string(&t).unwrap()).unwrap();
    eprintln!("formation centre at handover: {start:?}, velocity {v:?}");
    out
}

/// The formation as the ground station saw it fly, from each aircraft's own
/// GLOBAL_POSITION_INT (which the bridge never reads), the last instant all four were
/// under Skein: the worst pair's horizontal distance from its formation offset, and the
/// worst vertical one, m. (The bridge's formation error compares distances, which at
/// 200 m of spacing hide a height error: 24 m of it lengthens a pair by 1.4 m.)
fn flown_formation_error_m(f: &Flight, offsets: &[[f64; 3]]) -> (f64, f64) {
    let snapshot = f.fleet["formation_snapshot"]
        .as_array()
        .unwrap_or_else(|| panic!("no formation snapshot in {}\n{}", f.fleet, f.context));
    let pos: Vec<[f64; 3]> = snapshot
        .iter()
        .map(|v| {
            let p = v["pos_neu_m"].as_array().unwrap();
            [0, 1, 2].map(|k| p[k].as_f64().unwrap())
        })
        .collect();
    let (mut horizontal, mut vertical) = (0.0f64, 0.0f64);
    for i in 0..pos.len() {
        for j in i + 1..pos.len() {
            let d = |a: usize| (pos[i][a] - pos[j][a]) - (offsets[i][a] - offsets[j][a]);
            horizontal = horizontal.max(d(0).hypot(d(1)));
            vertical = vertical.max(d(2).abs());
        }
    }
    (horizontal, vertical)
}

/// The frame itself, from the bridge's tlog: every LOCAL_POSITION_NED placed by its
/// vehicle's GPS_GLOBAL_ORIGIN (as the bridge places it) against the GLOBAL_POSITION_INT
/// of the same `time_boot_ms`, both projected here on a flat earth about `home`. Returns
/// the pairs compared and the worst horizontal and vertical disagreement, m.
fn frame_disagreement_m(tlog: &Path, home: [f64; 3]) -> (usize, f64, f64) {
    use mavlink::dialects::common::MavMessage;
    let r = 6_371_000.0;
    let local = |lat: f64, lon: f64, alt: f64| {
        [
            (lat - home[0]).to_radians() * r,
            (lon - home[1]).to_radians() * r * home[0].to_radians().cos(),
            alt - home[2],
        ]
    };
    let frames = skein::bridge::tlog::frames(&std::fs::read(tlog).unwrap_or_default());
    let mut origin: BTreeMap<u8, [f64; 3]> = BTreeMap::new();
    let mut placed: BTreeMap<(u8, u32), [f64; 3]> = BTreeMap::new();
    let mut global: BTreeMap<(u8, u32), [f64; 3]> = BTreeMap::new();
    for (_, sysid, m) in &frames {
        match m {
            MavMessage::GPS_GLOBAL_ORIGIN(o) => {
                origin.entry(*sysid).or_insert_with(|| {
                    local(
                        f64::from(o.latitude) * 1e-7,
                        f64::from(o.longitude) * 1e-7,
                        f64::from(o.altitude) * 1e-3,
                    )
                });
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                if let Some(o) = origin.get(sysid) {
                    placed.insert(
                        (*sysid, p.time_boot_ms),
                        [
                            o[0] + f64::from(p.x),
                            o[1] + f64::from(p.y),
                            o[2] - f64::from(p.z),
                        ],
                    );
                }
            }
            MavMessage::GLOBAL_POSITION_INT(g) => {
                global.insert(
                    (*sysid, g.time_boot_ms),
                    local(
                        f64::from(g.lat) * 1e-7,
                        f64::from(g.lon) * 1e-7,
                        f64::from(g.alt) * 1e-3,
                    ),
                );
            }
            _ => {}
        }
    }
    let (mut n, mut horizontal, mut vertical) = (0, 0.0f64, 0.0f64);
    for (key, p) in &placed {
        if let Some(g) = global.get(key) {
            n += 1;
            horizontal = horizontal.max((p[0] - g[0]).hypot(p[1] - g[1]));
            vertical = vertical.max((p[2] - g[2]).abs());
        }
    }
    (n, horizontal, vertical)
}

/// One frame, judged twice: horizontally, the formation as the ground station saw it fly
/// is the one asked for (placed by their local frames alone, pairs would be 200–600 m
/// off); and wherever the bridge's own link carries GLOBAL_POSITION_INT of the same
/// instant, every placed local position agrees with it in all three axes.
fn judge_frame(f: &Flight, formation: &[[f64; 3]], dir: &Path, who: &str) {
    let (horizontal, vertical) = flown_formation_error_m(f, formation);
    let home: Vec<f64> = f.ready["home"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let (pairs, h, v) =
        frame_disagreement_m(&dir.join("out").join("flight.tlog"), [home[0], home[1], home[2]]);
    eprintln!(
        "{who} from four homes: worst pair {horizontal:.2} m off its offset horizontally, {vertical:.2} m vertically, \
         as the ground station saw it; placed local positions against GLOBAL_POSITION_INT on Skein's link: \
         {pairs} pairs, worst {h:.3} m horizontally, {v:.3} m vertically"
    );
    assert!(
        horizontal < FLOWN_FORMATION_TOLERANCE_M,
        "worst pair {horizontal} m off\n{}",
        f.context
    );
    if pairs > 0 {
        // ArduPlane's own two messages of one `time_boot_ms` disagree by up to 2.4 m
        // horizontally (measured; 0.01 m vertically): the bound is above that, and far
        // below the homes' hundreds of metres.
        assert!(
            pairs > 100 && h < 5.0 && v < 1.0,
            "{pairs} pairs, {h} m, {v} m\n{}",
            f.context
        );
    }
}

/// μ1(t) = the mean of the vehicles' ‖e1‖, row by row of a run's trace.csv.
fn mu1_series(out: &Path) -> Vec<(f64, f64)> {
    let text = read(&out.join("trace.csv"));
    let mut lines = text.lines();
    let Some(header) = lines.next() else {
        return Vec::new();
    };
    let columns: Vec<&str> = header.split(',').collect();
    let e1: Vec<[usize; 3]> = (1..)
        .map_while(|k| {
            let at = |c: &str| columns.iter().position(|n| *n == format!("v{k}_e1_{c}_m"));
            Some([at("x")?, at("y")?, at("z")?])
        })
        .collect();
    lines
        .filter_map(|l| {
            let row: Vec<f64> = l.split(',').map(|x| x.parse().unwrap_or(f64::NAN)).collect();
            let norms: Vec<f64> = e1
                .iter()
                .map(|c| c.iter().map(|&i| row[i] * row[i]).sum::<f64>().sqrt())
                .filter(|x| x.is_finite())
                .collect();
            (!norms.is_empty()).then(|| (row[0], norms.iter().sum::<f64>() / norms.len() as f64))
        })
        .collect()
}

fn mu1_at(series: &[(f64, f64)], t_s: f64) -> f64 {
    series
        .iter()
        .min_by(|a, b| (a.0 - t_s).abs().total_cmp(&(b.0 - t_s).abs()))
        .filter(|(t, _)| (t - t_s).abs() < 1.0)
        .map_or(f64::NAN, |(_, m)| *m)
}

/// Issue #31 item 9's differential test: the scenario the real fleet just flew, flown
/// again on Skein's SITL (`skein run`, the same airframe plant behind emulated MAVLink)
/// and headless (`skein sim`, the rehearsal's model), from the same handover states.
/// Prints μ1(t) of all three every 10 s and the rehearsal's μ1 at 60 s against the real
/// one's (item 5 asks for within 2×, or 0.5 m; not met yet, so reported, not asserted).
fn differential(dir: &Path, who: &str) {
    let mut t: toml::Table = read(&dir.join("scenario.toml")).parse().unwrap();
    common::use_free_ports(&mut t, false);
    let scenario = dir.join("differential.toml");
    std::fs::write(&scenario, toml::to_string(&t).unwrap()).unwrap();
    let real = mu1_series(&dir.join("out"));
    let mut runs = Vec::new();
    for (command, extra) in [("sim", &[][..]), ("run", &["--speedup", "4"][..])] {
        let out = dir.join(format!("{command}-out"));
        let mut c = Command::new(env!("CARGO_BIN_EXE_skein"));
        c.args([
            "-q",
            command,
            scenario.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(extra);
        let (code, text) = common::finish(c, Duration::from_secs(120));
        let series = mu1_series(&out);
        assert!(
            code.is_some() && series.last().is_some_and(|(t, _)| *t > 60.0),
            "skein {command} of the real flight's scenario: {code:?}\n{text}"
        );
        runs.push(series);
    }
    let row = |t: f64| {
        format!(
            "t {t:>3.0} s: real {:>6.2}, SITL {:>6.2}, headless {:>6.2} m",
            mu1_at(&real, t),
            mu1_at(&runs[1], t),
            mu1_at(&runs[0], t)
        )
    };
    let table: Vec<String> = [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 80.0]
        .into_iter()
        .map(row)
        .collect();
    let (r60, h60) = (mu1_at(&real, 60.0), mu1_at(&runs[0], 60.0));
    let within = (h60 - r60).abs() <= 0.5 || (h60 <= 2.0 * r60 && 2.0 * h60 >= r60);
    eprintln!(
        "differential ({who}): μ1 of the same scenario\n  {}\n  rehearsal at 60 s {h60:.2} m against real {r60:.2} m: {}",
        table.join("\n  "),
        if within { "within 2×" } else { "NOT within 2× (item 5)" }
    );
}

/// The checks both fleets share: the bridge's own (every vehicle engaged, no bad setpoint,
/// no guard trip), each aircraft commanded by Skein for the whole mission and safe, and the
/// numbers printed.
fn judge(f: &Flight, commanded_mode: &str, released_mode: &str) {
    let duration_s = f.duration_s;
    let ctx = &f.context;
    for e in f.metrics["expectations"].as_array().unwrap() {
        assert!(e["passed"] == true, "{e}\n{ctx}");
    }
    assert!(f.fly_ok, "skein fly failed\n{ctx}");
    assert_eq!(f.vehicles.len(), 4, "{ctx}");
    for (sysid, v) in &f.vehicles {
        let what = format!("vehicle {sysid}: {v}\n{ctx}");
        assert!(
            v["modes"].as_array().unwrap().iter().any(|m| m == commanded_mode),
            "{what}"
        );
        assert!(num(v, "time_commanded_s") > duration_s - 5.0, "{what}");
        assert_eq!(v["final_mode"], released_mode, "{what}");
        assert!(v["armed"] == true, "{what}");
        assert!(num(v, "min_rel_alt_m") > 15.0, "{what}");
    }
    // Both autopilots forward the ground station's traffic onto Skein's link: heard as a
    // ground station's, and nothing else unknown.
    let link = &f.metrics["link"];
    assert!(num(link, "ground_station_frames") > 0.0, "{link}\n{ctx}");
    assert_eq!(num(link, "unknown_systems"), 0.0, "{link}\n{ctx}");
    eprintln!(
        "flight: μ1 {:.1} → {:.2} m, formation error {:.2} m final ({:.2} m mean), min separation {:.1} m (pair {}); per vehicle: {}",
        num(&f.metrics, "mu1_initial_m"),
        num(&f.metrics, "mu1_final_m"),
        num(&f.metrics, "formation_error_final_m"),
        num(&f.metrics, "formation_error_m"),
        f.fleet["min_separation_m"].as_f64().unwrap_or(f64::NAN),
        f.fleet["min_separation_pair"],
        f.vehicles
            .values()
            .map(|v| format!(
                "{}: bank at limit {:.0} % after 30 s, max |roll| {:.0}°, rudder at limit {:.1} %, min airspeed {:.1} m/s, min height {:.0} m, modes {}",
                v["sysid"],
                100.0 * num(v, "bank_at_limit_fraction_after_30s"),
                num(v, "max_abs_roll_deg"),
                100.0 * num(v, "rudder_at_limit_fraction"),
                v["min_airspeed_mps"].as_f64().unwrap_or(f64::NAN),
                num(v, "min_rel_alt_m"),
                v["modes"]
            ))
            .collect::<Vec<_>>()
            .join("; ")
    );
}

/// The ground station's takeoff of each fleet: PX4 climbs to 80 m, 3 s apart; ArduPlane
/// to 100 m, 2 s apart, from one home (`=` since it starts with '-'); handed over above
/// 25 m; bank counted at Skein's 35° limit.
const PX4_TAKEOFF: &[&str] = &[
    "--takeoff-alt-m",
    "80",
    "--ready-alt-m",
    "25",
    "--stagger-s",
    "3",
    "--bank-limit-deg",
    "35",
];
const ARDU_PLANE_TAKEOFF: &[&str] = &[
    "--home=-35.363261,149.165230,584.0,0.0",
    "--takeoff-alt-m",
    "100",
    "--ready-alt-m",
    "25",
    "--stagger-s",
    "2",
    "--bank-limit-deg",
    "35",
];

#[test]
fn skein_flies_four_real_px4_sih_airplanes() {
    let Some(bin) = build("SKEIN_PX4_SITL", "PX4 SITL (px4_sitl_default with SIH)") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let f = fly(
        &Fleet::standard("px4", &bin, "configs/airframes/px4-sih.toml", PX4_TAKEOFF),
        dir.path(),
    );
    // Skein hands each one to its hold (AUTO.LOITER) at the end of the mission.
    judge(&f, "offboard", "auto.loiter");
    differential(dir.path(), "PX4");
}

#[test]
fn skein_flies_four_real_ardu_planes() {
    let Some(bin) = build(
        "SKEIN_ARDUPLANE_SITL",
        "ArduPlane SITL (arduplane, plane.parm beside it)",
    ) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let f = fly(
        &Fleet::standard(
            "ardu_plane",
            &bin,
            "configs/airframes/arduplane-sitl.toml",
            ARDU_PLANE_TAKEOFF,
        ),
        dir.path(),
    );
    judge(&f, "guided", "loiter");
    // Said before flight, from its own parameters: ArduPlane's hard-coded GUIDED lapse.
    let err = read(&dir.path().join("fly.err"));
    for sysid in f.vehicles.keys() {
        assert!(
            err.lines().any(|l| l.contains(&format!("sysid={sysid}"))
                && l.contains(
                    "if Skein stops: after 3.0 s, stays in GUIDED and circles where it entered GUIDED"
                )),
            "vehicle {sysid}'s loss plan not said\n{err}"
        );
    }
    eprintln!(
        "ArduPlane loss points: {}",
        if err.contains("failsafe_converges") {
            "circles that would cross were flagged"
        } else {
            "none flagged"
        }
    );
    differential(dir.path(), "ArduPlane");
    for (sysid, v) in &f.vehicles {
        // The rudder is ArduPlane's own (mask 0x84): never driven to its stop.
        assert!(num(v, "rudder_samples") > 100.0, "vehicle {sysid}: {v}");
        assert_eq!(
            num(v, "rudder_at_limit"),
            0.0,
            "vehicle {sysid}: {v}\n{}",
            f.context
        );
    }
}

/// Homes side by side across the runway, 200 m apart (600 m end to end), on ground up to
/// 9 m higher: four local frames that disagree by hundreds of metres.
const HOMES_M: [[f64; 3]; 4] = [
    [0.0, -300.0, 0.0],
    [0.0, -100.0, 3.0],
    [0.0, 100.0, 6.0],
    [0.0, 300.0, 9.0],
];

/// The worst pair may be this far from its horizontal offset as flown. It only has to
/// rule out a frame error, which would put pairs off by their homes' 200–600 m: the frame
/// itself is judged to centimetres by [`frame_disagreement_m`], while the fleets' control
/// error (item 7's bounds are not met yet) left pairs 4–15 m off horizontally and 7–18 m
/// vertically in the flights measured.
const FLOWN_FORMATION_TOLERANCE_M: f64 = 40.0;

/// One fleet from [`HOMES_M`] in line abreast, its takeoff stagger `spacing_m` along track,
/// judged by [`judge`] and [`judge_frame`].
fn from_four_homes(fleet: (&str, &Path, &str, &[&str]), spacing_m: f64, modes: (&str, &str), who: &str) {
    let (autopilot, bin, scenario, harness) = fleet;
    let dir = tempfile::tempdir().unwrap();
    let formation = abreast(&HOMES_M, spacing_m);
    let f = fly(
        &Fleet {
            homes_m: &HOMES_M,
            formation: Some(formation.clone()),
            ..Fleet::standard(autopilot, bin, scenario, harness)
        },
        dir.path(),
    );
    judge(&f, modes.0, modes.1);
    judge_frame(&f, &formation, dir.path(), who);
}

#[test]
fn skein_flies_four_real_px4_sih_airplanes_from_four_homes_in_one_frame() {
    let Some(bin) = build("SKEIN_PX4_SITL", "PX4 SITL (px4_sitl_default with SIH)") else {
        return;
    };
    // 3 s of takeoff stagger at 11 m/s.
    let fleet = (
        "px4",
        bin.as_path(),
        "configs/airframes/px4-sih.toml",
        PX4_TAKEOFF,
    );
    from_four_homes(fleet, 33.0, ("offboard", "auto.loiter"), "PX4");
}

#[test]
fn skein_flies_four_real_ardu_planes_from_four_homes_in_one_frame() {
    let Some(bin) = build(
        "SKEIN_ARDUPLANE_SITL",
        "ArduPlane SITL (arduplane, plane.parm beside it)",
    ) else {
        return;
    };
    // 2 s of takeoff stagger at 20 m/s.
    let fleet = (
        "ardu_plane",
        bin.as_path(),
        "configs/airframes/arduplane-sitl.toml",
        ARDU_PLANE_TAKEOFF,
    );
    from_four_homes(fleet, 40.0, ("guided", "loiter"), "ArduPlane");
}

/// Issue #31 item 8: what each aircraft does if Skein dies is said before flight, and is
/// what it does. `skein fly --failsafe hold --yes` sets PX4's COM_OBL_RC_ACT to Hold (its
/// default, with no RC, is RTL to the one shared home: four aircraft to one point); Skein
/// is then SIGKILLed mid-mission.
#[test]
fn after_a_sigkill_every_px4_does_what_the_preflight_output_said() {
    let Some(bin) = build("SKEIN_PX4_SITL", "PX4 SITL (px4_sitl_default with SIH)") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let f = fly(
        &Fleet {
            fly_args: &["--failsafe", "hold", "--yes"],
            kill_after_s: Some(30.0),
            ..Fleet::standard("px4", &bin, "configs/airframes/px4-sih.toml", PX4_TAKEOFF)
        },
        dir.path(),
    );
    let err = read(&dir.path().join("fly.err"));
    for (sysid, v) in &f.vehicles {
        let what = format!("vehicle {sysid}: {v}\n{}", f.context);
        // Said before flight: the parameter written and read back, and the plan.
        let said = err
            .lines()
            .filter(|l| l.contains(&format!("sysid={sysid}")))
            .collect::<Vec<_>>()
            .join("\n");
        assert!(said.contains("set COM_OBL_RC_ACT"), "{said}\n{what}");
        assert!(
            said.contains("if Skein stops: after 1.0 s, hold"),
            "{said}\n{what}"
        );
        // Done: in OFFBOARD until the kill, then its hold within COM_OF_LOSS_T and a
        // second of slack, never RTL; and the ground station reads Hold back itself.
        assert!(num(v, "time_commanded_s") > 20.0, "{what}");
        assert_eq!(v["mode_after_mark"], "auto.loiter", "{what}");
        let after = num(v, "s_to_mode_after_mark");
        assert!((0.5..=2.5).contains(&after), "{after} s to hold\n{what}");
        assert!(
            !v["modes"].as_array().unwrap().iter().any(|m| m == "auto.rtl"),
            "{what}"
        );
        assert_eq!(num(v, "com_obl_rc_act"), 5.0, "{what}");
        assert!(v["armed"] == true && num(v, "min_rel_alt_m") > 15.0, "{what}");
    }
    eprintln!(
        "killed: {}",
        f.vehicles
            .values()
            .map(|v| format!(
                "{}: {} after {:.2} s",
                v["sysid"],
                v["mode_after_mark"],
                num(v, "s_to_mode_after_mark")
            ))
            .collect::<Vec<_>>()
            .join("; ")
    );
}
