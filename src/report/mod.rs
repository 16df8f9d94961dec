//! Run outputs: metrics (μ1, μ2, settle times), the CSV trace, and the figures.

pub mod events;
pub mod figures;
pub mod live;
pub mod metrics;
pub mod summary;
pub mod trace;
pub mod views;
