//! The live bridge against a hostile radio link (issue "Trust and faults", section 0): a
//! relay between one SITL vehicle and the bridge injects well-formed MAVLink 2 frames that
//! claim that vehicle's sysid and compid 1, from the vehicle's own source address.
//!
//! - Forged SYSTEM_TIME (the case found by fuzzing): the mission runs its full length for
//!   every vehicle, memory stays bounded, and the claims are refused and counted.
//! - SIGTERM and SIGINT mid-flight: the summary, metrics and tlog are written within
//!   `bridge.shutdown_timeout_s` + 1 s.
//! - A seeded fuzz of structured frames of many types with hostile field values: the other
//!   three vehicles stay engaged and converge, and no setpoint is bad.
//!
//! The flights share the two cores and their timing, so they run one at a time.

mod common;

use std::io::Read;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use common::relay::Relay;
use mavlink::dialects::common::{MavMessage, SYSTEM_TIME_DATA};
use mavlink::{MavHeader, MavlinkVersion, Message};
use skein_protocol::codec::encode;
use skein_sitl::vehicle::BOOT_UTC_USEC;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The slot (1-based) whose link is hostile.
const HOSTILE: usize = 3;
const SPEEDUP: f64 = 5.0;

/// The paper scenario on free ports, `duration_s` long, with vehicle `HOSTILE`'s SITL side
/// sent to a relay started by `relay(bridge address)`; written into `dir`.
fn scenario(dir: &Path, duration_s: f64, relay: impl FnOnce(SocketAddr) -> Relay) -> (PathBuf, Relay) {
    let mut t = common::config_table("paper-backstepping");
    common::use_free_ports(&mut t, false);
    common::table(&mut t, &["scenario"]).insert("duration_s".into(), duration_s.into());
    let v = common::vehicles(&mut t)[HOSTILE - 1].as_table_mut().unwrap();
    let bridge: SocketAddr = v["connection"]
        .as_str()
        .unwrap()
        .trim_start_matches("udpin:")
        .parse()
        .unwrap();
    let relay = relay(bridge);
    v.insert(
        "sitl_connection".into(),
        format!("udpout:127.0.0.1:{}", relay.port).into(),
    );
    let path = dir.join("hostile.toml");
    std::fs::write(&path, toml::to_string(&t).unwrap()).unwrap();
    (path, relay)
}

fn skein(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_skein"));
    c.arg("-q").args(args);
    c
}

/// A finished process: exit code, stdout, stderr, peak resident memory seen, and when it
/// exited.
struct Finished {
    code: Option<i32>,
    stdout: String,
    stderr: String,
    peak_rss_kib: u64,
    exited_at: Instant,
}

/// A bridge past this much resident memory is killed, and the test fails.
const RSS_GUARD_KIB: u64 = 2 * 1024 * 1024;

/// Waits for `child` at most `limit`, sampling its memory; `at(elapsed, pid)` runs every
/// poll (to send a signal, say).
fn watch(mut child: Child, limit: Duration, mut at: impl FnMut(Duration, u32)) -> Finished {
    let start = Instant::now();
    let pid = child.id();
    let mut peak = 0;
    // Each pipe drained on its own thread, so a full one never blocks the child.
    fn drain(mut pipe: impl Read + Send + 'static) -> std::thread::JoinHandle<String> {
        std::thread::spawn(move || {
            let mut s = String::new();
            let _ = pipe.read_to_string(&mut s);
            s
        })
    }
    let out = drain(child.stdout.take().unwrap());
    let err = drain(child.stderr.take().unwrap());
    let status = common::wait_within(&mut child, limit, Duration::from_millis(20), || {
        peak = peak.max(common::rss_kib(pid).unwrap_or(0));
        // The bug this file guards against grows at gigabytes a second: stop it before it
        // takes the machine.
        if peak > RSS_GUARD_KIB {
            return false;
        }
        at(start.elapsed(), pid);
        true
    });
    let exited_at = Instant::now();
    let _ = child.wait();
    Finished {
        code: status.and_then(|s| s.code()),
        stdout: out.join().unwrap(),
        stderr: err.join().unwrap(),
        peak_rss_kib: peak,
        exited_at,
    }
}

fn spawn(c: &mut Command) -> Child {
    c.stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().unwrap()
}

fn metrics(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("metrics.json")).expect("metrics.json written");
    serde_json::from_str(&text).unwrap()
}

/// The last mission time in trace.csv.
fn last_trace_t(dir: &Path) -> f64 {
    let text = std::fs::read_to_string(dir.join("trace.csv")).expect("trace.csv written");
    let last = text.lines().last().unwrap();
    last.split(',').next().unwrap().parse().unwrap()
}

fn header(sequence: u8) -> MavHeader {
    MavHeader {
        system_id: HOSTILE as u32,
        component_id: 1,
        sequence,
    }
}

/// SYSTEM_TIME with a UTC `jump_s` away from the SITL's, 5 per second for 2 s from 3 s of
/// host time (15 s of SITL time at ×5): ten frames, as the fuzzer sent.
fn forged_clock(jump_s: f64) -> impl FnMut(Duration) -> Vec<Vec<u8>> + Send {
    let mut sent = 0u32;
    move |elapsed| {
        let due = ((elapsed.as_secs_f64() - 3.0) * 5.0).floor();
        if due < f64::from(sent) || sent >= 10 {
            return Vec::new();
        }
        sent += 1;
        let sitl_ms = elapsed.as_secs_f64() * SPEEDUP * 1e3;
        let unix = BOOT_UTC_USEC as f64 + sitl_ms * 1e3 + jump_s * 1e6;
        let frame = MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_unix_usec: unix as u64,
            time_boot_ms: sitl_ms as u32,
        });
        vec![encode(header(sent as u8), &frame)]
    }
}

#[test]
fn a_forged_clock_jump_neither_ends_the_mission_nor_grows_memory() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (path, relay) = scenario(dir.path(), 40.0, |bridge| {
        Relay::start(bridge, Duration::from_secs(40), forged_clock(1e9))
    });
    let p = path.to_str().unwrap();
    let mut sitl = skein(&["sitl", p, "--speedup", "5", "--duration", "300"])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let out = dir.path().join("out");
    let fly = spawn(&mut skein(&[
        "fly",
        p,
        "--speedup",
        "5",
        "--out",
        out.to_str().unwrap(),
    ]));
    let done = watch(fly, Duration::from_secs(60), |_, _| {});
    let _ = sitl.kill();
    let _ = sitl.wait();
    let relayed = relay.finish();
    let log = format!("{}\n{}\n{relayed:?}", done.stdout, done.stderr);
    assert_eq!(done.code, Some(0), "{log}");
    assert_eq!(relayed.injected, 10, "{log}");
    let m = metrics(&out);
    let refused = m["link"]["clock_claims_refused"].as_u64().unwrap();
    assert!(refused >= 10, "{refused} refused\n{log}");
    // The mission ran its whole length, and the fleet converged.
    let end = last_trace_t(&out);
    assert!(end > 39.0, "the trace ends at {end} s\n{log}");
    let mu1 = m["mu1_final_m"].as_f64().unwrap();
    assert!(mu1 < 1.0, "μ1 final {mu1}\n{log}");
    // Before the fix this grew to 24 GB; a 40 s paper flight needs well under 200 MB.
    assert!(
        done.peak_rss_kib < 200 * 1024,
        "peak RSS {} KiB\n{log}",
        done.peak_rss_kib
    );
    assert!(done.stderr.contains("ClockRefused"), "{log}");
}

/// Sends `signal` to the bridge 4 s (host) into the flight, with the forged clock on the
/// hostile link, and checks that it exits within `shutdown_timeout_s` + 1 s with everything
/// written.
fn shuts_down_on(signal: &str, command: &str) {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let (path, relay) = scenario(dir.path(), 60.0, |bridge| {
        Relay::start(bridge, Duration::from_secs(40), forged_clock(-1e9))
    });
    let p = path.to_str().unwrap();
    let shutdown_timeout_s = common::load("paper-backstepping").bridge.shutdown_timeout_s;
    let mut sitl = (command == "fly").then(|| {
        skein(&["sitl", p, "--speedup", "5", "--duration", "300"])
            .stdout(Stdio::null())
            .spawn()
            .unwrap()
    });
    let out = dir.path().join("out");
    let child = spawn(&mut skein(&[
        command,
        p,
        "--speedup",
        "5",
        "--out",
        out.to_str().unwrap(),
    ]));
    let mut signalled: Option<Instant> = None;
    let done = watch(child, Duration::from_secs(60), |elapsed, pid| {
        if signalled.is_none() && elapsed >= Duration::from_secs(4) {
            let ok = Command::new("kill")
                .args([signal, &pid.to_string()])
                .status()
                .unwrap();
            assert!(ok.success());
            signalled = Some(Instant::now());
        }
    });
    if let Some(s) = sitl.as_mut() {
        let _ = s.kill();
        let _ = s.wait();
    }
    drop(relay);
    let log = format!("{}\n{}", done.stdout, done.stderr);
    let took = done.exited_at - signalled.expect("signalled");
    assert!(
        took.as_secs_f64() <= shutdown_timeout_s + 1.0,
        "{signal}: exit {took:?} after the signal\n{log}"
    );
    assert!(matches!(done.code, Some(0) | Some(1)), "{log}");
    assert!(done.stdout.contains("frames in"), "the summary\n{log}");
    for file in ["metrics.json", "trace.csv", "flight.tlog", "report.html"] {
        assert!(out.join(file).exists(), "{file}\n{log}");
    }
}

#[test]
fn sigterm_mid_flight_under_a_forged_clock_still_writes_everything() {
    shuts_down_on("-TERM", "fly");
}

#[test]
fn sigint_mid_flight_still_writes_everything() {
    shuts_down_on("-INT", "run");
}

/// SplitMix64: the fuzz's seeded stream.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Message ids the fuzz draws from, weighted towards what the bridge reads: HEARTBEAT,
/// SYSTEM_TIME, LOCAL_POSITION_NED, COMMAND_ACK, TIMESYNC and AUTOPILOT_VERSION, then
/// telemetry, commands and chatter it should ignore.
const FUZZ_IDS: [u32; 26] = [
    0, 0, 0, 2, 2, 2, 32, 32, 32, 77, 77, 111, 111, 148, 1, 24, 30, 31, 33, 74, 76, 11, 82, 109, 253, 242,
];

/// Field values a fuzzer tries first: zero, extremes, NaN and ±∞ as f32 bits.
const HOSTILE_WORDS: [u32; 7] = [
    0,
    u32::MAX,
    0x7fc0_0000,
    0x7f80_0000,
    0xff80_0000,
    0x8000_0000,
    0x7f7f_ffff,
];

/// One structured frame: a message of a random type whose payload is random bytes with
/// hostile words spliced in, parsed as the dialect parses it (so it is well-formed and its
/// CRC is valid), under the hostile vehicle's ids.
fn fuzz_frame(rng: &mut Rng) -> Option<Vec<u8>> {
    let id = FUZZ_IDS[rng.below(FUZZ_IDS.len())];
    let len = 1 + rng.below(80);
    let mut payload: Vec<u8> = (0..len).map(|_| rng.next() as u8).collect();
    for _ in 0..rng.below(4) {
        let at = rng.below(len);
        let word = HOSTILE_WORDS[rng.below(HOSTILE_WORDS.len())].to_le_bytes();
        for (k, b) in word.iter().enumerate() {
            if let Some(p) = payload.get_mut(at + k) {
                *p = *b;
            }
        }
    }
    let message = MavMessage::parse(MavlinkVersion::V2, id, &payload).ok()?;
    let mut h = header(rng.next() as u8);
    if rng.below(8) == 0 {
        h.component_id = rng.next() as u8;
    }
    Some(encode(h, &message))
}

#[test]
fn a_fuzzed_link_leaves_the_other_vehicles_flying() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    // 1000 frames a host second (200 per SITL second) from 2 s to 8 s of host time: from
    // before engagement settles to 40 s of mission time.
    let (path, relay) = scenario(dir.path(), 60.0, |bridge| {
        let mut rng = Rng(0x5eed_f022);
        let mut sent = 0u64;
        Relay::start(bridge, Duration::from_secs(40), move |elapsed| {
            let t = elapsed.as_secs_f64();
            let due = if (2.0..8.0).contains(&t) {
                ((t - 2.0) * 1000.0) as u64
            } else {
                0
            };
            let mut out = Vec::new();
            while sent < due {
                sent += 1;
                out.extend(fuzz_frame(&mut rng));
            }
            out
        })
    });
    let out = dir.path().join("out");
    let run = spawn(&mut skein(&[
        "run",
        path.to_str().unwrap(),
        "--speedup",
        "5",
        "--out",
        out.to_str().unwrap(),
    ]));
    let done = watch(run, Duration::from_secs(90), |_, _| {});
    let relayed = relay.finish();
    let log = format!("{}\n{}\n{relayed:?}", done.stdout, done.stderr);
    assert!(relayed.injected > 4000, "{log}");
    // The other vehicles never left formation control.
    for line in done.stderr.lines() {
        let trouble = ["Released", "LinkLost", "OwnTelemetryStale", "EngageFailed"]
            .iter()
            .any(|w| line.contains(w));
        let other = (1..=4)
            .filter(|&k| k != HOSTILE)
            .any(|k| line.contains(&format!("slot={k} ")));
        assert!(!(trouble && other), "{line}\n{log}");
    }
    let m = metrics(&out);
    eprintln!("fuzz: {relayed:?}, bridge {}", m["link"]);
    let expectations = m["expectations"].as_array().unwrap();
    let engaged = &expectations[0];
    assert!(
        engaged["text"].as_str().unwrap().contains("(4/4)"),
        "{engaged}\n{log}"
    );
    let setpoints = &expectations[1];
    assert_eq!(setpoints["passed"], true, "{setpoints}\n{log}");
    assert!(last_trace_t(&out) > 59.0, "{log}");
    // The three converge: each one's ‖e1‖ at the end, from the trace.
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let mut lines = trace.lines();
    let columns: Vec<&str> = lines.next().unwrap().split(',').collect();
    let last: Vec<f64> = trace
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|x| x.parse().unwrap_or(f64::NAN))
        .collect();
    for k in (1..=4).filter(|&k| k != HOSTILE) {
        let e: f64 = ["x", "y", "z"]
            .iter()
            .map(|c| {
                let name = format!("v{k}_e1_{c}_m");
                let i = columns
                    .iter()
                    .position(|n| *n == name)
                    .unwrap_or_else(|| panic!("{name} in {columns:?}"));
                last[i] * last[i]
            })
            .sum::<f64>()
            .sqrt();
        assert!(e < 1.0, "vehicle {k}: ‖e1‖ = {e} m at the end\n{log}");
    }
}
