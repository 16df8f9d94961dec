//! The SITL's I/O: UDP and TCP links, link impairments, the simulated clock, and the loop
//! that steps the sans-IO vehicles and moves their messages.

pub mod impair;
mod instances;
pub mod probe;
mod run;
mod rx_stamp;
pub mod tcp;

pub use instances::{instances_for, run_instances, VEHICLES_PER_INSTANCE};
pub use run::{run, run_observed, Fleet, SitlOptions};
