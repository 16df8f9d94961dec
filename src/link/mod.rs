//! SANS-IO per-vehicle link logic for the bridge: validated own-state samples from
//! telemetry, and the session that discovers, engages, guards and releases a vehicle.

pub mod failsafe;
pub mod origin;
pub mod quality;
pub mod reboot;
pub mod session;
pub mod telemetry;

pub use session::{Event, NotEngaged, Phase, Placement, Session, SessionConfig, SessionStats};
