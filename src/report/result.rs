//! What a run leaves for its report, whether headless (`sim::run`) or live
//! (`bridge::record::live_result`): the report reads only this and a
//! [`RunHeader`](super::metrics::RunHeader), never a simulation or a bridge.

use super::metrics::{MetricSample, Metrics};
use super::trace::Trace;
use crate::mission::MissionSample;

/// Everything a run produces.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub metrics: Metrics,
    pub series: Vec<MetricSample>,
    pub trace: Option<Trace>,
    /// The fleet at the trace rate, as the expectations saw it (empty without a mission:
    /// the separation metric is quadratic in the fleet, and nothing would read it).
    pub mission: Vec<MissionSample>,
    /// With `[safety]`: the smallest separation and the filter's activity at the trace
    /// rate (empty without).
    pub separation: Vec<super::separation::SeparationSample>,
}
