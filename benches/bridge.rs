//! Bridge latency and CPU over real loopback UDP, with the SITL on the same machine.
//!
//! `cargo bench --bench bridge` flies N vehicles (4, 64, 250, 1000) at 50 Hz: the SITL as
//! one instance (a thread with its own sockets) per 500 vehicles, as independent autopilots
//! would be, and the bridge service in one thread (a current-thread runtime, so its CPU
//! time is that thread's). Vehicles share one bridge port per 250 (sysids 1..=250 on each
//! link). Latency is the SITL's own measure: from sending a LOCAL_POSITION_NED to the
//! arrival, at that vehicle's socket (the kernel's receive timestamp), of the
//! SET_ATTITUDE_TARGET stamped with the same time_boot_ms. A setpoint is on time if it
//! arrives before the vehicle's next sample (20 ms); a sample never answered is late. The
//! first seconds (discovery and the OFFBOARD handshake) are skipped. CPU columns are
//! shares of one core (the SITL's summed over its instances).
//!
//! Each size runs twice: with every SITL stream ("all", about 200 frames/s per vehicle),
//! and with `bridge.quiet_streams` ("quiet": the bridge switches off the high-rate streams
//! it does not use, as it may on a link that is its alone).
//!
//! Set SKEIN_BENCH_SIZES=4,64 and SKEIN_BENCH_SECONDS=10 to change the cases.
//!
//! SKEIN_BENCH_PIN=1 pins the bridge's thread to the last CPU and the SITL's instances to
//! the others, as a deployment pins its control thread (`taskset -c 1 skein fly ...`).
//! Unpinned, the scheduler often wakes the bridge on the core where the SITL thread that
//! sent the datagram is running, and the sample waits for that thread's tick to finish.
//!
//! The Python comparison is `benches/interop/pymavlink_loop.py PORT SECONDS`, run against
//! `skein sitl` with 64 vehicles sending to PORT (see CHANGELOG.md for the numbers).

#[path = "../tests/common/browser.rs"]
#[allow(dead_code)]
mod browser;
#[path = "../tests/common/cdp.rs"]
#[allow(dead_code)]
mod cdp;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use skein::bridge::core::{Core, CoreConfig};
use skein::bridge::service::{self, ServiceOptions};
use skein::scenario::{self, Scenario};
use skein_sitl::net::probe::LatencyProbe;
use skein_sitl::net::{instances_for, run_instances, SitlOptions};

const RATE_HZ: f64 = 50.0;
const WARMUP_S: f64 = 4.0;

fn free_port() -> u16 {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// N small UAVs in a ring, 30 m apart on a line abreast, flying at 20 m/s.
fn fleet(n: usize, quiet: bool) -> Scenario {
    let ports: Vec<u16> = (0..n.div_ceil(250)).map(|_| free_port()).collect();
    fleet_on(n, quiet, |j| ports[j])
}

/// [`fleet`] with bridge link j on `port(j)`.
fn fleet_on(n: usize, quiet: bool, port: impl Fn(usize) -> u16) -> Scenario {
    scenario::parse(
        &toml::to_string(&fleet_table(n, quiet, port)).unwrap(),
        "bench fleet",
    )
    .unwrap()
}

/// [`fleet`]'s scenario as a TOML table, bridge link j (of 250 vehicles each) on `port(j)`.
fn fleet_table(n: usize, quiet: bool, port: impl Fn(usize) -> u16) -> toml::Table {
    let base =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/small-uav.toml")).unwrap();
    let mut t: toml::Table = base.parse().unwrap();
    t.remove("vehicle");
    let ports: Vec<u16> = (0..n.div_ceil(250)).map(port).collect();
    let offsets: Vec<toml::Value> = (0..n).map(|k| vec![30.0 * k as f64, 0.0, 0.0].into()).collect();
    let formation = t.get_mut("formation").unwrap().as_table_mut().unwrap();
    formation.insert("offsets_m".into(), offsets.into());
    let graph = t.get_mut("graph").unwrap().as_table_mut().unwrap();
    graph.clear();
    graph.insert("topology".into(), "ring".into());
    graph.insert("weight".into(), 1.0.into());
    let sitl = t.get_mut("sitl").unwrap().as_table_mut().unwrap();
    sitl.insert("gcs".into(), "none".into());
    sitl.insert("inner_loop_tau_s".into(), 0.0.into());
    let bridge = t.get_mut("bridge").unwrap().as_table_mut().unwrap();
    bridge.insert("sysid".into(), 252.into());
    bridge.insert("quiet_streams".into(), quiet.into());
    let vehicles: Vec<toml::Value> = (0..n)
        .map(|k| {
            let mut v = toml::Table::new();
            v.insert("mass_kg".into(), 1.8.into());
            v.insert("mass_estimate_kg".into(), 2.0.into());
            v.insert("pos_m".into(), vec![30.0 * k as f64 + 5.0, -10.0, 100.0].into());
            v.insert("vel_mps".into(), vec![0.0, 18.0, 0.0].into());
            v.insert("sysid".into(), (((k % 250) + 1) as i64).into());
            v.insert(
                "connection".into(),
                format!("udpin:127.0.0.1:{}", ports[k / 250]).into(),
            );
            toml::Value::Table(v)
        })
        .collect();
    t.insert("vehicle".into(), vehicles.into());
    t
}

/// Confines the calling thread (and the threads it spawns later) to `cpus`.
fn pin(cpus: impl IntoIterator<Item = usize>) {
    // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET writes within it, and
    // sched_setaffinity(0) reads it for the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for c in cpus {
            libc::CPU_SET(c, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

/// `(bridge CPU, SITL CPUs)` when SKEIN_BENCH_PIN=1 and there are at least two CPUs.
fn pinning() -> Option<(usize, std::ops::Range<usize>)> {
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    (std::env::var("SKEIN_BENCH_PIN").is_ok_and(|v| v == "1") && cpus >= 2).then(|| (cpus - 1, 0..cpus - 1))
}

fn thread_cpu_s() -> f64 {
    cpu_s(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// CPU time on `clock`, s.
fn cpu_s(clock: libc::clockid_t) -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid out-pointer to a timespec.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// The CPU-time clock of a running thread.
fn cpu_clock_of<T>(thread: &std::thread::JoinHandle<T>) -> libc::clockid_t {
    use std::os::unix::thread::JoinHandleExt;
    let mut clock: libc::clockid_t = 0;
    // SAFETY: the thread is alive (not yet joined) and `clock` is a valid out-pointer.
    let rc = unsafe { libc::pthread_getcpuclockid(thread.as_pthread_t(), &mut clock) };
    assert_eq!(rc, 0, "pthread_getcpuclockid");
    clock
}

/// What watches the fleet through the console during a case.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Watch {
    /// No console.
    Nothing,
    /// The console, and one client reading its stream (raw HTTP, counting bytes).
    Stream,
    /// The console, and headless Chromium showing the live page.
    Browser,
}

/// What a console client saw over the measured window.
#[derive(Debug, Default)]
struct Seen {
    bytes_per_s: f64,
    updates_per_s: f64,
    /// From the page: its drawing time per update, and its animation frame interval, ms
    /// (p50, p95).
    render_ms: Option<(f64, f64)>,
    frame_ms: Option<(f64, f64)>,
}

fn quantiles(mut v: Vec<f64>) -> Option<(f64, f64)> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let q = |x: f64| v[((v.len() as f64 - 1.0) * x).round() as usize];
    Some((q(0.5), q(0.95)))
}

/// Reads the console's stream at `addr` for `window` after `delay`.
fn read_stream(addr: std::net::SocketAddr, delay: Duration, window: Duration) -> Seen {
    use std::io::{Read, Write};
    std::thread::sleep(delay);
    let mut s = std::net::TcpStream::connect(addr).expect("the console");
    s.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    s.write_all(format!("GET /api/v1/stream HTTP/1.1\r\nHost: {addr}\r\n\r\n").as_bytes())
        .unwrap();
    let mut buf = vec![0u8; 1 << 20];
    // The first message carries everything; the steady state is what follows.
    let (mut bytes, mut updates) = (0usize, 0usize);
    let start = Instant::now();
    while start.elapsed() < Duration::from_millis(500) {
        let _ = s.read(&mut buf);
    }
    let start = Instant::now();
    while start.elapsed() < window {
        if let Ok(n) = s.read(&mut buf) {
            bytes += n;
            updates += buf[..n].windows(6).filter(|w| w == b"data: ").count();
        }
    }
    let secs = start.elapsed().as_secs_f64();
    Seen {
        bytes_per_s: bytes as f64 / secs,
        updates_per_s: updates as f64 / secs,
        ..Default::default()
    }
}

/// Shows the live page in headless Chromium for `window` after `delay`: its stats.
fn watch_page(addr: std::net::SocketAddr, delay: Duration, window: Duration) -> Seen {
    std::thread::sleep(delay);
    let home = tempfile::tempdir().unwrap();
    let mut browser = cdp::Browser::launch(&browser::chromium(), home.path(), (1600, 1000));
    let page = browser.open(&format!("http://{addr}/"));
    let drawn = "document.querySelectorAll('tr.vehicle').length > 0";
    browser
        .wait_for(&page, drawn, Duration::from_secs(20))
        .expect("the page draws");
    let u0 = browser.eval(&page, "skeinUpdates()").as_f64().unwrap();
    let start = Instant::now();
    std::thread::sleep(window);
    let stats = browser.eval(&page, "skeinStats()");
    let secs = start.elapsed().as_secs_f64();
    let list = |k: &str| {
        stats[k]
            .as_array()
            .unwrap()
            .iter()
            .filter_map(|x| x.as_f64())
            .collect::<Vec<_>>()
    };
    Seen {
        updates_per_s: (stats["updates"].as_f64().unwrap() - u0) / secs,
        render_ms: quantiles(list("render_ms")),
        frame_ms: quantiles(list("frame_ms")),
        ..Default::default()
    }
}

struct Outcome {
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
    on_time: f64,
    samples: usize,
    bridge_cpu: f64,
    /// Simulated seconds per wall second the SITL achieved.
    sitl_rtf: f64,
    /// The SITL's share of one core (summed over its instances).
    sitl_cpu: f64,
    /// The console's work on the bridge thread (its views) as a share of that thread's
    /// CPU, measured in place in the same run.
    console_share: f64,
    /// The console thread's stream encoding, as a share of one core.
    encode_core: f64,
    /// The safety filter's wall time in the core, as a share of the bridge thread's CPU,
    /// and per controller step, µs (measured in place, `CoreStats::safety_ns`).
    safety_share: f64,
    safety_step_us: f64,
}

fn case(n: usize, seconds: f64, quiet: bool) -> Outcome {
    case_watched(n, seconds, quiet, Watch::Nothing, None).0
}

/// `safety`: a `[safety]` table for the fleet (the filter over every vehicle heard).
fn case_watched(n: usize, seconds: f64, quiet: bool, watch: Watch, safety: Option<&str>) -> (Outcome, Seen) {
    let mut s = fleet(n, quiet);
    if let Some(table) = safety {
        let raw: toml::Table = toml::from_str(table).unwrap();
        let get = |k: &str, d: f64| raw.get(k).and_then(|v| v.as_float()).unwrap_or(d);
        s.safety = Some(skein::scenario::SafetySection {
            config: skein::control::safety::SafetyConfig {
                min_separation_m: get("min_separation_m", 5.0),
                gamma: get("gamma", 1e-3),
                range_m: get("range_m", 300.0),
                max_age_s: get("max_age_s", 1.0),
            },
            enabled: true,
        });
    }
    let console_addr: std::net::SocketAddr = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap()
    };
    let mission = skein::console::live_mission(&s);
    let (core, connections) = bench_core(&s);
    let total = Duration::from_secs_f64(seconds + WARMUP_S);
    // The bridge runs until the SITL is done (a slow SITL stretches the wall time).
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let bridge = std::thread::Builder::new()
        .name("bridge".into())
        .spawn(move || {
            if let Some((cpu, _)) = pinning() {
                pin([cpu]);
            }
            let rt = runtime();
            let options = quiet_service();
            let cpu0 = thread_cpu_s();
            let wall0 = Instant::now();
            let mut encode_ns = None;
            let stop = async {
                let _ = stop_rx.await;
            };
            let report = rt
                .block_on(async {
                    let console = match watch {
                        Watch::Nothing => None,
                        Watch::Stream | Watch::Browser => {
                            let (c, mut ends) =
                                skein::console::start(console_addr, false, &[]).await.unwrap();
                            ends.mission = Some(mission);
                            encode_ns = Some(c.encode_ns);
                            Some(ends)
                        }
                    };
                    service::serve_with_console(core, &connections, &options, console, stop, |_, _| {}).await
                })
                .unwrap();
            let bridge_cpu_s = thread_cpu_s() - cpu0;
            let encode_s = encode_ns.map_or(0.0, |e| {
                e.load(std::sync::atomic::Ordering::Relaxed) as f64 * 1e-9
            });
            // The views are built on this thread; the streams are encoded and written on the
            // console's own (its encoding is reported beside, as a share of one core).
            let console_share = report.stats.console_cpu_ns as f64 * 1e-9 / bridge_cpu_s.max(1e-9);
            let encode_core = encode_s / wall0.elapsed().as_secs_f64();
            let share = (thread_cpu_s() - cpu0) / wall0.elapsed().as_secs_f64();
            let mut phases = std::collections::BTreeMap::new();
            for (_, _, e) in &report.events {
                *phases
                    .entry(format!("{e:?}").split(' ').next().unwrap().to_string())
                    .or_insert(0) += 1;
            }
            eprintln!("  session events: {phases:?}");
            eprintln!("  service: {:?}", report.stats);
            let core = report.core.stats();
            let safety = (
                core.safety_ns as f64 * 1e-9 / bridge_cpu_s.max(1e-9),
                core.safety_ns as f64 * 1e-3 / core.safety_steps.max(1) as f64,
            );
            (report.stats, share, console_share, encode_core, safety)
        })
        .unwrap();
    let vehicles = s.sitl_vehicles();
    let links: Vec<_> = s.vehicles.iter().map(|v| v.sitl_link.clone().unwrap()).collect();
    let probe = Arc::new(Mutex::new(LatencyProbe::default()));
    let options = sitl_options(total, &probe);
    // The emulated vehicles are independent machines: a large fleet runs as several SITL
    // instances (threads), each flying its share of the vehicles on its own sockets.
    let instances = instances_for(n);
    if let Some((_, cpus)) = pinning() {
        pin(cpus);
    }
    let rt = runtime();
    // The watcher looks over the same window the latency is measured in.
    let (delay, window) = (
        Duration::from_secs_f64(WARMUP_S),
        Duration::from_secs_f64(seconds - 1.0),
    );
    let watcher = match watch {
        Watch::Nothing => None,
        Watch::Stream => Some(std::thread::spawn(move || {
            read_stream(console_addr, delay, window)
        })),
        Watch::Browser => Some(std::thread::spawn(move || {
            watch_page(console_addr, delay, window)
        })),
    };
    let start = Instant::now();
    // The SITL's CPU is this process's, less the bridge thread's, over the SITL's run.
    let bridge_clock = cpu_clock_of(&bridge);
    let (process0, bridge0) = (cpu_s(libc::CLOCK_PROCESS_CPUTIME_ID), cpu_s(bridge_clock));
    rt.block_on(run_instances(
        vehicles,
        &links,
        &options,
        instances,
        std::future::pending(),
    ))
    .unwrap();
    let sitl_wall_s = start.elapsed().as_secs_f64();
    let seen = watcher.map(|w| w.join().unwrap()).unwrap_or_default();
    let sitl_cpu =
        (cpu_s(libc::CLOCK_PROCESS_CPUTIME_ID) - process0 - (cpu_s(bridge_clock) - bridge0)) / sitl_wall_s;
    let _ = stop_tx.send(());
    let (_, bridge_cpu, console_share, encode_core, safety) = bridge.join().unwrap();
    let p = probe.lock().unwrap();
    let (answered, sent) = (&p.answered, &p.samples);
    let end = start + Duration::from_secs_f64(sitl_wall_s) - Duration::from_millis(100);
    let after = start + Duration::from_secs_f64(WARMUP_S);
    let mut lat: Vec<f64> = answered
        .iter()
        .filter(|(t, _)| *t >= after && *t < end)
        .map(|(_, d)| d.as_secs_f64() * 1e6)
        .collect();
    let samples = sent.iter().filter(|(_, t)| *t >= after && *t < end).count();
    lat.sort_by(|a, b| a.total_cmp(b));
    let q = |x: f64| {
        lat.get(((lat.len() as f64 - 1.0) * x).round() as usize)
            .copied()
            .unwrap_or(f64::NAN)
    };
    let period_us = 1e6 / RATE_HZ;
    let on_time = lat.iter().filter(|l| **l < period_us).count() as f64 / samples.max(1) as f64;
    let outcome = Outcome {
        p50_us: q(0.5),
        p99_us: q(0.99),
        max_us: lat.last().copied().unwrap_or(f64::NAN),
        on_time: on_time.min(1.0),
        samples,
        bridge_cpu,
        sitl_rtf: total.as_secs_f64() / sitl_wall_s,
        sitl_cpu,
        console_share,
        encode_core,
        safety_share: safety.0,
        safety_step_us: safety.1,
    };
    (outcome, seen)
}

fn main() {
    if std::env::var("SKEIN_BENCH_ROLE").is_ok_and(|r| r == "bridge") {
        bridge_role();
        return;
    }
    // `cargo bench` passes --bench; `cargo test --benches` passes nothing: run a smoke case.
    let benching = std::env::args().any(|a| a == "--bench");
    let sizes = sizes_from(
        "SKEIN_BENCH_SIZES",
        if benching { &[4, 64, 250, 1000] } else { &[4] },
    );
    let seconds: f64 = std::env::var("SKEIN_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(if benching { 10.0 } else { 1.0 });
    println!("bridge over loopback UDP, {RATE_HZ} Hz telemetry, {seconds} s measured after {WARMUP_S} s");
    match pinning() {
        Some((bridge, sitl)) => println!("pinned: the bridge on CPU {bridge}, the SITL on CPUs {sitl:?}"),
        None => println!("not pinned (SKEIN_BENCH_PIN=1 pins the bridge and the SITL apart)"),
    }
    if std::env::var("SKEIN_BENCH_ONLY").is_ok_and(|v| v == "console") {
        console_table(benching, seconds);
        return;
    }
    if std::env::var("SKEIN_BENCH_ONLY").is_ok_and(|v| v == "rss") {
        rss_table(benching, seconds);
        return;
    }
    if std::env::var("SKEIN_BENCH_ONLY").is_ok_and(|v| v == "safety") {
        safety_table(benching, seconds);
        return;
    }
    println!(
        "streams vehicles  samples   p50 µs   p99 µs    max µs  on time  bridge CPU  SITL RTF  SITL CPU"
    );
    for (quiet, n) in [false, true]
        .into_iter()
        .flat_map(|q| sizes.iter().map(move |&n| (q, n)))
    {
        let o = case(n, seconds, quiet);
        print!("{:7} ", if quiet { "quiet" } else { "all" });
        println!(
            "{n:8} {} {:8.2} {:8.1}%",
            latency_cells(&o),
            o.sitl_rtf,
            o.sitl_cpu * 100.0
        );
    }
}

/// Fleet sizes from `var` (comma-separated), else `default`.
fn sizes_from(var: &str, default: &[usize]) -> Vec<usize> {
    std::env::var(var)
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| default.to_vec())
}

/// The columns every table shares: samples, p50, p99 and max latency, on time, bridge CPU.
fn latency_cells(o: &Outcome) -> String {
    format!(
        "{:8} {:8.0} {:8.0} {:9.0} {:7.3}% {:9.1}%",
        o.samples,
        o.p50_us,
        o.p99_us,
        o.max_us,
        o.on_time * 100.0,
        o.bridge_cpu * 100.0
    )
}

/// The fleet size (`size_var`, 250) and the rounds (`SKEIN_BENCH_REPEAT`, 3) of a
/// side-by-side table; 4 vehicles and one round when not benching.
fn side_by_side_sizes(size_var: &str, benching: bool) -> (usize, usize) {
    let get = |var: &str, bench: usize, smoke: usize| {
        std::env::var(var)
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(if benching { bench } else { smoke })
    };
    (get(size_var, 250, 4), get("SKEIN_BENCH_REPEAT", 3, 1))
}

/// The safety filter's cost in the bridge (issue #18): the same fleet flown side by side
/// without `[safety]`, and with it over every vehicle heard (the line abreast 30 m apart
/// puts 8 neighbours within the 130 m range; flying parallel, none is in conflict, so the
/// filter searches and checks every step and changes nothing). `SKEIN_BENCH_SAFETY_N`
/// vehicles (250), `SKEIN_BENCH_REPEAT` rounds (3), interleaved, for medians.
fn safety_table(benching: bool, seconds: f64) {
    let (n, repeat) = side_by_side_sizes("SKEIN_BENCH_SAFETY_N", benching);
    println!("safety filter at {n} vehicles, every stream, {seconds} s measured after {WARMUP_S} s, {repeat} rounds");
    println!(
        "filter  round  samples   p50 µs   p99 µs    max µs  on time  bridge CPU  filter share  µs/step"
    );
    let table = "min_separation_m = 5.0\nrange_m = 130.0\n";
    let mut shares = Vec::new();
    let mut p99: std::collections::BTreeMap<&str, Vec<f64>> = Default::default();
    let mut cpu: std::collections::BTreeMap<&str, Vec<f64>> = Default::default();
    for round in 0..repeat {
        // Alternate which goes first: on this machine the first flight of a process has
        // a p99 several times lower than the ones after it, with or without the filter
        // (SKEIN_BENCH_SAFETY_FIRST=on starts with the filter, to compare first flights).
        let on_first = std::env::var("SKEIN_BENCH_SAFETY_FIRST").is_ok_and(|v| v == "on");
        let mut order = [("off", None), ("on", Some(table))];
        if (round % 2 == 1) != on_first {
            order.reverse();
        }
        for (name, safety) in order {
            let (o, _) = case_watched(n, seconds, false, Watch::Nothing, safety);
            println!(
                "{name:6} {round:6} {} {:12.2}% {:8.2}",
                latency_cells(&o),
                o.safety_share * 100.0,
                o.safety_step_us
            );
            if safety.is_some() {
                shares.push(o.safety_share);
            }
            p99.entry(name).or_default().push(o.p99_us);
            cpu.entry(name).or_default().push(o.bridge_cpu);
        }
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (p_off, p_on) = (
        median(p99.get_mut("off").unwrap()),
        median(p99.get_mut("on").unwrap()),
    );
    let (c_off, c_on) = (
        median(cpu.get_mut("off").unwrap()),
        median(cpu.get_mut("on").unwrap()),
    );
    println!(
        "medians: p99 {p_off:.0} µs off, {p_on:.0} µs on ({:+.1} %); bridge CPU {:.1} % off, {:.1} % on ({:+.1} %); the filter's share of the bridge thread, in place: {:.2} %",
        100.0 * (p_on / p_off - 1.0),
        100.0 * c_off,
        100.0 * c_on,
        100.0 * (c_on / c_off - 1.0),
        100.0 * median(&mut shares)
    );
}

/// The console's cost (issue #17): the same fleet flown side by side without a console,
/// with one stream client, and with Chromium on the live page; `SKEIN_BENCH_CONSOLE_N`
/// vehicles (250). Repeated `SKEIN_BENCH_REPEAT` times (3), interleaved, for medians.
fn console_table(benching: bool, seconds: f64) {
    let (n, repeat) = side_by_side_sizes("SKEIN_BENCH_CONSOLE_N", benching);
    let seconds = seconds.max(3.0);
    println!(
        "console at {n} vehicles, quiet streams, {seconds} s measured after {WARMUP_S} s, {repeat} rounds"
    );
    println!(
        "watch    round  on time  bridge CPU  console share  encoding   KB/s  updates/s  render ms p50/p95  frame ms p50/p95"
    );
    let mut cpu: std::collections::BTreeMap<&str, Vec<f64>> = Default::default();
    let mut shares: std::collections::BTreeMap<&str, Vec<f64>> = Default::default();
    for round in 0..repeat {
        for (name, watch) in [
            ("none", Watch::Nothing),
            ("stream", Watch::Stream),
            ("browser", Watch::Browser),
        ] {
            let (o, seen) = case_watched(n, seconds, true, watch, None);
            cpu.entry(name).or_default().push(o.bridge_cpu);
            shares.entry(name).or_default().push(o.console_share);
            let pair = |q: Option<(f64, f64)>| q.map_or("–".to_string(), |(a, b)| format!("{a:.1}/{b:.1}"));
            println!(
                "{name:8} {round:5} {:7.3}% {:9.1}% {:13.2}% {:8.2}% {:6.1} {:10.1} {:>18} {:>17}",
                o.on_time * 100.0,
                o.bridge_cpu * 100.0,
                o.console_share * 100.0,
                o.encode_core * 100.0,
                seen.bytes_per_s / 1e3,
                seen.updates_per_s,
                pair(seen.render_ms),
                pair(seen.frame_ms)
            );
        }
    }
    let median = |v: &Vec<f64>| {
        let mut v = v.clone();
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    let base = median(&cpu["none"]);
    for name in ["stream", "browser"] {
        let m = median(&cpu[name]);
        println!(
            "median bridge CPU with {name}: {:.1}% against {:.1}% without a console: {:+.1}% ({:.3}×); \
             the console's work on the bridge thread, measured in place: {:.2}% of its CPU (median)",
            m * 100.0,
            base * 100.0,
            (m - base) / base * 100.0,
            m / base,
            median(&shares[name]) * 100.0
        );
    }
}

/// The bridge's resident memory per vehicle (issue #14: at most 32 KiB): the bridge of
/// [`case`] (every stream, no flight record) as a process of its own, this bench run again
/// with `SKEIN_BENCH_ROLE=bridge`, against the SITL in this one; read from `/proc` after
/// `seconds` of flight, at two sizes (`SKEIN_BENCH_RSS_SIZES`, 250,1000). Printed per
/// vehicle over the whole process, and at the margin between the sizes (what one more
/// vehicle costs, the process's fixed part left out).
fn rss_table(benching: bool, seconds: f64) {
    let sizes = sizes_from(
        "SKEIN_BENCH_RSS_SIZES",
        if benching { &[250, 1000] } else { &[4, 8] },
    );
    println!("bridge RSS, its own process, every stream, after {WARMUP_S} + {seconds} s of flight");
    println!("vehicles  answered  RSS KiB  peak KiB  anon KiB  file KiB  KiB per vehicle");
    let mut rows = Vec::new();
    for &n in &sizes {
        let m = bridge_rss(n, seconds);
        let rss = m.rss_kib;
        println!(
            "{n:8} {:8.1}% {rss:8} {:9} {:9} {:9} {:16.1}",
            m.answered * 100.0,
            m.peak_kib,
            m.anon_kib,
            m.file_kib,
            rss as f64 / n as f64
        );
        rows.push((n, rss));
    }
    if let (Some(&(n0, r0)), Some(&(n1, r1))) = (rows.first(), rows.last()) {
        if n1 > n0 {
            println!(
                "at the margin, {n0} → {n1} vehicles: {:.1} KiB per vehicle",
                (r1 as f64 - r0 as f64) / (n1 - n0) as f64
            );
        }
    }
}

/// The child's side of [`bridge_rss`]: the bench's bridge for the fleet in `SKEIN_BENCH_FLEET`
/// until stdin closes.
fn bridge_role() {
    let (n, port0): (usize, u16) = {
        let v = std::env::var("SKEIN_BENCH_FLEET").unwrap();
        let (n, p) = v.split_once(',').unwrap();
        (n.parse().unwrap(), p.parse().unwrap())
    };
    let s = fleet_on(n, false, |j| port0 + j as u16);
    let (core, connections) = bench_core(&s);
    let rt = runtime();
    let options = quiet_service();
    let stop = async {
        // The parent closes stdin to stop this process.
        let _ = tokio::task::spawn_blocking(|| {
            let mut sink = String::new();
            let _ = std::io::Read::read_to_string(&mut std::io::stdin(), &mut sink);
        })
        .await;
    };
    rt.block_on(service::serve_with_console(
        core,
        &connections,
        &options,
        None,
        stop,
        |_, _| {},
    ))
    .unwrap();
}

/// The bridge's core for `s` as the benches fly it (no flight record), and its connections.
fn bench_core(s: &Scenario) -> (Core, Vec<skein_protocol::connection::Connection>) {
    let (mut cfg, connections) = CoreConfig::for_scenario(s, None);
    cfg.record_steps = false;
    (Core::new(s, cfg), connections)
}

/// A current-thread runtime: the thread's CPU time is then the service's.
fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

/// The SITL in real time for `total`, perfect links, its latency measured into `probe`.
fn sitl_options(total: Duration, probe: &Arc<Mutex<LatencyProbe>>) -> SitlOptions {
    SitlOptions {
        speedup: 1.0,
        duration: Some(total),
        gcs: None,
        impairments: Vec::new(),
        seed: 1,
        probe: Some(probe.clone()),
    }
}

/// The service's options for a bench: no periodic status lines.
fn quiet_service() -> ServiceOptions {
    ServiceOptions {
        status_every: Duration::from_secs(3600),
        ..Default::default()
    }
}

/// The bridge process's memory, KiB, from `/proc/<pid>/status`.
struct Memory {
    /// `VmRSS`: resident, all of it.
    rss_kib: u64,
    /// `VmHWM`: the peak of `VmRSS`.
    peak_kib: u64,
    /// `RssAnon`: heap, stacks and buffers, what the process itself holds.
    anon_kib: u64,
    /// `RssFile`: the executable's and libraries' pages, shared with every process mapping them.
    file_kib: u64,
    /// Share of the SITL's samples the bridge answered.
    answered: f64,
}

/// The memory of the bridge flying `n` vehicles.
fn bridge_rss(n: usize, seconds: f64) -> Memory {
    // Link j on port0 + j, in the child and here (free a moment ago, the first at least).
    let port0 = free_port();
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .env("SKEIN_BENCH_ROLE", "bridge")
        .env("SKEIN_BENCH_FLEET", format!("{n},{port0}"))
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let s = fleet_on(n, false, |j| port0 + j as u16);
    std::thread::sleep(Duration::from_millis(300));
    let vehicles = s.sitl_vehicles();
    let links: Vec<_> = s.vehicles.iter().map(|v| v.sitl_link.clone().unwrap()).collect();
    let probe = Arc::new(Mutex::new(LatencyProbe::default()));
    let options = sitl_options(Duration::from_secs_f64(WARMUP_S + seconds), &probe);
    let rt = runtime();
    rt.block_on(run_instances(
        vehicles,
        &links,
        &options,
        instances_for(n),
        std::future::pending(),
    ))
    .unwrap();
    let status = std::fs::read_to_string(format!("/proc/{}/status", child.id())).unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(0)
    };
    drop(child.stdin.take());
    let _ = child.wait();
    let p = probe.lock().unwrap();
    let answered = p.answered.len() as f64 / p.samples.len().max(1) as f64;
    Memory {
        rss_kib: field("VmRSS:"),
        peak_kib: field("VmHWM:"),
        anon_kib: field("RssAnon:"),
        file_kib: field("RssFile:"),
        answered,
    }
}
