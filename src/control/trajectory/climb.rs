//! `kind = "climb"`: a straight track at constant horizontal ground speed that goes level →
//! steady climb (or descent) → level, with the rate changes blended (see [`super::vertical`]).

use serde::{Deserialize, Serialize};

use super::vertical::{self, Knot};
use super::{BuildError, Reference};
use crate::control::Vec3;

/// The `[trajectory]` fields of `kind = "climb"`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClimbSpec {
    /// p(0), NEU metres; `start_m[2]` is the altitude the climb starts from.
    pub start_m: [f64; 3],
    /// Track heading χ, degrees from north towards east.
    pub heading_deg: f64,
    /// Horizontal ground speed, m/s, held throughout (|ṗ| = √(v² + ż²) while climbing).
    pub speed_mps: f64,
    /// The altitude to level off at, m; below `start_m[2]` for a descent.
    pub end_altitude_m: f64,
    /// The steady vertical speed, m/s (> 0; climb or descent follows `end_altitude_m`).
    /// Give this or `flight_path_angle_deg`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub climb_rate_mps: Option<f64>,
    /// The steady flight-path angle |γ|, degrees (> 0, < 90): climb rate = v·tan γ.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flight_path_angle_deg: Option<f64>,
    /// Level flight before the pitch-up blend begins, s (default 0).
    #[serde(default)]
    pub climb_start_s: f64,
    /// Peak vertical acceleration of the pitch-up and level-off blends, m/s² (default 1):
    /// each lasts 1.5·w/a.
    #[serde(default = "super::default_vertical_accel")]
    pub vertical_accel_mps2: f64,
}

/// A built climb: the track and its two blended rate changes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClimbPath {
    spec: ClimbSpec,
    start_m: Vec3,
    /// Ground velocity, NEU m/s (z = 0).
    ground_vel_mps: Vec3,
    knots: [Knot; 2],
    /// 0 when start and end altitude are the same (a level line).
    n_knots: usize,
    /// The climb rate actually flown (lower than asked when the climb is too short, m/s).
    rate_mps: f64,
}

impl ClimbSpec {
    pub(super) fn build(&self) -> Result<ClimbPath, BuildError> {
        for (k, x) in self.start_m.iter().enumerate() {
            if !x.is_finite() {
                return Err(BuildError::at(
                    format!("start_m[{k}]"),
                    format!("{x} is not a finite number"),
                ));
            }
        }
        let finite_positive = |name: &str, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(x)
            } else {
                Err(BuildError::at(name, format!("{x} must be a finite number > 0")))
            }
        };
        let v = finite_positive("speed_mps", self.speed_mps)?;
        let a = finite_positive("vertical_accel_mps2", self.vertical_accel_mps2)?;
        if !self.heading_deg.is_finite() {
            return Err(BuildError::at("heading_deg", "must be a finite number"));
        }
        if !self.end_altitude_m.is_finite() {
            return Err(BuildError::at("end_altitude_m", "must be a finite number"));
        }
        if !(self.climb_start_s.is_finite() && self.climb_start_s >= 0.0) {
            return Err(BuildError::at(
                "climb_start_s",
                format!("{} must be ≥ 0", self.climb_start_s),
            ));
        }
        let asked = match (self.climb_rate_mps, self.flight_path_angle_deg) {
            (Some(w), None) => finite_positive("climb_rate_mps", w)?,
            (None, Some(g)) => {
                let g = finite_positive("flight_path_angle_deg", g)?;
                if g >= 90.0 {
                    return Err(BuildError::at(
                        "flight_path_angle_deg",
                        format!("{g}° must be below 90°"),
                    ));
                }
                v * g.to_radians().tan()
            }
            _ => {
                return Err(BuildError::at(
                    "",
                    "give exactly one of `climb_rate_mps` or `flight_path_angle_deg`",
                ))
            }
        };
        let chi = self.heading_deg.to_radians();
        let z0 = self.start_m[2];
        let dz = self.end_altitude_m - z0;
        // Two blends of half-width h = 0.75·w/a around the knots need |Δz|/w ≥ 2h between
        // the knots: w² ≤ a·|Δz|/1.5. A shorter climb peaks at that rate instead.
        let rate = asked.min((a * dz.abs() / 1.5).sqrt());
        let mut knots = [Knot::default(); 2];
        let n_knots = if dz == 0.0 {
            0
        } else {
            let w = rate * dz.signum();
            let h = vertical::half_window_for(rate, a);
            let t_a = self.climb_start_s + h;
            let t_b = (t_a + dz / w).max(t_a + 2.0 * h);
            knots[0] = Knot {
                t_s: t_a,
                z_m: z0,
                rate_before_mps: 0.0,
                rate_after_mps: dz / (t_b - t_a),
                half_window_s: h,
            };
            knots[1] = Knot {
                t_s: t_b,
                z_m: self.end_altitude_m,
                rate_before_mps: dz / (t_b - t_a),
                rate_after_mps: 0.0,
                half_window_s: h,
            };
            2
        };
        Ok(ClimbPath {
            spec: *self,
            start_m: Vec3::from(self.start_m),
            ground_vel_mps: Vec3::new(v * chi.cos(), v * chi.sin(), 0.0),
            knots,
            n_knots,
            rate_mps: rate,
        })
    }
}

impl ClimbPath {
    /// The fields it was built from.
    pub fn spec(&self) -> &ClimbSpec {
        &self.spec
    }

    #[inline]
    pub(super) fn sample(&self, t_s: f64) -> Reference {
        let mut pos = self.start_m + self.ground_vel_mps * t_s;
        let mut vel = self.ground_vel_mps;
        let mut acc = Vec3::zeros();
        if self.n_knots > 0 {
            let (z, w, a) = vertical::sample(&self.knots[..self.n_knots], t_s);
            pos.z = z;
            vel.z = w;
            acc.z = a;
        }
        Reference {
            pos_neu_m: pos,
            vel_neu_mps: vel,
            acc_neu_mps2: acc,
        }
    }

    /// When the level-off blend ends, s (0 for a level path): after it nothing changes.
    pub fn end_s(&self) -> f64 {
        self.knots[..self.n_knots]
            .last()
            .map_or(0.0, |k| k.t_s + k.half_window_s)
    }

    /// The steady climb rate flown, m/s (below the asked one when the altitude change is
    /// too short to reach it at `vertical_accel_mps2`).
    pub fn rate_mps(&self) -> f64 {
        self.rate_mps
    }

    /// Times where the profile changes character: the blends' edges and centres.
    pub fn breakpoints(&self) -> impl Iterator<Item = f64> + '_ {
        self.knots[..self.n_knots]
            .iter()
            .flat_map(|k| [k.t_s - k.half_window_s, k.t_s, k.t_s + k.half_window_s])
    }
}
