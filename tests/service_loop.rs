//! The bridge service in-process, on loopback sockets bound to port 0, under tokio's paused
//! time: the loop wakes when the core's deadline comes, not on a fixed tick, ends the run
//! when the core says, and shuts down within its bound when no vehicle ever answers.

use std::time::Duration;

use skein::bridge::core::{Core, CoreConfig};
use skein::bridge::service::{self, ServiceOptions};
use skein_protocol::connection::Connection;

fn core_and_links() -> (Core, Vec<Connection>) {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper-backstepping.toml");
    let s = skein::scenario::load(&path).unwrap();
    let (cfg, links) = CoreConfig::for_scenario(&s, None);
    let loopback = Connection::parse("udpin:127.0.0.1:0").unwrap();
    let links = links.iter().map(|_| loopback.clone()).collect();
    (Core::new(&s, cfg), links)
}

#[tokio::test(start_paused = true)]
async fn with_no_vehicle_the_loop_wakes_for_its_heartbeats_only_and_ends_on_time() {
    let (core, links) = core_and_links();
    let n_links = links.len() as u64;
    let options = ServiceOptions {
        duration: Some(Duration::from_secs(10)),
        status_every: Duration::from_secs(3600),
        ..Default::default()
    };
    let t0 = tokio::time::Instant::now();
    let report = service::serve(core, &links, &options, std::future::pending(), |_, _| {})
        .await
        .unwrap();
    let elapsed = t0.elapsed();
    // It ran its 10 s and then shut down at once: nobody was engaged, nothing to wait for.
    assert!(elapsed >= Duration::from_secs(10), "{elapsed:?}");
    assert!(elapsed < Duration::from_secs(11), "{elapsed:?}");
    // One HEARTBEAT per second on each link, and nothing else to send.
    let heartbeats = report.stats.frames_out;
    assert!(
        (10 * n_links..=11 * n_links).contains(&heartbeats),
        "{heartbeats}"
    );
    // A fixed 5 ms tick would have woken 2000 times; the event loop wakes about once a
    // second (its HEARTBEAT), plus the status timer's first tick and the end.
    assert!(report.stats.wakeups <= 15, "{} wake-ups", report.stats.wakeups);
    assert!(report.core.is_closed());
}

#[tokio::test(start_paused = true)]
async fn a_shutdown_signal_ends_the_loop_within_the_sessions_bound() {
    let (core, links) = core_and_links();
    let bound = core.shutdown_timeout() + skein::bridge::core::SHUTDOWN_GRACE;
    let options = ServiceOptions {
        status_every: Duration::from_secs(3600),
        ..Default::default()
    };
    let t0 = tokio::time::Instant::now();
    let signal = tokio::time::sleep(Duration::from_secs(3));
    let report = service::serve(core, &links, &options, signal, |_, _| {})
        .await
        .unwrap();
    let elapsed = t0.elapsed();
    assert!(elapsed >= Duration::from_secs(3), "{elapsed:?}");
    assert!(
        elapsed <= Duration::from_secs(3) + bound,
        "{elapsed:?} (bound {bound:?})"
    );
    assert!(report.stats.wakeups <= 10, "{} wake-ups", report.stats.wakeups);
}
