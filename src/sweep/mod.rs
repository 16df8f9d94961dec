//! Monte Carlo sweeps (`skein sweep`): many runs of one scenario, each with its own seed
//! and its own draw of the varied values, flown across cores and, for big sweeps, across
//! processes or machines (`--shard I/N`, joined by `--merge`).
//!
//! Everything about run r is a function of (base seed, r): its seed ([`skein_sitl::seed::run_seed`]),
//! which drives its sensor noise and its draws ([`vary`]). So results do not depend on
//! threads or shards, and a run can be flown alone again with `skein sim --seed S --set
//! KEY=VALUE…` ([`summary::reproduce`]). The outputs are `runs.csv` (one row per run,
//! [`rows`]) and `summary.json` ([`summary`]), which is computed from the rows only: a
//! merge of shards writes the same bytes as the unsharded sweep.

pub mod merge;
pub mod plan;
pub mod rows;
pub mod run;
pub mod summary;
pub mod vary;

use std::path::Path;

use thiserror::Error;

pub use plan::{load_with_sets, Header, Plan, PlanArgs, Shard};
pub use rows::Row;
pub use summary::Summary;

use crate::scenario::ScenarioError;

#[derive(Debug, Error)]
pub enum SweepError {
    /// The scenario file as written.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error(transparent)]
    Vary(#[from] vary::VaryError),
    /// A run whose drawn values the scenario rejects (the reason is the source).
    #[error("run {run} (seed {seed}) with {values}")]
    Run {
        run: u64,
        seed: u64,
        values: String,
        source: ScenarioError,
    },
    #[error("{0}")]
    Usage(String),
    #[error("{0}")]
    Merge(String),
    #[error("{path}")]
    Io { path: String, source: std::io::Error },
    #[error("{path}")]
    Csv { path: String, source: csv::Error },
}

/// Writes `runs.csv` and `summary.json` for `rows` (sorted by run) into `dir`; returns the
/// summary.
pub fn write_outputs(dir: &Path, header: &Header, rows: &[Row]) -> Result<Summary, SweepError> {
    let io = |path: &Path| {
        let path = path.display().to_string();
        move |source| SweepError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    rows::write_csv(&dir.join("runs.csv"), &header.columns, rows)?;
    let summary = Summary::from_rows(header, rows);
    let json = serde_json::to_string_pretty(&summary).expect("the summary serializes");
    let path = dir.join("summary.json");
    std::fs::write(&path, json + "\n").map_err(io(&path))?;
    Ok(summary)
}
