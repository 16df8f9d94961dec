//! SANS-IO per-vehicle link logic for the bridge (issue #4). So far: turning a vehicle's
//! telemetry into validated own-state samples.

pub mod telemetry;
