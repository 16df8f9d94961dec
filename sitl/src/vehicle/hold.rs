//! The vehicle's own guidance for hold, loiter and RTL: fly a circle of a given radius
//! around a centre, at the speed and altitude it had when the mode began.
//!
//! It is deliberately simple — a lateral-acceleration law on the circle plus altitude and
//! speed hold — so that a vehicle without offboard control keeps flying, as PX4's and
//! ArduPlane's loiter do. It outputs the wind-axes force F like any controller.

use crate::aircraft::{Airframe, Vec3, WindAxes, GRAVITY_MPS2};

/// A loiter: centre, radius, and the speed and altitude to hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Loiter {
    pub centre_neu_m: Vec3,
    pub radius_m: f64,
    pub speed_mps: f64,
    /// Circle clockwise seen from above (right turns), as both autopilots do by default.
    pub clockwise: bool,
}

/// Course convergence: how sharply the desired course bends towards the circle, per metre
/// of radial error, and how fast the course error is flown out, per second.
const CONVERGENCE_PER_M: f64 = 0.02;
const COURSE_GAIN_PER_S: f64 = 0.6;
const ALTITUDE_GAIN_PER_S2: f64 = 0.05;
const CLIMB_DAMPING_PER_S: f64 = 0.5;
const SPEED_GAIN_PER_S: f64 = 0.5;
/// Lateral demand limit, m/s² (the airframe's bank limit clips further).
const MAX_LATERAL_MPS2: f64 = 15.0;

fn wrap_pi(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

impl Loiter {
    /// The force that flies this loiter from the given true state: a vector-field course
    /// law on the circle, with altitude and speed hold. The caller maps it through the same
    /// limits as any setpoint.
    pub fn force(
        &self,
        pos_neu_m: &Vec3,
        vel_neu_mps: &Vec3,
        axes: &WindAxes,
        mass_kg: f64,
        airframe: &Airframe,
    ) -> Vec3 {
        let (north, east) = (
            pos_neu_m.x - self.centre_neu_m.x,
            pos_neu_m.y - self.centre_neu_m.y,
        );
        let dist = north.hypot(east);
        let bearing = east.atan2(north);
        let sense = if self.clockwise { 1.0 } else { -1.0 };
        // Tangent course, bent towards the circle: turning right of the clockwise tangent
        // points inwards, so outside the circle (dist > R) the course turns right.
        let tangent = bearing + sense * std::f64::consts::FRAC_PI_2;
        let desired = tangent + sense * (CONVERGENCE_PER_M * (dist - self.radius_m)).atan();
        let speed = vel_neu_mps.norm();
        let course_error = wrap_pi(desired - axes.chi_rad());
        let feedforward = sense * speed * speed / self.radius_m;
        let lateral_acc = (feedforward + COURSE_GAIN_PER_S * speed * course_error)
            .clamp(-MAX_LATERAL_MPS2, MAX_LATERAL_MPS2);
        let climb_acc =
            ALTITUDE_GAIN_PER_S2 * (self.centre_neu_m.z - pos_neu_m.z) - CLIMB_DAMPING_PER_S * vel_neu_mps.z;
        // L sin φ gives the lateral acceleration; L cos φ holds weight and the climb command.
        let side_n = mass_kg * lateral_acc;
        let up_n = mass_kg * (GRAVITY_MPS2 * axes.gamma_rad().cos() + climb_acc);
        let drag = airframe.drag_n(speed, side_n.hypot(up_n));
        let thrust = drag
            + mass_kg * (SPEED_GAIN_PER_S * (self.speed_mps - speed) + GRAVITY_MPS2 * axes.gamma_rad().sin());
        Vec3::new(thrust, side_n, up_n)
    }
}
