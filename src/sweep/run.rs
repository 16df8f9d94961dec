//! Flies a plan's runs across cores. Runs are independent, each seeded by its index
//! alone, so the rows do not depend on the thread count or on the sharding.

use rayon::prelude::*;

use super::plan::Plan;
use super::rows::Row;
use super::SweepError;
use crate::sim::{self, RunOptions};

/// Flies every run of `plan` (this shard's), calling `on_done` after each one; the rows
/// come back in run order. Every run's scenario is validated before any flies, so a bad
/// variation is an error up front, naming the first run that has it.
pub fn run(plan: &Plan, on_done: &(dyn Fn() + Sync)) -> Result<Vec<Row>, SweepError> {
    let runs = plan.runs();
    // Building is cheap next to flying; the scenarios are not kept, to keep memory flat.
    let checked: Vec<Result<(), SweepError>> = runs.par_iter().map(|&r| plan.prepare(r).map(drop)).collect();
    checked.into_iter().collect::<Result<(), _>>()?;
    let options = |seed| RunOptions {
        duration_s: plan.header.duration_s,
        seed: Some(seed),
        record_trace: false,
    };
    runs.par_iter()
        .map(|&r| {
            let p = plan.prepare(r)?;
            let result = sim::run(&p.scenario, &options(p.seed));
            on_done();
            Ok(Row::new(p.run, p.seed, p.values, &result.metrics))
        })
        .collect()
}
