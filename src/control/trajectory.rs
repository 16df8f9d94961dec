//! The formation centre's desired path p_o^d(t) with analytic ṗ and p̈, and each vehicle's
//! reference p_i^d = p_o^d + p_i^F (paper §II.B).

use super::Vec3;
use serde::{Deserialize, Serialize};

/// Desired position, velocity and acceleration at one instant, NEU.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    pub pos_neu_m: Vec3,
    pub vel_neu_mps: Vec3,
    pub acc_neu_mps2: Vec3,
}

impl Reference {
    /// p_i^d = p_o^d + p_i^F for a constant offset.
    pub fn offset_by(&self, offset_neu_m: &Vec3) -> Reference {
        Reference {
            pos_neu_m: self.pos_neu_m + offset_neu_m,
            ..*self
        }
    }
}

/// The centre path.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Trajectory {
    /// p(t) = start + v·t (the paper's [0, 100t, 500]).
    Line {
        start_m: [f64; 3],
        velocity_mps: [f64; 3],
    },
    /// A horizontal circle (or helix with `climb_mps`), flown clockwise seen from above
    /// when `clockwise` (a right turn, positive bank), else counter-clockwise.
    Circle {
        centre_m: [f64; 3],
        radius_m: f64,
        speed_mps: f64,
        #[serde(default)]
        phase_rad: f64,
        #[serde(default = "default_true")]
        clockwise: bool,
        #[serde(default)]
        climb_mps: f64,
    },
}

fn default_true() -> bool {
    true
}

impl Trajectory {
    /// p_o^d(t), ṗ_o^d(t) and p̈_o^d(t).
    #[inline]
    pub fn sample(&self, t_s: f64) -> Reference {
        match *self {
            Trajectory::Line {
                start_m,
                velocity_mps,
            } => {
                let v = Vec3::from(velocity_mps);
                Reference {
                    pos_neu_m: Vec3::from(start_m) + v * t_s,
                    vel_neu_mps: v,
                    acc_neu_mps2: Vec3::zeros(),
                }
            }
            Trajectory::Circle {
                centre_m,
                radius_m,
                speed_mps,
                phase_rad,
                clockwise,
                climb_mps,
            } => {
                // Angle measured from north towards east: clockwise seen from above is
                // increasing angle in the (north, east) plane.
                let dir = if clockwise { 1.0 } else { -1.0 };
                let omega = dir * speed_mps / radius_m;
                let a = phase_rad + omega * t_s;
                let (s, c) = a.sin_cos();
                Reference {
                    pos_neu_m: Vec3::from(centre_m) + Vec3::new(radius_m * c, radius_m * s, climb_mps * t_s),
                    vel_neu_mps: Vec3::new(-radius_m * omega * s, radius_m * omega * c, climb_mps),
                    acc_neu_mps2: Vec3::new(
                        -radius_m * omega * omega * c,
                        -radius_m * omega * omega * s,
                        0.0,
                    ),
                }
            }
        }
    }

    /// Why this path is not well defined, if it is not.
    pub fn validate(&self) -> Result<(), String> {
        let finite = |xs: &[f64]| xs.iter().all(|x| x.is_finite());
        match *self {
            Trajectory::Line {
                start_m,
                velocity_mps,
            } => {
                if !finite(&start_m) || !finite(&velocity_mps) {
                    return Err("start_m and velocity_mps must be finite".into());
                }
            }
            Trajectory::Circle {
                centre_m,
                radius_m,
                speed_mps,
                phase_rad,
                climb_mps,
                ..
            } => {
                if !finite(&centre_m) || !finite(&[radius_m, speed_mps, phase_rad, climb_mps]) {
                    return Err("every circle parameter must be finite".into());
                }
                if radius_m <= 0.0 {
                    return Err(format!("radius_m = {radius_m} must be > 0"));
                }
                if speed_mps <= 0.0 {
                    return Err(format!("speed_mps = {speed_mps} must be > 0"));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ṗ and p̈ match central differences of p.
    #[test]
    fn derivatives_are_consistent() {
        let paths = [
            Trajectory::Line {
                start_m: [0.0, 0.0, 500.0],
                velocity_mps: [0.0, 100.0, 0.0],
            },
            Trajectory::Circle {
                centre_m: [10.0, -5.0, 100.0],
                radius_m: 300.0,
                speed_mps: 25.0,
                phase_rad: 0.3,
                clockwise: false,
                climb_mps: 1.5,
            },
        ];
        let h = 1e-4;
        for p in paths {
            for t in [0.0, 3.0, 17.2] {
                let r = p.sample(t);
                let (a, b) = (p.sample(t - h), p.sample(t + h));
                let vel = (b.pos_neu_m - a.pos_neu_m) / (2.0 * h);
                let acc = (b.vel_neu_mps - a.vel_neu_mps) / (2.0 * h);
                assert!((vel - r.vel_neu_mps).norm() < 1e-6, "{p:?} t={t}");
                assert!((acc - r.acc_neu_mps2).norm() < 1e-6, "{p:?} t={t}");
            }
        }
    }

    #[test]
    fn clockwise_circle_turns_right() {
        let c = Trajectory::Circle {
            centre_m: [0.0; 3],
            radius_m: 100.0,
            speed_mps: 20.0,
            phase_rad: -std::f64::consts::FRAC_PI_2,
            clockwise: true,
            climb_mps: 0.0,
        };
        let r = c.sample(0.0);
        // Heading north at the west-most point; centripetal acceleration points east (right).
        assert!(r.vel_neu_mps.x > 19.99 && r.acc_neu_mps2.y > 0.0);
        assert!((r.acc_neu_mps2.norm() - 20.0 * 20.0 / 100.0).abs() < 1e-9);
    }
}
