//! `skein sweep`: flags → a validated plan (or a merge), then the runs across cores with a
//! progress bar on a terminal, the outputs and the printed summary.
//!
//! Exit codes: 0 ok; 1 when more runs failed (diverged or failed an expectation) than
//! `--max-failures` (default 0), after writing everything; 2 usage, config or I/O error.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use indicatif::ProgressBar;
use skein::sweep::{self, Plan, PlanArgs, Shard, Summary};

use crate::cli::SweepArgs;
use crate::commands::say;

/// What the flags ask for, checked.
enum Mode {
    Fly {
        plan: Box<Plan>,
        out: Option<PathBuf>,
        jobs: Option<usize>,
    },
    Merge {
        dirs: Vec<PathBuf>,
        out: PathBuf,
    },
}

fn mode(args: &SweepArgs) -> Result<Mode> {
    if !args.merge.is_empty() {
        let out = args
            .out
            .clone()
            .context("--merge needs --out DIR for the merged output")?;
        return Ok(Mode::Merge {
            dirs: args.merge.clone(),
            out,
        });
    }
    let scenario = args.scenario.as_deref().context("a scenario file is needed")?;
    let shard = args.shard.as_deref().map(Shard::parse).transpose()?;
    if args.jobs == Some(0) {
        anyhow::bail!("--jobs must be at least 1");
    }
    let plan = Plan::load(
        scenario,
        &PlanArgs {
            vary: &args.vary,
            runs: args.runs.context("--runs N is needed")?,
            seed: args.seed,
            duration_s: args.duration,
            shard,
        },
    )?;
    Ok(Mode::Fly {
        plan: Box::new(plan),
        out: args.out.clone(),
        jobs: args.jobs,
    })
}

fn progress(total: usize, quiet: bool) -> ProgressBar {
    crate::progress::bar(
        total as u64,
        quiet,
        "{bar:40} {pos}/{len} runs  {elapsed} elapsed, ~{eta} left",
    )
}

pub fn sweep(args: &SweepArgs, quiet: bool) -> Result<ExitCode> {
    let summary = match mode(args)? {
        Mode::Merge { dirs, out } => {
            let (header, rows) = sweep::merge::merge(&dirs)?;
            let summary = sweep::write_outputs(&out, &header, &rows)?;
            say(&summary.text());
            say(&format!(
                "merged {} directories into {}\n",
                dirs.len(),
                out.display()
            ));
            summary
        }
        Mode::Fly { plan, out, jobs } => {
            let bar = progress(plan.runs().len(), quiet);
            let start = Instant::now();
            let fly = || sweep::run::run(&plan, &|| bar.inc(1));
            let rows = match jobs {
                Some(n) => rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .context("starting the worker threads")?
                    .install(fly),
                None => fly(),
            }?;
            bar.finish_and_clear();
            let wall_s = start.elapsed().as_secs_f64();
            let summary = match &out {
                Some(dir) => sweep::write_outputs(dir, &plan.header, &rows)?,
                None => Summary::from_rows(&plan.header, &rows),
            };
            say(&summary.text());
            say(&format!(
                "{} runs in {wall_s:.1} s ({:.1} runs/s on {} threads){}\n",
                rows.len(),
                rows.len() as f64 / wall_s,
                jobs.unwrap_or_else(rayon::current_num_threads),
                out.map_or(String::new(), |d| format!("; wrote {}", d.display()))
            ));
            summary
        }
    };
    Ok(if summary.failed as u64 > args.max_failures {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    })
}
