//! The subcommands' glue: load, run, write, print.

use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use skein::report::RunResult;
use skein::report::{self, summary};
use skein::scenario::{self, Scenario};
use skein::sim::{self, RunOptions};

use crate::cli::{SimArgs, SitlArgs};

/// Writes to stdout; a closed pipe (`skein sim … | head`) ends the output quietly instead
/// of panicking.
pub fn say(text: &str) {
    use std::io::Write;
    let _ = std::io::stdout().lock().write_all(text.as_bytes());
}

fn run_one(s: &Scenario, args: &SimArgs, quiet: bool) -> (RunResult, f64) {
    let options = RunOptions {
        duration_s: args.duration,
        seed: args.seed,
        record_trace: args.out.is_some(),
    };
    let start = Instant::now();
    let duration_s = args.duration.unwrap_or(s.duration_s);
    let bar = crate::progress::bar(
        (duration_s * 10.0).round() as u64,
        quiet,
        "{bar:40} {msg} of simulated time  {elapsed} elapsed",
    );
    let result = sim::run_reporting(s, &options, |t_s| {
        bar.set_position((t_s * 10.0).round() as u64);
        bar.set_message(format!("{t_s:.1} s"));
    });
    bar.finish_and_clear();
    (result, start.elapsed().as_secs_f64())
}

pub fn sim(args: &SimArgs, quiet: bool) -> Result<ExitCode> {
    let primary = skein::sweep::load_with_sets(&args.scenario, &args.set)?;
    if let Some(d) = args.duration {
        if let Some((_, reason)) = primary.work_problem(d) {
            anyhow::bail!("--duration {d}: {reason}");
        }
    }
    let other = args.compare.as_deref().map(scenario::load).transpose()?;
    let (result, wall_s) = run_one(&primary, args, quiet);
    say(&summary::sim_summary(&result.metrics, wall_s));
    say(&summary::expectations(&result.metrics));
    let compared = other.map(|s| {
        let (r, w) = run_one(&s, args, quiet);
        say(&summary::sim_summary(&r.metrics, w));
        (s, r)
    });
    if let Some(out) = &args.out {
        write_outputs(out, &primary, &result)?;
        if let Some((s, r)) = &compared {
            let dir = out.join(format!("compare-{}", s.name));
            write_outputs(&dir, s, r)?;
            report::figures::comparison(
                out,
                &[(&primary.name, &result.series), (&s.name, &r.series)],
                &primary.event_markers(),
            )
            .context("drawing the comparison figures")?;
        }
        say(&format!("wrote {}\n", out.display()));
    }
    let failed = result.metrics.expectations.iter().filter(|e| !e.passed).count();
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        say(&format!("{failed} expectation(s) failed\n"));
        ExitCode::from(1)
    })
}

pub fn write_outputs(dir: &Path, s: &Scenario, result: &RunResult) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let json = serde_json::to_string_pretty(&result.metrics)?;
    std::fs::write(dir.join("metrics.json"), json + "\n")
        .with_context(|| format!("writing {}/metrics.json", dir.display()))?;
    let mut markers = s.event_markers();
    // The safety filter's activity goes on every time axis too.
    markers.extend(report::separation::activity_markers(&result.separation, 0.5, 8));
    markers.sort_by(|a, b| a.0.total_cmp(&b.0));
    let header = s.report_header();
    let mut drawn = Vec::new();
    if let Some(trace) = &result.trace {
        trace
            .write_csv(&dir.join("trace.csv"))
            .with_context(|| format!("writing {}/trace.csv", dir.display()))?;
        drawn = report::figures::run_figures(dir, &header, trace, &result.series, &markers)
            .context("drawing the figures")?;
    }
    if let (Some(sep), false) = (&result.metrics.separation, result.separation.is_empty()) {
        drawn.push(
            report::figures::separation_figure(
                dir,
                &header,
                &result.separation,
                sep.min_separation_m,
                &markers,
            )
            .context("drawing the separation figure")?,
        );
    }
    report::html::write(dir, &header, &result.metrics, &drawn, &markers)
        .with_context(|| format!("writing {}/{}", dir.display(), report::html::FILE_NAME))?;
    Ok(())
}

pub fn sitl(args: &SitlArgs) -> Result<ExitCode> {
    let mut s = scenario::load(&args.scenario)?;
    if let Some(path) = &args.key_file {
        s.use_key_file(path).map_err(anyhow::Error::msg)?;
    }
    let vehicles = s.sitl_vehicles();
    let mut links = Vec::with_capacity(s.vehicles.len());
    for (k, v) in s.vehicles.iter().enumerate() {
        let link = v.sitl_link.clone().with_context(|| {
            format!(
                "vehicle[{}] connects over {}, which the SITL cannot emulate; give it a sitl_connection",
                k + 1,
                v.connection
            )
        })?;
        say(&format!(
            "vehicle sysid {} ({:?}) on {:?}\n",
            v.system_id, v.flavour, link
        ));
        links.push(link);
    }
    if let Some(gcs) = s.sitl.gcs {
        say(&format!("shared GCS link: udpout:{gcs}\n"));
    }
    anyhow::ensure!(args.instances != Some(0), "--instances must be at least 1");
    let instances = args
        .instances
        .unwrap_or_else(|| skein_sitl::net::instances_for(links.len()))
        .min(links.len().max(1));
    if instances > 1 {
        say(&format!(
            "{instances} SITL instances, about {} vehicles each\n",
            links.len().div_ceil(instances)
        ));
    }
    let options = skein_sitl::net::SitlOptions {
        speedup: args.speedup,
        duration: args.duration.map(std::time::Duration::from_secs_f64),
        gcs: s.sitl.gcs,
        impairments: s.vehicles.iter().map(|v| v.impairment.clone()).collect(),
        seed: s.seed,
        probe: None,
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let (vehicles, stats) = runtime.block_on(async {
        let shutdown = async {
            let _ = tokio::signal::ctrl_c().await;
        };
        match args.console.addr {
            None => {
                Ok(skein_sitl::net::run_instances(vehicles, &links, &options, instances, shutdown).await?)
            }
            Some(addr) => {
                anyhow::ensure!(
                    args.instances.unwrap_or(1) == 1,
                    "--console watches one SITL instance; leave out --instances"
                );
                let ends = open_console(addr, &args.console).await?;
                Ok(sitl_with_console(vehicles, &links, &options, ends, args.speedup, shutdown).await?)
            }
        }
    })?;
    say(&format!(
        "stopped at {:.1} s simulated; {} frames received, {} rejected\n",
        vehicles.first().map_or(0.0, |v| v.time().as_secs_f64()),
        stats.frames,
        stats.rejected
    ));
    Ok(ExitCode::SUCCESS)
}

/// Serves the console on `addr` and says where it is (with its token, if it needs one).
pub async fn open_console(
    addr: std::net::SocketAddr,
    args: &crate::cli::ConsoleArgs,
) -> Result<skein::console::ServiceEnds> {
    let (console, ends) = skein::console::start(addr, args.remote, &args.names).await?;
    let url = match &console.token {
        Some(t) => format!("http://{}/?token={t}", console.addr),
        None => format!("http://{}/", console.addr),
    };
    say(&format!("console: {url}\n"));
    Ok(ends)
}

/// The SITL in one instance, its vehicles shown on the console 10 times a second (host
/// time) and the operator's hold or RTL carried out as their pilot's switch.
async fn sitl_with_console(
    vehicles: Vec<skein_sitl::vehicle::Vehicle>,
    links: &[skein_protocol::connection::Connection],
    options: &skein_sitl::net::SitlOptions,
    ends: skein::console::ServiceEnds,
    speedup: f64,
    shutdown: impl std::future::Future<Output = ()>,
) -> std::io::Result<(
    Vec<skein_sitl::vehicle::Vehicle>,
    skein_protocol::codec::DecodeStats,
)> {
    use skein::console::{sitl, Request};
    let (views, mut commands) = (ends.views, ends.commands);
    let every = std::time::Duration::from_secs_f64(0.1 * speedup);
    let mut next = std::time::Duration::ZERO;
    skein_sitl::net::run_observed(vehicles, links, options, shutdown, move |now, fleet| {
        while let Ok(c) = commands.try_recv() {
            let answer = match c.request {
                Request::Operate { slot, action } if slot < fleet.vehicles().len() => {
                    sitl::operate(now, fleet.vehicle_mut(slot), action)
                }
                Request::Operate { slot, .. } => Err(skein::bridge::view::Refusal {
                    field: "slot",
                    reason: format!("no vehicle {}", slot + 1),
                }),
                Request::Dismiss { id } => Err(skein::bridge::view::Refusal {
                    field: "id",
                    reason: format!("no alert {id} (the SITL raises none)"),
                }),
                Request::Replay(_) => Err(skein::console::not_a_replay()),
            };
            let _ = c.reply.send(answer);
            next = now;
        }
        if now >= next {
            next = now + every;
            views.send_replace(std::sync::Arc::new(sitl::view(now, fleet.vehicles())));
        }
    })
    .await
}

/// `skein calibrate`: fits the calibration from `--tlog`, or from a manoeuvre it flies.
pub fn calibrate(args: &crate::cli::CalibrateArgs) -> Result<ExitCode> {
    let s = skein::scenario::load(&args.scenario)?;
    let k = args
        .vehicle
        .checked_sub(1)
        .filter(|k| *k < s.vehicles.len())
        .ok_or_else(|| {
            anyhow::anyhow!(
                "--vehicle {}: the scenario has vehicles 1..={}",
                args.vehicle,
                s.vehicles.len()
            )
        })?;
    let path = match &args.tlog {
        Some(p) => p.clone(),
        None => {
            let p = args.out.clone().unwrap_or_else(|| "identification.tlog".into());
            skein::calibrate::manoeuvre::fly(&s, k, &p)
                .with_context(|| format!("writing {}", p.display()))?;
            say(&format!(
                "flew the {} s identification manoeuvre with vehicle {}: {}\n",
                skein::calibrate::manoeuvre::DURATION_S,
                k + 1,
                p.display()
            ));
            p
        }
    };
    let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
    let samples = skein::calibrate::tlog::samples(&bytes, s.vehicles[k].system_id);
    let c = skein::calibrate::fit(&samples, s.vehicles[k].mass_kg, &s.plant.airframe)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    say(&c.config_lines());
    if let Some(m) = &s.plant.airframe_model {
        let (lo, hi) = c.throttle_range;
        let slope =
            (m.thrust.thrust_n(hi, c.airspeed_mps) - m.thrust.thrust_n(lo, c.airspeed_mps)) / (hi - lo);
        say(&format!(
            "# the airframe plant's truth: cl0 = {:.4}, cl_alpha_per_rad = {:.4}, {:.0} N per unit throttle there, engine lag {:.1} s\n",
            m.cl0, m.cl_alpha_per_rad, slope, m.engine_tau_s
        ));
    }
    Ok(ExitCode::SUCCESS)
}

/// `skein tune`: the scaled-down candidates, flown headless; the best printed.
pub fn tune(scenario: &Path) -> Result<ExitCode> {
    let s = skein::scenario::load(scenario)?;
    let candidates = skein::sim::tune::tune(&s);
    let settle = |c: &skein::sim::tune::Candidate| {
        c.rehearsal
            .mu1_settle_1m_s
            .map_or("never".to_string(), |t| format!("{t:.1} s"))
    };
    say(&format!(
        "{} candidates flown headless (k2, k3, λ × scale; weights × scale; k1 × scale):\n",
        candidates.len()
    ));
    for c in candidates.iter().take(5) {
        say(&format!(
            "  gains × {:<6} weights × {:<5} k1 × {:<4} thrust axis × {:<4} μ1 < 1 m after {:>8}, final {:.3} m, {}\n",
            c.gain_scale,
            c.weight_scale,
            c.k1_scale,
            c.thrust_axis_scale,
            settle(c),
            c.rehearsal.mu1_final_m,
            c.verdict()
        ));
    }
    match candidates.first().filter(|c| c.passes()) {
        Some(best) => {
            if let Some(slow) = best.slow_engine.as_ref().filter(|_| !best.robust()) {
                eprintln!(
                    "{}: warning: no candidate passes the rehearsal with the engine {}× slower than calibrated (the best ends at μ1 {:.2} m): an engine slower than its calibration, or of higher order, may hold the throttle in a limit cycle with these gains; measure its lag (skein calibrate)",
                    s.source,
                    skein::sim::tune::ENGINE_LAG_MARGIN,
                    slow.rehearsal.mu1_final_m
                );
            }
            say(&format!(
                "\n# proposed by skein tune (μ1 < 1 m after {}):\n{}",
                settle(best),
                best.config_lines()
            ));
            Ok(ExitCode::SUCCESS)
        }
        None => {
            eprintln!("{}: no candidate passes the rehearsal; lower the initial errors, or calibrate the mapping (skein calibrate)", s.source);
            Ok(ExitCode::from(1))
        }
    }
}
