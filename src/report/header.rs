//! What the figures and the HTML report show of a run's scenario, beside its metrics. The
//! scenario builds it (`Scenario::report_header`), so the report reads no scenario itself.

use crate::control::{ForceBounds, Graph};

/// Which of the paper's laws flew the run: it decides the figures of its estimates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Law {
    /// Controller (20), with the command filter ξ.
    Backstepping,
    /// Controller (26), with θ̂ and D̂.
    FaultTolerant,
}

impl Law {
    /// As the figures' titles name it.
    pub fn label(self) -> &'static str {
        match self {
            Law::Backstepping => "controller (20)",
            Law::FaultTolerant => "controller (26)",
        }
    }
}

/// The scenario as the report shows it.
#[derive(Debug, Clone)]
pub struct ReportHeader {
    pub name: String,
    /// The file it came from.
    pub source: String,
    pub description: String,
    /// The scenario's own duration (a run may be shorter), s.
    pub duration_s: f64,
    pub trace_rate_hz: f64,
    pub law: Law,
    /// Whether neighbours' errors enter the law (c_ij ≠ 0).
    pub information_exchange: bool,
    /// The force box of Eq. (9).
    pub bounds: ForceBounds,
    /// The graph, for the edges in the table and the views.
    pub graph: Graph,
    /// The whole configuration as `skein check` prints it.
    pub configuration: String,
}
