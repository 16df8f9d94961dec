//! Fitting an airframe's lift line and thrust from flight data (issue #15): what the
//! mapping's calibration needs, from what any tlog holds.
//!
//! Each telemetry sample gives the velocity (LOCAL_POSITION_NED) and the attitude
//! (ATTITUDE); the commanded throttle comes from the setpoints sent. With the mass known
//! (weigh the aircraft) and the drag polar of `[plant.airframe]`, Eq. (3) read backwards
//! gives the force the airframe made: F = m·(a − g), a the velocity's central difference.
//! Along the velocity it is T − D (the paper's thrust is along the path), across it the
//! lift L. Then, per sample:
//! - C_L = |L| / (q̄S), α from the attitude relative to the flight path (the mapping's own
//!   geometry, `bank_and_alpha`): a least-squares line C_L = C_L0 + C_Lα·α;
//! - T = (F·e_v) + D(V, L): a least-squares plane T = t₀ + (dT/dδ)·δ_f + t_V·(V − V̄),
//!   where δ_f is the commanded throttle through a first-order lag τ. τ is the lag (on a
//!   grid of 0–3 s) whose fit leaves the least residual: the engine's own.

use skein_protocol::setpoint::quaternion_from_euler;
use skein_sitl::aircraft::{force_from_acceleration, Airframe, WindAxes};
use skein_sitl::mapping::{bank_and_alpha, FlightPath};

use crate::control::Vec3;

/// One telemetry sample: time, NEU velocity, attitude (roll, pitch, yaw) and the throttle
/// commanded at that time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub t_s: f64,
    pub vel_neu_mps: Vec3,
    pub euler_rad: (f64, f64, f64),
    pub throttle: f64,
}

/// What the fit found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    pub cl0: f64,
    pub cl_alpha_per_rad: f64,
    /// dT/dδ at `airspeed_mps`, N per unit throttle, over `throttle_range`.
    pub thrust_slope_n: f64,
    pub airspeed_mps: f64,
    pub throttle_range: (f64, f64),
    pub engine_tau_s: f64,
    /// Samples used by the lift fit and the thrust fit.
    pub lift_samples: usize,
    pub thrust_samples: usize,
}

impl Calibration {
    /// The config lines to paste into the scenario.
    pub fn config_lines(&self) -> String {
        format!(
            "[limits]\ncl0 = {:.4}\ncl_alpha_per_rad = {:.4}\n\
             # thrust: {:.0} N per unit throttle at {:.1} m/s (throttle {:.2}–{:.2}); put it in\n\
             # [limits.thrust_curve] at that airspeed. Engine lag about {:.1} s.\n\
             # ({} samples for the lift line, {} for thrust)\n",
            self.cl0,
            self.cl_alpha_per_rad,
            self.thrust_slope_n,
            self.airspeed_mps,
            self.throttle_range.0,
            self.throttle_range.1,
            self.engine_tau_s,
            self.lift_samples,
            self.thrust_samples,
        )
    }
}

/// Why a fit failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("{0} usable samples; the fit needs at least 50 (fly longer, or check the tlog's system id)")]
    TooFew(usize),
    #[error("the {0} did not vary enough to fit a line (fly the identification manoeuvre)")]
    NoSpread(&'static str),
}

/// Fits `samples` (in time order) of an aircraft of `mass_kg` with `airframe`'s drag polar.
pub fn fit(samples: &[Sample], mass_kg: f64, airframe: &Airframe) -> Result<Calibration, FitError> {
    // Central differences over ±`K` samples smooth the derivative.
    const K: usize = 3;
    let points: Vec<Point> = (K..samples.len().saturating_sub(K))
        .filter_map(|i| {
            point(
                i,
                (&samples[i - K], &samples[i], &samples[i + K]),
                mass_kg,
                airframe,
            )
        })
        .collect();
    if points.len() < 50 {
        return Err(FitError::TooFew(points.len()));
    }
    // The lift line, from wings-level-ish samples (a steep bank would put the lift in
    // both axes through a bank the geometry has to untangle: it can, but needs no help).
    let lift: Vec<(f64, f64)> = points
        .iter()
        .filter(|p| p.bank_rad.abs() < 0.5)
        .map(|p| (p.alpha_rad, p.cl))
        .collect();
    let (cl0, cl_alpha) = line(&lift).ok_or(FitError::NoSpread("angle of attack"))?;
    // Thrust: the lag that explains it best.
    let v_mean = points.iter().map(|p| p.airspeed_mps).sum::<f64>() / points.len() as f64;
    let mut best: Option<(f64, [f64; 3], f64)> = None;
    for step in 0..=30 {
        let tau = 0.1 * step as f64;
        let lagged = lag(samples, tau);
        let rows: Vec<([f64; 3], f64)> = points
            .iter()
            .map(|p| ([1.0, lagged[p.index], p.airspeed_mps - v_mean], p.thrust_n))
            .collect();
        if let Some((beta, residual)) = least_squares3(&rows) {
            if best.is_none_or(|b| residual < b.2) {
                best = Some((tau, beta, residual));
            }
        }
    }
    let (tau, beta, _) = best.ok_or(FitError::NoSpread("throttle"))?;
    let throttles = points.iter().map(|p| samples[p.index].throttle);
    let lo = throttles.clone().fold(f64::INFINITY, f64::min);
    let hi = throttles.fold(f64::NEG_INFINITY, f64::max);
    Ok(Calibration {
        cl0,
        cl_alpha_per_rad: cl_alpha,
        thrust_slope_n: beta[1],
        airspeed_mps: v_mean,
        throttle_range: (lo, hi),
        engine_tau_s: tau,
        lift_samples: lift.len(),
        thrust_samples: points.len(),
    })
}

/// One sample read through Eq. (3).
struct Point {
    index: usize,
    airspeed_mps: f64,
    bank_rad: f64,
    alpha_rad: f64,
    cl: f64,
    thrust_n: f64,
}

fn point(
    index: usize,
    (before, s, after): (&Sample, &Sample, &Sample),
    mass_kg: f64,
    airframe: &Airframe,
) -> Option<Point> {
    let dt = after.t_s - before.t_s;
    let speed = s.vel_neu_mps.norm();
    if dt <= 0.0 || speed < 2.0 * airframe.min_airspeed_mps {
        return None;
    }
    let accel = (after.vel_neu_mps - before.vel_neu_mps) / dt;
    let path = FlightPath::from_velocity(&s.vel_neu_mps, &WindAxes::default());
    let force = force_from_acceleration(mass_kg, &accel, &path.axes, speed, airframe);
    let lift_n = force.y.hypot(force.z);
    let (roll, pitch, yaw) = s.euler_rad;
    let (bank_rad, alpha_rad) = bank_and_alpha(&path, quaternion_from_euler(roll, pitch, yaw));
    Some(Point {
        index,
        airspeed_mps: speed,
        bank_rad,
        alpha_rad,
        cl: lift_n / path.qbar_s(airframe),
        thrust_n: force.x,
    })
}

/// The commanded throttle through a first-order lag of `tau_s` (0: as commanded).
fn lag(samples: &[Sample], tau_s: f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(samples.len());
    let mut y = samples.first().map_or(0.0, |s| s.throttle);
    let mut t_prev = samples.first().map_or(0.0, |s| s.t_s);
    for s in samples {
        let dt = (s.t_s - t_prev).max(0.0);
        y = if tau_s > 0.0 {
            y + (s.throttle - y) * (1.0 - (-dt / tau_s).exp())
        } else {
            s.throttle
        };
        t_prev = s.t_s;
        out.push(y);
    }
    out
}

/// The least-squares line y = a + b·x through `points`; `None` when x does not vary.
fn line(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let n = points.len() as f64;
    let (sx, sy) = points.iter().fold((0.0, 0.0), |(a, b), (x, y)| (a + x, b + y));
    let (mx, my) = (sx / n, sy / n);
    let (sxx, sxy) = points.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + (x - mx) * (x - mx), b + (x - mx) * (y - my))
    });
    (sxx > 1e-9 * n).then(|| {
        let b = sxy / sxx;
        (my - b * mx, b)
    })
}

/// Least squares for y = β·x with three regressors (normal equations, Cramer's rule);
/// the coefficients and the residual sum of squares, `None` when singular.
fn least_squares3(rows: &[([f64; 3], f64)]) -> Option<([f64; 3], f64)> {
    let mut a = [[0.0; 3]; 3];
    let mut b = [0.0; 3];
    for (x, y) in rows {
        for i in 0..3 {
            b[i] += x[i] * y;
            for j in 0..3 {
                a[i][j] += x[i] * x[j];
            }
        }
    }
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&a);
    if d.abs() < 1e-12 * (1.0 + a[0][0] * a[1][1] * a[2][2]).abs() {
        return None;
    }
    let mut beta = [0.0; 3];
    for (k, slot) in beta.iter_mut().enumerate() {
        let mut m = a;
        for i in 0..3 {
            m[i][k] = b[i];
        }
        *slot = det(&m) / d;
    }
    let residual = rows
        .iter()
        .map(|(x, y)| {
            let e = y - (beta[0] * x[0] + beta[1] * x[1] + beta[2] * x[2]);
            e * e
        })
        .sum();
    Some((beta, residual))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_and_a_plane_are_recovered_exactly() {
        let pts: Vec<(f64, f64)> = (0..20)
            .map(|i| (i as f64 * 0.01, 0.28 + 4.92 * i as f64 * 0.01))
            .collect();
        let (a, b) = line(&pts).unwrap();
        assert!((a - 0.28).abs() < 1e-12 && (b - 4.92).abs() < 1e-10);
        let rows: Vec<([f64; 3], f64)> = (0..30)
            .map(|i| {
                let (x1, x2) = ((i % 7) as f64 * 0.1, (i % 5) as f64 - 2.0);
                ([1.0, x1, x2], 100.0 + 2970.0 * x1 - 30.0 * x2)
            })
            .collect();
        let (beta, residual) = least_squares3(&rows).unwrap();
        assert!(
            (beta[0] - 100.0).abs() < 1e-6
                && (beta[1] - 2970.0).abs() < 1e-6
                && (beta[2] + 30.0).abs() < 1e-6
        );
        assert!(residual < 1e-12);
        assert!(line(&[(1.0, 2.0), (1.0, 3.0)]).is_none(), "no spread in x");
    }

    /// A first-order lag of τ reaches 63 % of a step one τ later.
    #[test]
    fn the_throttle_lag_is_first_order() {
        let samples: Vec<Sample> = (0..=300)
            .map(|i| Sample {
                t_s: i as f64 * 0.01,
                vel_neu_mps: Vec3::new(0.0, 50.0, 0.0),
                euler_rad: (0.0, 0.0, 0.0),
                throttle: if i == 0 { 0.0 } else { 1.0 },
            })
            .collect();
        let l = lag(&samples, 1.5);
        assert!((l[150] - (1.0 - (-1.0f64).exp())).abs() < 0.01, "{}", l[150]);
    }
}
