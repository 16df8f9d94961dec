//! The subcommands' glue: load, run, write, print.

use std::path::Path;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use skein::report::{self, summary};
use skein::scenario::{self, Scenario};
use skein::sim::{self, RunOptions, SimResult};

use crate::cli::SimArgs;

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
    print!("{}", summary::sim_summary(&result.metrics, wall_s));
    let compared = other.map(|s| {
        let (r, w) = run_one(&s, args);
        print!("{}", summary::sim_summary(&r.metrics, w));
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
        println!("wrote {}", out.display());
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
