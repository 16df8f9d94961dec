//! Run outputs: metrics (μ1, μ2, settle times), the CSV trace, the figures, and the HTML
//! report that gathers them.

pub mod events;
pub mod figures;
pub mod header;
pub mod html;
pub mod metrics;
pub mod plot;
mod result;
pub mod separation;
pub mod summary;
pub mod trace;
pub mod views;

pub use result::RunResult;
