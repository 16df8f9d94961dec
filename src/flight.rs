//! `skein run` (SITL and bridge in one process) and `skein fly` (the bridge alone).

use std::path::Path;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use skein::bridge::core::{Core, CoreConfig, RelayRule};
use skein::bridge::preflight;
use skein::bridge::record::{self, FleetSample};
use skein::bridge::service::{self, ServiceOptions, ServiceReport};
use skein::bridge::step_log::StepLog;
use skein::link::{Event, Phase};
use skein::mission::{expect, Expectation};
use skein::report::summary;
use skein::scenario::{self, Scenario};
use skein_sitl::net::probe::{LatencyProbe, PerSecond};
use skein_sitl::vehicle::BOOT_UTC_USEC;

use crate::cli::{FlightArgs, FlyArgs, RunArgs};
use crate::commands::{say, write_outputs};

/// The SITL's true state at one instant: time since boot, positions, the lowest speed.
type TruthSample = (
    Duration,
    Vec<skein::control::Vec3>,
    f64,
    Vec<skein::mission::VehicleMode>,
);

/// Loads the scenario with the command line's overrides, and runs the pre-flight check.
fn prepare(args: &FlightArgs, speedup: f64, latency_s: impl Fn(&Scenario) -> f64) -> Result<Scenario> {
    // `speedup` and the duration are positive and finite (the CLI's `positive` parser).
    debug_assert!(speedup.is_finite() && speedup > 0.0);
    let mut s = scenario::load(&args.scenario)?;
    if let Some(path) = &args.key_file {
        s.use_key_file(path).map_err(anyhow::Error::msg)?;
    }
    if let Some(d) = args.duration {
        if let Some((_, reason)) = s.work_problem(d) {
            bail!("--duration {d}: {reason}");
        }
        s.duration_s = d;
    }
    if args.reengage {
        s.bridge.reengage = true;
    }
    let mut problems = preflight::check(&s, latency_s(&s));
    // The headless rehearsal, before any vehicle is commanded.
    let rehearsal = skein::sim::rehearsal::rehearse(&s).problems;
    if s.guard.refuse {
        problems.extend(rehearsal.into_iter().map(|p| format!("rehearsal: {p}")));
    } else if !rehearsal.is_empty() {
        tracing::warn!(
            "the headless rehearsal found (guard.rehearsal = \"warn\"):\n  {}",
            rehearsal.join("\n  ")
        );
    }
    if !problems.is_empty() {
        let text = problems.join("\n  ");
        if args.force {
            tracing::warn!("pre-flight check (overridden by --force):\n  {text}");
        } else {
            bail!(
                "pre-flight check failed for {}:\n  {text}\n(--force flies anyway)",
                s.source
            );
        }
    }
    Ok(s)
}

pub(crate) fn runtime() -> Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?)
}

/// Resolves on Ctrl-C or SIGTERM.
pub(crate) async fn interrupted() {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = async {
            match term.as_mut() {
                Some(t) => { t.recv().await; }
                None => std::future::pending::<()>().await,
            }
        } => {}
    }
}

/// One status line per vehicle (or a fleet summary beyond eight).
fn status(core: &Core, now: Duration) {
    let n = core.len();
    let t = core
        .mission_time_s(now)
        .map_or("waiting".to_string(), |t| format!("t = {t:6.1} s"));
    if n > 8 {
        let engaged = (0..n).filter(|&k| core.status(k).phase == Phase::Engaged).count();
        let lost = (0..n).filter(|&k| core.status(k).link_lost).count();
        say(&format!(
            "[{:7.1} s] {t}  engaged {engaged}/{n}, links lost {lost}\n",
            now.as_secs_f64()
        ));
        return;
    }
    let mut line = format!("[{:7.1} s] {t} ", now.as_secs_f64());
    for k in 0..n {
        let s = core.status(k);
        let link = if s.link_lost {
            "LOST"
        } else if s.own_stale {
            "stale"
        } else {
            "ok"
        };
        line.push_str(&format!(
            " | {}: {:?} {} e1 {}",
            k + 1,
            s.phase,
            link,
            s.e1_m.map_or("-".into(), |e| format!("{e:.1} m"))
        ));
    }
    line.push('\n');
    say(&line);
}

/// The checks every live flight must pass (`mission::expect::live_checks`), and the
/// (bad, total) setpoint counts for the scenario's own expectations.
fn builtin_expectations(report: &ServiceReport, commanded: &[usize]) -> (Vec<Expectation>, (usize, usize)) {
    let engaged = commanded
        .iter()
        .filter(|&&k| {
            report
                .events
                .iter()
                .any(|(_, slot, e)| *slot == k && matches!(e, Event::Engaged { .. }))
        })
        .count();
    let setpoints = report
        .log
        .as_ref()
        .map_or((0, 0), |log| log.setpoint_checks(commanded));
    // (vehicle from 1, what happened) for every event `what` tells of.
    let told = |what: fn(&Event) -> Option<String>| -> Vec<(usize, String)> {
        report
            .events
            .iter()
            .filter_map(|(_, slot, e)| what(e).map(|w| (slot + 1, w)))
            .collect()
    };
    let trips = told(|e| match e {
        Event::GuardTripped { breach } => Some(breach.to_string()),
        _ => None,
    });
    let given_up = told(|e| match e {
        Event::NotEngaged { why } => Some(why.to_string()),
        _ => None,
    });
    (
        expect::live_checks((engaged, commanded.len()), &given_up, setpoints, &trips),
        setpoints,
    )
}

/// Starts the console if asked for, with the scenario's mission to judge live.
async fn start_console(args: &FlightArgs, s: &Scenario) -> Result<Option<skein::console::ServiceEnds>> {
    let Some(addr) = args.console.addr else {
        return Ok(None);
    };
    let mut ends = crate::commands::open_console(addr, &args.console).await?;
    ends.mission = Some(skein::console::live_mission(s));
    Ok(Some(ends))
}

/// `events.csv`: every session event of the flight, at its bridge time (s since the bridge
/// started, × the speed-up).
fn write_events(dir: &Path, s: &Scenario, events: &[(Duration, usize, Event)]) -> Result<()> {
    let mut text = String::from("bridge_s,slot,sysid,event\n");
    for (t, k, e) in events {
        let sysid = s.vehicles.get(*k).map_or(0, |v| v.system_id);
        let e = format!("{e:?}").replace('"', "'");
        text.push_str(&format!("{:.3},{},{sysid},\"{e}\"\n", t.as_secs_f64(), k + 1));
    }
    let path = dir.join("events.csv");
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
}

/// `latency.csv`: per second of the run (host time), the own-state samples the SITL sent
/// and how many had their setpoint back before the next sample.
fn write_latency(dir: &Path, l: &PerSecond) -> Result<()> {
    let deadline_ms = l.deadline.as_secs_f64() * 1e3;
    let mut text = String::from("second,samples,on_time,deadline_ms\n");
    for (k, (sent, on_time)) in l.seconds.iter().enumerate() {
        text.push_str(&format!("{k},{sent},{on_time},{deadline_ms}\n"));
    }
    let path = dir.join("latency.csv");
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
}

/// What the process knows of a finished flight besides the bridge's report.
struct RunFacts<'a> {
    wall_s: f64,
    /// `run`: the SITL time at which mission time started.
    mission_start_s: Option<f64>,
    /// `run`: the SITL's on-time counts.
    latency: Option<&'a PerSecond>,
}

/// Prints, writes and judges a finished flight.
fn finish(
    s: &Scenario,
    out: Option<&Path>,
    samples: &[FleetSample],
    report: &ServiceReport,
    commanded: &[usize],
    run: RunFacts<'_>,
) -> Result<ExitCode> {
    let RunFacts {
        wall_s,
        mission_start_s,
        latency,
    } = run;
    let log = report.log.as_ref().context("the service kept no steps")?;
    let mut result = record::live_result(s, samples, log, s.duration_s);
    result.metrics.mission_start_s = mission_start_s;
    let (mut expectations, setpoints) = builtin_expectations(report, commanded);
    let cx = skein::mission::expect::Context {
        events: &s.events,
        setpoints,
        infeasible: &s.infeasible,
    };
    expectations.extend(skein::mission::evaluate(&s.expects, &result.mission, &cx));
    result.metrics.expectations = expectations;
    say(&summary::sim_summary(&result.metrics, wall_s));
    let st = report.stats;
    let (samples_in, refused, sent, inconsistent) =
        (0..report.core.len()).fold((0, 0, 0, 0), |(a, b, c, d), k| {
            let x = report.core.session(k).stats();
            (
                a + x.samples,
                b + x.refused,
                c + x.setpoints_sent,
                d + x.inconsistent_heartbeats,
            )
        });
    let clock = report.core.clock().stats();
    let link = skein::report::metrics::LinkCounts {
        frames_in: st.frames_in,
        frames_out: st.frames_out,
        frames_rejected: st.rejected,
        unknown_systems: report.core.stats().unknown_system,
        ground_station_frames: report.core.stats().ground_station_frames,
        duplicate_sysids: report.core.stats().duplicate_system,
        clock_claims_refused: clock.claims_refused,
        samples_restamped: clock.samples_restamped,
        inconsistent_heartbeats: inconsistent,
        signing_refused: st.signing,
        sources_refused: st.sources_refused,
        setpoints_on_time: latency.and_then(|l| l.on_time_fraction()),
    };
    result.metrics.link = Some(link);
    say(&format!(
        "  own-state samples {samples_in} ({refused} refused), setpoints sent {sent}\n"
    ));
    say(&format!(
        "  frames in {}, out {}, rejected {}; unknown systems {}, ground-station frames {}, duplicate sysids {}\n",
        link.frames_in,
        link.frames_out,
        link.frames_rejected,
        link.unknown_systems,
        link.ground_station_frames,
        link.duplicate_sysids
    ));
    say(&format!(
        "  clock claims refused {}, samples restamped {}; inconsistent heartbeats {}\n",
        link.clock_claims_refused, link.samples_restamped, link.inconsistent_heartbeats
    ));
    if let Some(c) = &st.signing {
        say(&format!("  signing: frames refused {c}\n"));
    }
    if link.sources_refused > 0 {
        say(&format!(
            "  sources refused {} (a link keeps {} at most)\n",
            link.sources_refused,
            skein::bridge::transport::MAX_PEERS_PER_LINK
        ));
    }
    if let Some(f) = link.setpoints_on_time {
        say(&format!(
            "  setpoints on time {:.2} % (at the SITL, before the vehicle's next sample)\n",
            f * 100.0
        ));
    }
    say(&summary::expectations(&result.metrics));
    if let Some(dir) = out {
        write_outputs(dir, s, &result)?;
        write_events(dir, s, &report.events)?;
        if let Some(l) = latency {
            write_latency(dir, l)?;
        }
        say(&format!("wrote {}\n", dir.display()));
    }
    Ok(if result.metrics.expectations.iter().all(|e| e.passed) {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

fn service_options(args: &FlightArgs, s: &Scenario, speedup: f64) -> Result<ServiceOptions> {
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    Ok(ServiceOptions {
        speedup,
        duration: None,
        tlog: args.out.as_ref().map(|d| d.join("flight.tlog")),
        mission_duration_s: Some(s.duration_s),
        status_every: Duration::from_secs(2),
        relay_to: Vec::new(),
        epoch_sink: None,
        signing: None,
        infeasible: s.infeasible.clone(),
        step_log: Some(StepLog::new(s)),
    })
}

/// Signing for the bridge's `links`: each link's vehicles' key (`None` when no vehicle
/// signs), with a state file beside every key file. `relay_link`, for `fly --only`, is
/// the peer link that carries every other vehicle's frames, which one key must check.
fn signing_options(
    s: &Scenario,
    links: &[skein_protocol::connection::Connection],
    relay_link: Option<usize>,
) -> Result<Option<skein::bridge::service::SigningOptions>> {
    let mut keys = s.link_keys(links);
    if let Some(peer) = relay_link {
        let all: Vec<_> = (0..s.vehicles.len()).map(|k| s.vehicle_key(k)).collect();
        if all.windows(2).any(|w| w[0] != w[1]) {
            bail!(
                "--only relays every vehicle's frames over one peer link, which checks one key; \
                 these vehicles sign with different keys (fly them with one bridge instead)"
            );
        }
        keys[peer] = all.first().copied().flatten().cloned();
    }
    if keys.iter().all(Option::is_none) {
        return Ok(None);
    }
    Ok(Some(skein::bridge::service::SigningOptions {
        keys,
        state_files: s
            .key_files()
            .iter()
            .map(|f| skein::keyfile::state_path(f))
            .collect(),
    }))
}

pub fn run(args: &RunArgs) -> Result<ExitCode> {
    let s = prepare(&args.flight, args.speedup, |s| {
        s.vehicles
            .iter()
            .map(|v| v.impairment.latency_ms * 1e-3)
            .fold(0.0, f64::max)
    })?;
    let mut links = Vec::with_capacity(s.vehicles.len());
    for (k, v) in s.vehicles.iter().enumerate() {
        links.push(v.sitl_link.clone().with_context(|| {
            format!(
                "vehicle[{}] connects over {}, which the SITL cannot emulate; give it a sitl_connection",
                k + 1,
                v.connection
            )
        })?);
    }
    let (cfg, connections) = CoreConfig::for_scenario(&s, None);
    let core = Core::new(&s, cfg);
    let mut options = service_options(&args.flight, &s, args.speedup)?;
    options.signing = signing_options(&s, &connections, None)?;
    let epoch = Arc::new(std::sync::atomic::AtomicI64::new(i64::MIN));
    options.epoch_sink = Some(epoch.clone());
    // On time: before the vehicle's next sample, which (sped up) comes sooner in host time.
    let probe = Arc::new(Mutex::new(LatencyProbe::per_second(
        Instant::now(),
        Duration::from_secs_f64(1.0 / (s.sitl.telemetry_rate_hz * args.speedup)),
    )));
    let sitl_options = skein_sitl::net::SitlOptions {
        speedup: args.speedup,
        duration: None,
        gcs: s.sitl.gcs,
        impairments: s.vehicles.iter().map(|v| v.impairment.clone()).collect(),
        seed: s.seed,
        probe: Some(probe.clone()),
    };
    let vehicles = s.sitl_vehicles();
    // Each SITL vehicle flies in its own local frame, centred on its home; the truth is
    // judged in the mission frame.
    let homes_m: Vec<_> = s.vehicles.iter().map(|v| v.home_m).collect();
    let trace_rate_hz = s.trace_rate_hz;
    let truth: Arc<Mutex<Vec<TruthSample>>> = Arc::default();
    let start = Instant::now();
    let runtime = runtime()?;
    let report = runtime.block_on(async {
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let sink = truth.clone();
        let mut next_s = f64::NEG_INFINITY;
        let mut director = skein::mission::director::Director::new(&s, epoch.clone());
        let sitl = tokio::spawn(async move {
            skein_sitl::net::run_observed(
                vehicles,
                &links,
                &sitl_options,
                async {
                    let _ = stop_rx.await;
                },
                move |now, fleet: &mut skein_sitl::net::Fleet<'_>| {
                    director.observe(now, fleet);
                    // On the mission's trace grid (k / trace rate), where the bridge's
                    // step log keeps its periods; nothing before mission zero counts.
                    let Some(t) = director.mission_s(now) else { return };
                    if t >= next_s {
                        next_s = ((t * trace_rate_hz + 1e-9).floor() + 1.0) / trace_rate_hz;
                        let modes = director.modes(fleet);
                        let vs = fleet.vehicles();
                        let pos = vs
                            .iter()
                            .zip(&homes_m)
                            .map(|(v, home)| v.state().pos_neu_m + home)
                            .collect();
                        let speed = vs
                            .iter()
                            .map(|v| v.state().vel_neu_mps.norm())
                            .fold(f64::INFINITY, f64::min);
                        sink.lock().expect("truth lock").push((now, pos, speed, modes));
                    }
                },
            )
            .await
        });
        let console = start_console(&args.flight, &s).await?;
        let report =
            service::serve_with_console(core, &connections, &options, console, interrupted(), status).await;
        let _ = stop_tx.send(());
        let _ = sitl.await;
        report
    })?;
    let wall_s = start.elapsed().as_secs_f64();
    let clock = report.core.clock().clone();
    let samples: Vec<FleetSample> = if clock.epoch_us().is_some() {
        truth
            .lock()
            .expect("truth lock")
            .iter()
            .map(|(t, pos, speed, modes)| FleetSample {
                t_s: clock.mission_s(BOOT_UTC_USEC as i64 + t.as_micros() as i64),
                pos_neu_m: pos.clone(),
                min_speed_mps: *speed,
                modes: modes.clone(),
            })
            .collect()
    } else {
        Vec::new()
    };
    let mission_start_s = clock.epoch_us().map(|e| (e - BOOT_UTC_USEC as i64) as f64 * 1e-6);
    if let Some(t) = mission_start_s {
        say(&format!("mission time zero at {t:.3} s of SITL time\n"));
    }
    let commanded: Vec<usize> = (0..s.vehicles.len()).collect();
    let latency = probe.lock().expect("probe lock").counts().cloned();
    finish(
        &s,
        args.flight.out.as_deref(),
        &samples,
        &report,
        &commanded,
        RunFacts {
            wall_s,
            mission_start_s,
            latency: latency.as_ref(),
        },
    )
}

/// `--failsafe`: the parameter it writes stays on the vehicles after the flight, so it is
/// confirmed first (`--yes`, or a "y" at a terminal).
fn confirm_failsafe(s: &Scenario, choice: &str, yes: bool) -> Result<()> {
    let px4: Vec<String> = s
        .vehicles
        .iter()
        .filter(|v| v.flavour == skein_protocol::mode::Flavour::Px4)
        .map(|v| v.system_id.to_string())
        .collect();
    let question = format!(
        "--failsafe {choice}: set COM_OBL_RC_ACT = 5 (Hold) on PX4 vehicles {} where it is not (it stays set \
         after the flight); ArduPlanes are left as they are (they circle where they entered GUIDED)",
        if px4.is_empty() { "(none)".to_string() } else { px4.join(", ") }
    );
    if yes {
        eprintln!("{question}: confirmed by --yes");
        return Ok(());
    }
    use std::io::{BufRead, IsTerminal, Write};
    if !std::io::stdin().is_terminal() {
        bail!("{question}. Confirm with --yes (stdin is not a terminal to ask on)");
    }
    eprint!("{question}. Continue? [y/N] ");
    std::io::stderr().flush().ok();
    let mut answer = String::new();
    std::io::stdin().lock().read_line(&mut answer)?;
    if !matches!(answer.trim(), "y" | "Y" | "yes") {
        bail!("--failsafe not confirmed: nothing was changed");
    }
    Ok(())
}

pub fn fly(args: &FlyArgs) -> Result<ExitCode> {
    let s = prepare(&args.flight, args.speedup, |_| 0.0)?;
    let n = s.vehicles.len();
    let only = match args.only {
        Some(k) if k == 0 || k > n => bail!("--only {k}: the scenario has slots 1..={n}"),
        Some(k) => Some(k - 1),
        None => None,
    };
    let (mut cfg, mut connections) = CoreConfig::for_scenario(&s, only);
    if let Some(choice) = &args.failsafe {
        confirm_failsafe(&s, choice, args.yes)?;
        for session in cfg.sessions.iter_mut().filter(|c| c.commanded) {
            session.failsafe_hold = true;
        }
    }
    let mut options = service_options(&args.flight, &s, args.speedup)?;
    if let Some(k) = only {
        if s.bridge.epoch == scenario::Epoch::Engage {
            bail!(
                "--only needs a mission clock every bridge shares: set bridge.epoch to \"boot\" or a Unix time \
                 (\"engage\" would start each vehicle's trajectory at its own engagement)"
            );
        }
        if s.bridge.origin.is_none() && s.bridge.frame == skein::link::Placement::ByOrigin {
            tracing::warn!(
                "--only without `[bridge] origin`: each bridge anchors its mission frame at the first origin it \
                 hears, so vehicles from different homes would fly in different frames; set `[bridge] origin` \
                 to the same point in every bridge's scenario"
            );
        }
        // This process opens only its own vehicle's link (0) and its peer port (1), where
        // the other bridges relay their vehicles' state.
        connections = vec![
            s.vehicles[k].connection.clone(),
            skein_protocol::connection::Connection::UdpIn(s.vehicles[k].peer),
        ];
        let peer_link = 1;
        for (j, spec) in cfg.slots.iter_mut().enumerate() {
            spec.link = if j == k { 0 } else { peer_link };
        }
        cfg.links = connections.len();
        cfg.relay = Some(RelayRule {
            system_id: s.vehicles[k].system_id,
            from: cfg.slots[k].link,
            via: peer_link,
        });
        // Every other bridge hears every vehicle, as on a broadcast radio mesh: each
        // controller still uses only its graph neighbours, and each report sees the fleet.
        options.relay_to = (0..n).filter(|&j| j != k).map(|j| s.vehicles[j].peer).collect();
    }
    let sitl_side = s
        .events
        .iter()
        .filter(|e| {
            use skein::mission::Action;
            matches!(
                e.action,
                Action::LinkCut { .. }
                    | Action::LinkImpair { .. }
                    | Action::VehicleLoss { .. }
                    | Action::Reboot { .. }
                    | Action::PilotMode { .. }
            )
        })
        .count();
    if sitl_side > 0 {
        say(&format!(
            "note: {sitl_side} event(s) act on the emulated vehicles and links, which `skein fly` does not own; \
             use `skein run` (the bridge still carries out trajectory, formation and gains events)\n"
        ));
    }
    // With --only, link 1 is the peer link that the other bridges relay to.
    options.signing = signing_options(&s, &connections, only.map(|_| 1))?;
    let commanded: Vec<usize> = (0..n).filter(|&k| only.is_none_or(|o| o == k)).collect();
    let core = Core::new(&s, cfg);
    let start = Instant::now();
    let report = runtime()?.block_on(async {
        let console = start_console(&args.flight, &s).await?;
        service::serve_with_console(core, &connections, &options, console, interrupted(), status).await
    })?;
    let samples = report
        .log
        .as_ref()
        .map_or_else(Vec::new, |log| record::samples_from_log(&s, log));
    finish(
        &s,
        args.flight.out.as_deref(),
        &samples,
        &report,
        &commanded,
        RunFacts {
            wall_s: start.elapsed().as_secs_f64(),
            mission_start_s: None,
            latency: None,
        },
    )
}
