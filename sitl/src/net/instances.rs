//! A large fleet as several SITL instances: each a thread with its own current-thread
//! runtime, its own sockets and a contiguous share of the vehicles, as independent
//! autopilots are (PX4 SITL runs one process per vehicle). The vehicles never talk to each
//! other inside the SITL, so splitting them changes nothing but which core flies them.
//!
//! Each instance seeds its link impairments from the run's seed and its first vehicle's
//! index, so a run with several instances is reproducible, though not the same draw as one
//! instance. With a shared GCS link, each instance sends from its own socket: the ground
//! station hears the fleet from as many source ports as there are instances.

use std::future::Future;
use std::io;
use std::sync::{Arc, Mutex};

use super::probe::LatencyProbe;
use super::run::{run, SitlOptions};
use crate::vehicle::Vehicle;
use skein_protocol::codec::DecodeStats;
use skein_protocol::connection::Connection;

/// What one instance returns: its vehicles and its decode statistics.
type Outcome = io::Result<(Vec<Vehicle>, DecodeStats)>;

/// Vehicles one instance flies comfortably in real time at 1 kHz with every stream on:
/// [`instances_for`] starts another instance per this many.
pub const VEHICLES_PER_INSTANCE: usize = 500;

/// How many instances to fly `vehicles` in: one per [`VEHICLES_PER_INSTANCE`], no more than
/// the machine has cores.
pub fn instances_for(vehicles: usize) -> usize {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    vehicles.div_ceil(VEHICLES_PER_INSTANCE).clamp(1, cores)
}

/// [`run`] split across `instances` threads. Returns the vehicles in their original order
/// and the instances' decode statistics summed; a latency probe in `options` receives
/// every instance's measurements, keyed by the vehicles' indices in the whole fleet.
///
/// Stops when `shutdown` completes, when the duration is reached, or as soon as one
/// instance fails (its error is returned).
pub async fn run_instances(
    vehicles: Vec<Vehicle>,
    links: &[Connection],
    options: &SitlOptions,
    instances: usize,
    shutdown: impl Future<Output = ()>,
) -> io::Result<(Vec<Vehicle>, DecodeStats)> {
    assert_eq!(vehicles.len(), links.len(), "one link per vehicle");
    let instances = instances.clamp(1, vehicles.len().max(1));
    if instances == 1 {
        return run(vehicles, links, options, shutdown).await;
    }
    let per = vehicles.len().div_ceil(instances);
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let (done_tx, mut done_rx) = tokio::sync::mpsc::unbounded_channel::<usize>();
    let mut rest = vehicles;
    let mut threads = Vec::new();
    for (j, links) in links.chunks(per).enumerate() {
        let first = j * per;
        let tail = rest.split_off(links.len());
        let mine = std::mem::replace(&mut rest, tail);
        let probe = options
            .probe
            .as_ref()
            .map(|_| Arc::new(Mutex::new(LatencyProbe::default())));
        let opts = SitlOptions {
            impairments: options
                .impairments
                .iter()
                .skip(first)
                .take(links.len())
                .cloned()
                .collect(),
            seed: options.seed ^ (first as u64).wrapping_mul(0xD1B5_4A32_D192_ED03),
            probe: probe.clone(),
            ..options.clone()
        };
        let links = links.to_vec();
        let mut stop = stop_rx.clone();
        let done = done_tx.clone();
        let thread = std::thread::Builder::new()
            .name(format!("sitl-{j}"))
            .spawn(move || {
                let result = tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                    .and_then(|rt| {
                        rt.block_on(run(mine, &links, &opts, async move {
                            let _ = stop.wait_for(|s| *s).await;
                        }))
                    });
                let _ = done.send(j);
                result
            })?;
        threads.push((first, probe, Some(thread)));
    }
    drop(done_tx);
    let mut results: Vec<Option<Outcome>> = (0..threads.len()).map(|_| None).collect();
    tokio::pin!(shutdown);
    let mut running = threads.len();
    while running > 0 {
        tokio::select! {
            _ = &mut shutdown => break,
            done = done_rx.recv() => {
                let Some(j) = done else { break };
                running -= 1;
                let result = join(threads[j].2.take());
                let failed = result.is_err();
                results[j] = Some(result);
                if failed {
                    break;
                }
            }
        }
    }
    let _ = stop_tx.send(true);
    for (j, (_, _, thread)) in threads.iter_mut().enumerate() {
        if results[j].is_none() {
            results[j] = Some(join(thread.take()));
        }
    }
    let mut vehicles = Vec::new();
    let mut stats = DecodeStats::default();
    for (result, (first, probe, _)) in results.into_iter().zip(threads) {
        let (v, s) = result.expect("every instance joined")?;
        vehicles.extend(v);
        stats.frames += s.frames;
        stats.rejected += s.rejected;
        if let (Some(all), Some(mine)) = (&options.probe, probe) {
            let mine = std::mem::take(&mut *mine.lock().expect("probe"));
            all.lock().expect("probe").absorb(mine, first);
        }
    }
    Ok((vehicles, stats))
}

fn join(thread: Option<std::thread::JoinHandle<Outcome>>) -> Outcome {
    thread
        .expect("joined once")
        .join()
        .unwrap_or_else(|_| Err(io::Error::other("a SITL instance panicked")))
}
