//! What the autopilot can actually deliver of a force: the force-bound box of Eq. (8) is
//! not the only limit between the law and the wing. The mapping (`skein_sitl::mapping`)
//! turns F = [T, L sin φ, L cos φ] into a bank, a pitch and a throttle, and clips each: at
//! the bank limit it keeps the vertical force and gives up side force (at 45° of bank, a
//! 0.3 kg PX4 SIH airplane gets W·tan 45° = 2.9 N where the box allowed 6 N); C_L stops at
//! its stall limit; the pitch limit takes back angle of attack; the lift floor raises a
//! push-over; the throttle stops at 0 and 1.
//!
//! If the law's anti-windup (Eq. 18's ΔF) and its freeze of adaptation see only the box,
//! every one of those clips is an error the law believes it is correcting: ξ never learns
//! it, z grows, and m̂ integrates it (it ran down to its lower bound on real PX4 at the
//! bank limit). With `[controller.adaptation] see_delivered_force` the law is given the
//! force the mapping's setpoint really makes, `setpoint_to_force(force_to_setpoint(F))`,
//! the same functions the bridge and the SITL use, and counts the difference as
//! saturation. It is off by default: on real PX4 SIH the formation then overshot more
//! (see `AdaptationOptions::see_delivered_force`).

use skein_sitl::aircraft::{Airframe, Vec3};
use skein_sitl::mapping::{force_to_setpoint, setpoint_to_force, AirframeLimits, FlightPath};

/// The mapping a step's force will go through: the path it is mapped on, the airframe
/// model and limits it is mapped with, and the online trim's thrust gain (the mapping asks
/// the engine for F_T / k_T and the engine then makes k_T times what the model says).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Envelope {
    pub path: FlightPath,
    pub airframe: Airframe,
    pub limits: AirframeLimits,
    pub thrust_gain: f64,
}

/// Below this share of the force scale, a delivered force is the asked one (the mapping's
/// round trip is exact to rounding inside the limits).
const DELIVERED_TOL: f64 = 1e-9;

impl Envelope {
    /// The force the setpoint for `force_wind_n` makes on this path (wind axes, N).
    pub fn deliver(&self, force_wind_n: &Vec3) -> Vec3 {
        let gain = if self.thrust_gain.is_finite() && self.thrust_gain > 0.0 {
            self.thrust_gain
        } else {
            1.0
        };
        let asked = Vec3::new(force_wind_n.x / gain, force_wind_n.y, force_wind_n.z);
        let (sp, _) = force_to_setpoint(&asked, &self.path, &self.airframe, &self.limits);
        let mut made = setpoint_to_force(&sp, &self.path, &self.airframe, &self.limits);
        made.x *= gain;
        made
    }

    /// `applied_n` as delivered, and whether the mapping clipped it (by more than
    /// rounding, relative to `scale_n`). An unclipped force is returned as it came, to
    /// the bit.
    pub fn clip(&self, applied_n: &Vec3, scale_n: f64) -> (Vec3, bool) {
        let delivered = self.deliver(applied_n);
        let finite = delivered.iter().all(|x| x.is_finite());
        if finite && (delivered - applied_n).norm() > DELIVERED_TOL * scale_n.max(1.0) {
            (delivered, true)
        } else {
            (*applied_n, false)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use skein_sitl::aircraft::{WindAxes, GRAVITY_MPS2};

    fn envelope(max_bank_deg: f64) -> Envelope {
        Envelope {
            path: FlightPath::from_velocity(&Vec3::new(20.0, 0.0, 0.0), &WindAxes::default()),
            airframe: Airframe {
                rho_kgpm3: 1.225,
                wing_area_m2: 0.5,
                cd0: 0.03,
                k_d: 0.05,
                k_n: 1.0,
                min_airspeed_mps: 1.0,
            },
            limits: AirframeLimits {
                max_bank_rad: max_bank_deg.to_radians(),
                max_thrust_n: 30.0,
                min_pitch_rad: -0.5,
                max_pitch_rad: 0.6,
                cl_alpha_per_rad: 5.0,
                cl_max: 1.2,
                cl0: 0.0,
                thrust_curve: None,
                min_lift_n: f64::NEG_INFINITY,
            },
            thrust_gain: 1.0,
        }
    }

    /// Inside every limit the force is delivered as asked, to the bit.
    #[test]
    fn a_force_inside_the_limits_is_delivered_unchanged() {
        let env = envelope(45.0);
        let w = 2.0 * GRAVITY_MPS2;
        let f = Vec3::new(5.0, 0.3 * w, w);
        let (d, clipped) = env.clip(&f, 30.0);
        assert!(!clipped);
        assert_eq!(d, f);
        // And the round trip itself is exact to rounding.
        assert!((env.deliver(&f) - f).norm() < 1e-9);
    }

    /// At the bank limit the vertical force is kept and the side force is what the bank
    /// gives: F₂ = F₃·tan φ_max, a closed form.
    #[test]
    fn at_the_bank_limit_the_side_force_is_the_vertical_force_times_tan_phi_max() {
        let env = envelope(30.0);
        let w = 2.0 * GRAVITY_MPS2;
        let f = Vec3::new(5.0, 2.0 * w, w);
        let (d, clipped) = env.clip(&f, 30.0);
        assert!(clipped);
        assert!((d.z - w).abs() < 1e-9, "{d}");
        assert!((d.y - w * 30f64.to_radians().tan()).abs() < 1e-9, "{d}");
        assert!((d.x - 5.0).abs() < 1e-9, "{d}");
    }

    /// The delivered force is a fixed point: delivering it again changes nothing (a
    /// projection), and the trim's thrust gain scales the thrust it is delivered with.
    #[test]
    fn delivery_is_a_projection_and_scales_thrust_by_the_trim_gain() {
        let mut env = envelope(30.0);
        let f = Vec3::new(50.0, 40.0, 10.0);
        let once = env.deliver(&f);
        assert!((env.deliver(&once) - once).norm() < 1e-9);
        assert!(
            (once.x - 30.0).abs() < 1e-9,
            "thrust clipped at full throttle: {once}"
        );
        env.thrust_gain = 1.5;
        assert!((env.deliver(&f).x - 45.0).abs() < 1e-9);
    }
}
