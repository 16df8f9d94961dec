//! Skein: a MAVLink offboard formation bridge for fixed-wing UAVs, implementing
//! "Distributed Adaptive Control for UAV Formation With Input Saturation and Actuator
//! Fault".
//!
//! - [`control`]: the pure control core (graph, trajectory, saturation, both laws).
//! - [`scenario`]: TOML scenarios, validated with errors that name file, field and reason.
//! - [`sim`]: the headless closed loop (controllers + the SITL's plant, no MAVLink).
//! - [`mission`]: scripted events and the expectations that make a mission a test.
//! - [`report`]: metrics (μ1, μ2), the CSV trace and the figures.
//! - [`sweep`]: Monte Carlo sweeps of a scenario across cores and shards.
//!
//! Equation index:
//!
//! | Eq. | item |
//! |---|---|
//! | (1)–(7) | `skein_sitl::aircraft` (model, drag, β) |
//! | (8)–(9) | [`control::ForceBounds::saturate`] |
//! | (12)–(21) | [`control::Backstepping`] (compensated form; `Literal` as printed) |
//! | (14) | [`control::consensus_terms`] |
//! | (16), (22) | [`control::lyapunov`] |
//! | (25) | `skein_sitl::aircraft::FaultPlacement` |
//! | (26)–(32) | [`control::FaultTolerant`] |
//! | (3) inverted (force a path needs) | [`control::FlightEnvelope::needs`] |
//! | μ1, μ2 (§IV) | [`report::metrics`] |

pub mod bridge;
pub mod calibrate;
pub mod console;
pub mod control;
pub mod cpu;
pub mod fuzzing;
pub mod guard;
pub mod keyfile;
pub mod link;
pub mod mission;
pub mod replay;
pub mod report;
pub mod scenario;
pub mod sim;
pub mod sweep;
pub mod trim;
