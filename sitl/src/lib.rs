//! Skein's emulated fixed-wing aircraft.
//!
//! `aircraft` is the one physics every part of Skein uses: the headless simulator, the SITL
//! vehicles, and the controller's *nominal* model (drag polar and wind-axes rotation β).
//! It is pure: no I/O, no clocks, no threads.
//!
//! `profile` compiles the time-varying fault, disturbance and gust profiles (expressions in
//! `t` and `i`) that the plant is driven by.
//!
//! Equation index (paper: "Distributed Adaptive Control for UAV Formation With Input
//! Saturation and Actuator Fault"):
//!
//! | Eq. | item |
//! |---|---|
//! | (1)–(3) | [`aircraft::point_mass::acceleration_neu`], [`aircraft::Plant::step`] |
//! | (4) | [`aircraft::aero::Airframe::drag_accel_force`] |
//! | (5) | [`aircraft::GRAVITY_NEU`] (erratum E1: ε = [0, 0, −g]) |
//! | (6), (7) | [`aircraft::WindAxes`] (β and βᵀ) |
//! | (25) | [`aircraft::FaultPlacement`] (Γ_i placement, erratum E9) |
//! | drag, §IV | [`aircraft::aero::Airframe::drag_n`] (erratum E6) |

pub mod aircraft;
pub mod mapping;
pub mod net;
pub mod profile;
pub mod seed;
pub mod vehicle;
