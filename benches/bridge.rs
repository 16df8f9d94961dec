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
    let base =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/configs/small-uav.toml")).unwrap();
    let mut t: toml::Table = base.parse().unwrap();
    t.remove("vehicle");
    let ports: Vec<u16> = (0..n.div_ceil(250)).map(|_| free_port()).collect();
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
    scenario::parse(&toml::to_string(&t).unwrap(), "bench fleet").unwrap()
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
}

fn case(n: usize, seconds: f64, quiet: bool) -> Outcome {
    let s = fleet(n, quiet);
    let (cfg, connections) = CoreConfig::for_scenario(&s, None);
    let mut cfg = cfg;
    cfg.record_steps = false;
    let core = Core::new(&s, cfg);
    let total = Duration::from_secs_f64(seconds + WARMUP_S);
    // The bridge runs until the SITL is done (a slow SITL stretches the wall time).
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let bridge = std::thread::Builder::new()
        .name("bridge".into())
        .spawn(move || {
            if let Some((cpu, _)) = pinning() {
                pin([cpu]);
            }
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .unwrap();
            let options = ServiceOptions {
                status_every: Duration::from_secs(3600),
                ..Default::default()
            };
            let cpu0 = thread_cpu_s();
            let wall0 = Instant::now();
            let stop = async {
                let _ = stop_rx.await;
            };
            let report = rt
                .block_on(service::serve(core, &connections, &options, stop, |_, _| {}))
                .unwrap();
            let share = (thread_cpu_s() - cpu0) / wall0.elapsed().as_secs_f64();
            let mut phases = std::collections::BTreeMap::new();
            for (_, _, e) in &report.events {
                *phases
                    .entry(format!("{e:?}").split(' ').next().unwrap().to_string())
                    .or_insert(0) += 1;
            }
            eprintln!("  session events: {phases:?}");
            eprintln!("  service: {:?}", report.stats);
            (report.stats, share)
        })
        .unwrap();
    let vehicles = s.sitl_vehicles();
    let links: Vec<_> = s.vehicles.iter().map(|v| v.sitl_link.clone().unwrap()).collect();
    let probe = Arc::new(Mutex::new(LatencyProbe::default()));
    let options = SitlOptions {
        speedup: 1.0,
        duration: Some(total),
        gcs: None,
        impairments: Vec::new(),
        seed: 1,
        probe: Some(probe.clone()),
    };
    // The emulated vehicles are independent machines: a large fleet runs as several SITL
    // instances (threads), each flying its share of the vehicles on its own sockets.
    let instances = instances_for(n);
    if let Some((_, cpus)) = pinning() {
        pin(cpus);
    }
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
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
    let sitl_cpu =
        (cpu_s(libc::CLOCK_PROCESS_CPUTIME_ID) - process0 - (cpu_s(bridge_clock) - bridge0)) / sitl_wall_s;
    let _ = stop_tx.send(());
    let (_, bridge_cpu) = bridge.join().unwrap();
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
    Outcome {
        p50_us: q(0.5),
        p99_us: q(0.99),
        max_us: lat.last().copied().unwrap_or(f64::NAN),
        on_time: on_time.min(1.0),
        samples,
        bridge_cpu,
        sitl_rtf: total.as_secs_f64() / sitl_wall_s,
        sitl_cpu,
    }
}

fn main() {
    // `cargo bench` passes --bench; `cargo test --benches` passes nothing: run a smoke case.
    let benching = std::env::args().any(|a| a == "--bench");
    let sizes: Vec<usize> = std::env::var("SKEIN_BENCH_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| if benching { vec![4, 64, 250, 1000] } else { vec![4] });
    let seconds: f64 = std::env::var("SKEIN_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(if benching { 10.0 } else { 1.0 });
    println!("bridge over loopback UDP, {RATE_HZ} Hz telemetry, {seconds} s measured after {WARMUP_S} s");
    match pinning() {
        Some((bridge, sitl)) => println!("pinned: the bridge on CPU {bridge}, the SITL on CPUs {sitl:?}"),
        None => println!("not pinned (SKEIN_BENCH_PIN=1 pins the bridge and the SITL apart)"),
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
            "{n:8} {:8} {:8.0} {:8.0} {:9.0} {:7.3}% {:9.1}% {:8.2} {:8.1}%",
            o.samples,
            o.p50_us,
            o.p99_us,
            o.max_us,
            o.on_time * 100.0,
            o.bridge_cpu * 100.0,
            o.sitl_rtf,
            o.sitl_cpu * 100.0
        );
    }
}
