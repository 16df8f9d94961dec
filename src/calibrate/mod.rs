//! `skein calibrate` (issue #15): the mapping's calibration (C_L0, C_Lα, the thrust slope,
//! the engine lag) fitted from a tlog, of any flight or of a short identification
//! manoeuvre that Skein flies itself against the scenario's SITL vehicle.

pub mod fit;
pub mod manoeuvre;
pub mod tlog;

pub use fit::{fit, Calibration, FitError, Sample};
