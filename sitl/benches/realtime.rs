//! SITL real-time factor over real UDP on loopback: how many simulated seconds the SITL
//! flies per wall-clock second, with every message sent, and the CPU it uses.
//!
//! `cargo bench -p skein-sitl --bench realtime` prints, for each case, the median of three
//! runs: real-time factor and CPU seconds per simulated second (one thread).

use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use skein_protocol::connection::Connection;
use skein_sitl::aircraft::{PointMassState, Vec3};
use skein_sitl::net::{run, SitlOptions};
use skein_sitl::vehicle::{Vehicle, VehicleConfig};

/// CPU time of this process, from /proc (user + system), in seconds.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let fields: Vec<&str> = stat.rsplit(')').next().unwrap_or("").split_whitespace().collect();
    let ticks = |i: usize| fields.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
    // After the command name: state is field 0, utime 11, stime 12.
    (ticks(11) + ticks(12)) / 100.0
}

fn case(vehicles: usize, rate_hz: f64, sim_s: f64, speedup: f64) -> (f64, f64, u64) {
    let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    sink.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    let port = sink.local_addr().unwrap().port();
    let stop = Arc::new(AtomicBool::new(false));
    let bytes = Arc::new(AtomicU64::new(0));
    let drain = {
        let (stop, bytes) = (stop.clone(), bytes.clone());
        std::thread::spawn(move || {
            let mut buf = vec![0u8; 65_536];
            while !stop.load(Ordering::Relaxed) {
                if let Ok(n) = sink.recv(&mut buf) {
                    bytes.fetch_add(n as u64, Ordering::Relaxed);
                }
            }
        })
    };
    let fleet: Vec<Vehicle> = (0..vehicles)
        .map(|k| {
            let a = k as f64 * 0.37;
            let s = PointMassState::new(
                Vec3::new(3000.0 * a.cos(), 3000.0 * a.sin(), 500.0),
                Vec3::new(0.0, 25.0, 0.0),
            );
            let mut cfg = VehicleConfig::px4(((k % 250) + 1) as u8, 1.8, s);
            cfg.telemetry_rate_hz = rate_hz;
            Vehicle::new(cfg)
        })
        .collect();
    let links: Vec<Connection> = (0..vehicles)
        .map(|_| Connection::parse(&format!("udpout:127.0.0.1:{port}")).unwrap())
        .collect();
    let options = SitlOptions {
        speedup,
        duration: Some(Duration::from_secs_f64(sim_s)),
        gcs: None,
        impairments: Vec::new(),
        seed: 0,
        probe: None,
    };
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let (cpu0, t0) = (cpu_seconds(), Instant::now());
    let (fleet, _) = rt
        .block_on(run(fleet, &links, &options, std::future::pending()))
        .unwrap();
    let wall = t0.elapsed().as_secs_f64();
    let cpu = cpu_seconds() - cpu0;
    stop.store(true, Ordering::Relaxed);
    drain.join().unwrap();
    let simulated = fleet[0].time().as_secs_f64();
    (simulated / wall, cpu / simulated, bytes.load(Ordering::Relaxed))
}

fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(|a, b| a.partial_cmp(b).unwrap());
    xs[xs.len() / 2]
}

fn main() {
    // Asking for far more speed than can be had measures the achievable factor.
    for (vehicles, rate, sim_s, speedup) in [(4usize, 250.0, 60.0, 1000.0), (1000, 50.0, 5.0, 1000.0)] {
        let runs: Vec<(f64, f64, u64)> = (0..3).map(|_| case(vehicles, rate, sim_s, speedup)).collect();
        let rtf = median(runs.iter().map(|r| r.0).collect());
        let cpu = median(runs.iter().map(|r| r.1).collect());
        let mb = runs[0].2 as f64 / 1e6;
        println!(
            "sitl {vehicles} vehicles at {rate} Hz telemetry: real-time factor {rtf:.1}x (median of 3), \
             {cpu:.3} CPU s per simulated s, {mb:.1} MB received in the first run"
        );
    }
}
