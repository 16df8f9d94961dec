//! Figures (todo).
use std::path::Path;

use crate::report::metrics::MetricSample;
use crate::report::trace::Trace;
use crate::scenario::Scenario;

pub type FigResult = Result<(), String>;

pub fn run_figures(
    _dir: &Path,
    _s: &Scenario,
    _trace: &Trace,
    _series: &[MetricSample],
) -> anyhow::Result<()> {
    Ok(())
}

pub fn comparison(_dir: &Path, _runs: &[(&str, &Vec<MetricSample>)]) -> anyhow::Result<()> {
    Ok(())
}
