//! The paper's point-mass fixed-wing model (Eq. 1–7) and everything the plant needs around
//! it: the drag polar, the wind-axes rotation β, actuator effectiveness Γ_i(t),
//! disturbances d_i(t), gusts, seeded sensor noise, and a fixed-step RK4 integrator.
//!
//! Frame: x north, y east, z up (NEU), metres. χ is the heading from north towards east, γ
//! the flight-path angle (positive climbing), φ the bank angle (positive right).

pub mod aero;
pub mod airframe_plant;
pub mod lanes;
pub mod noise;
pub mod plant;
pub mod point_mass;
pub mod thrust;
pub mod wind_axes;

pub use aero::Airframe;
pub use noise::{Measurement, SensorNoise};
pub use plant::{FaultPlacement, Plant, PlantInputs};
pub use point_mass::{acceleration_neu, force_from_acceleration, PointMassState, GRAVITY_MPS2, GRAVITY_NEU};
pub use thrust::{CurveError, ThrustCurve};
pub use wind_axes::{WindAxes, WIND_AXES_MIN_SPEED_MPS};

/// Three-vector of f64, used for every position, velocity and force.
pub type Vec3 = nalgebra::Vector3<f64>;
