//! The subcommands' glue: load, run, write, print.

use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use skein::report::{self, summary};
use skein::scenario::{self, Scenario};
use skein::sim::{self, RunOptions, SimResult};

use crate::cli::{SimArgs, SitlArgs};

/// Writes to stdout; a closed pipe (`skein sim … | head`) ends the output quietly instead
/// of panicking.
pub fn say(text: &str) {
    use std::io::Write;
    let _ = std::io::stdout().lock().write_all(text.as_bytes());
}

fn run_one(s: &Scenario, args: &SimArgs) -> (SimResult, f64) {
    let options = RunOptions {
        duration_s: args.duration,
        seed: args.seed,
        record_trace: args.out.is_some(),
    };
    let start = Instant::now();
    let result = sim::run(s, &options);
    (result, start.elapsed().as_secs_f64())
}

pub fn sim(args: &SimArgs) -> Result<ExitCode> {
    if let Some(d) = args.duration {
        anyhow::ensure!(
            d.is_finite() && d > 0.0,
            "--duration must be a positive number of seconds, got {d}"
        );
    }
    let primary = scenario::load(&args.scenario)?;
    let other = args.compare.as_deref().map(scenario::load).transpose()?;
    let (result, wall_s) = run_one(&primary, args);
    say(&summary::sim_summary(&result.metrics, wall_s));
    let compared = other.map(|s| {
        let (r, w) = run_one(&s, args);
        say(&summary::sim_summary(&r.metrics, w));
        (s, r)
    });
    if let Some(out) = &args.out {
        write_outputs(out, &primary, &result)?;
        if let Some((s, r)) = &compared {
            let dir = out.join(format!("compare-{}", s.name));
            write_outputs(&dir, s, r)?;
            report::figures::comparison(out, &[(&primary.name, &result.series), (&s.name, &r.series)])
                .context("drawing the comparison figures")?;
        }
        say(&format!("wrote {}\n", out.display()));
    }
    Ok(ExitCode::SUCCESS)
}

fn write_outputs(dir: &Path, s: &Scenario, result: &SimResult) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let json = serde_json::to_string_pretty(&result.metrics)?;
    std::fs::write(dir.join("metrics.json"), json + "\n")
        .with_context(|| format!("writing {}/metrics.json", dir.display()))?;
    if let Some(trace) = &result.trace {
        trace
            .write_csv(&dir.join("trace.csv"))
            .with_context(|| format!("writing {}/trace.csv", dir.display()))?;
        report::figures::run_figures(dir, s, trace, &result.series).context("drawing the figures")?;
    }
    Ok(())
}

/// The SITL vehicles a scenario describes.
pub fn sitl_vehicles(s: &Scenario) -> Vec<skein_sitl::vehicle::Vehicle> {
    use skein_sitl::aircraft::SensorNoise;
    use skein_sitl::vehicle::{Vehicle, VehicleConfig, VehicleProfiles};
    s.vehicles
        .iter()
        .enumerate()
        .map(|(k, v)| {
            let mut cfg = VehicleConfig::px4(v.system_id, v.mass_kg, v.initial);
            cfg.flavour = v.flavour;
            cfg.airframe = s.plant.airframe;
            cfg.placement = s.plant.placement;
            cfg.limits.max_thrust_n = s.bounds().hi_n.x;
            cfg.plant_dt = std::time::Duration::from_secs_f64(1.0 / s.plant_rate_hz);
            cfg.telemetry_rate_hz = s.sitl.telemetry_rate_hz;
            cfg.inner_loop_tau = std::time::Duration::from_secs_f64(s.sitl.inner_loop_tau_s);
            cfg.loiter_radius_m = s.sitl.loiter_radius_m;
            cfg.offboard_loss = std::time::Duration::from_secs_f64(s.sitl.offboard_loss_s);
            cfg.guided_timeout = std::time::Duration::from_secs_f64(s.sitl.guided_timeout_s);
            cfg.start_external = s.sitl.start_offboard_ready;
            let mut vehicle = Vehicle::new(cfg);
            let i = k + 1;
            vehicle.set_profiles(VehicleProfiles {
                effectiveness: s.plant.effectiveness.bind_vehicle(i),
                disturbance_n: s.plant.disturbance_n.bind_vehicle(i),
                gust_neu_mps: s.plant.gust_neu_mps.bind_vehicle(i),
            });
            if s.plant.pos_sigma_m > 0.0 || s.plant.vel_sigma_mps > 0.0 {
                vehicle.set_noise(SensorNoise::new(
                    s.plant.pos_sigma_m,
                    s.plant.vel_sigma_mps,
                    s.seed,
                    k as u64,
                ));
            }
            vehicle
        })
        .collect()
}

pub fn sitl(args: &SitlArgs) -> Result<ExitCode> {
    anyhow::ensure!(
        args.speedup.is_finite() && args.speedup > 0.0,
        "--speedup must be a positive number, got {}",
        args.speedup
    );
    if let Some(d) = args.duration {
        anyhow::ensure!(
            d.is_finite() && d > 0.0,
            "--duration must be a positive number of seconds, got {d}"
        );
    }
    let s = scenario::load(&args.scenario)?;
    let vehicles = sitl_vehicles(&s);
    let links: Vec<_> = s.vehicles.iter().map(|v| v.link.clone()).collect();
    for v in &s.vehicles {
        say(&format!(
            "vehicle sysid {} ({:?}) on {:?}\n",
            v.system_id, v.flavour, v.link
        ));
    }
    if let Some(gcs) = s.sitl.gcs {
        say(&format!("shared GCS link: udpout:{gcs}\n"));
    }
    let options = skein_sitl::net::SitlOptions {
        speedup: args.speedup,
        duration: args.duration.map(std::time::Duration::from_secs_f64),
        gcs: s.sitl.gcs,
        impairments: s.vehicles.iter().map(|v| v.impairment.clone()).collect(),
        seed: s.seed,
    };
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let (vehicles, stats) = runtime.block_on(async {
        let shutdown = async {
            let _ = tokio::signal::ctrl_c().await;
        };
        skein_sitl::net::run(vehicles, &links, &options, shutdown).await
    })?;
    say(&format!(
        "stopped at {:.1} s simulated; {} frames received, {} rejected\n",
        vehicles.first().map_or(0.0, |v| v.time().as_secs_f64()),
        stats.frames,
        stats.rejected
    ));
    Ok(ExitCode::SUCCESS)
}
