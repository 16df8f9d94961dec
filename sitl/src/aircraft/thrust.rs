//! Thrust as a function of throttle and airspeed: a measured table, as an engine and
//! propeller give it, not the linear T = δ·T_max of the paper's abstract airframe.
//!
//! The table holds thrust at a few throttle settings (from 0 to 1) for a few airspeeds.
//! Between airspeeds each row is interpolated linearly (clamped beyond the ends), and
//! within a row thrust is piecewise linear in throttle. Every row must rise strictly with
//! throttle: then so does any interpolated row (a convex combination of rising rows), and
//! [`ThrustCurve::throttle_for`] is the exact inverse of [`ThrustCurve::thrust_n`] between
//! the row's ends. A curve that is not monotonic in throttle is refused: it has no inverse,
//! so no mapping could command it.

use thiserror::Error;

/// Throttle settings a table may hold.
pub const MAX_THROTTLE_POINTS: usize = 12;
/// Airspeeds a table may hold.
pub const MAX_AIRSPEEDS: usize = 8;

/// A thrust table: `thrust_n[j][i]` at throttle `throttle[i]` and airspeed `airspeed[j]`.
/// Fixed capacity, so the mapping's limits stay plain copyable data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustCurve {
    throttle: [f64; MAX_THROTTLE_POINTS],
    n_throttle: usize,
    airspeed_mps: [f64; MAX_AIRSPEEDS],
    n_airspeed: usize,
    thrust_n: [[f64; MAX_THROTTLE_POINTS]; MAX_AIRSPEEDS],
}

/// Why a thrust table is refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum CurveError {
    #[error("needs 2 to {MAX_THROTTLE_POINTS} throttle points, has {0}")]
    ThrottlePoints(usize),
    #[error("needs 1 to {MAX_AIRSPEEDS} airspeeds, has {0}")]
    Airspeeds(usize),
    #[error("throttle points must run from 0 to 1 and rise strictly: {0:?}")]
    ThrottleAxis(Vec<f64>),
    #[error("airspeeds must be finite, ≥ 0 and rise strictly: {0:?}")]
    AirspeedAxis(Vec<f64>),
    #[error("row {row} (airspeed {airspeed_mps} m/s) has {got} thrust values for {want} throttle points")]
    RowLength {
        row: usize,
        airspeed_mps: f64,
        got: usize,
        want: usize,
    },
    #[error(
        "row {row} (airspeed {airspeed_mps} m/s) is not monotonic in throttle: thrust must be \
         finite and rise strictly with throttle, got {values:?}"
    )]
    NotMonotonic {
        row: usize,
        airspeed_mps: f64,
        values: Vec<f64>,
    },
}

impl ThrustCurve {
    /// A table from its axes and rows (`thrust_n[j]` is the row at `airspeed_mps[j]`).
    pub fn new(throttle: &[f64], airspeed_mps: &[f64], thrust_n: &[Vec<f64>]) -> Result<Self, CurveError> {
        if !(2..=MAX_THROTTLE_POINTS).contains(&throttle.len()) {
            return Err(CurveError::ThrottlePoints(throttle.len()));
        }
        if !(1..=MAX_AIRSPEEDS).contains(&airspeed_mps.len()) {
            return Err(CurveError::Airspeeds(airspeed_mps.len()));
        }
        let rising = |xs: &[f64]| xs.iter().all(|x| x.is_finite()) && xs.windows(2).all(|w| w[1] > w[0]);
        if !rising(throttle) || throttle[0] != 0.0 || throttle[throttle.len() - 1] != 1.0 {
            return Err(CurveError::ThrottleAxis(throttle.to_vec()));
        }
        if !rising(airspeed_mps) || airspeed_mps[0] < 0.0 {
            return Err(CurveError::AirspeedAxis(airspeed_mps.to_vec()));
        }
        if thrust_n.len() != airspeed_mps.len() {
            return Err(CurveError::Airspeeds(thrust_n.len()));
        }
        let mut curve = Self {
            throttle: [0.0; MAX_THROTTLE_POINTS],
            n_throttle: throttle.len(),
            airspeed_mps: [0.0; MAX_AIRSPEEDS],
            n_airspeed: airspeed_mps.len(),
            thrust_n: [[0.0; MAX_THROTTLE_POINTS]; MAX_AIRSPEEDS],
        };
        curve.throttle[..throttle.len()].copy_from_slice(throttle);
        curve.airspeed_mps[..airspeed_mps.len()].copy_from_slice(airspeed_mps);
        for (j, row) in thrust_n.iter().enumerate() {
            if row.len() != throttle.len() {
                return Err(CurveError::RowLength {
                    row: j + 1,
                    airspeed_mps: airspeed_mps[j],
                    got: row.len(),
                    want: throttle.len(),
                });
            }
            if !rising(row) {
                return Err(CurveError::NotMonotonic {
                    row: j + 1,
                    airspeed_mps: airspeed_mps[j],
                    values: row.clone(),
                });
            }
            curve.thrust_n[j][..row.len()].copy_from_slice(row);
        }
        Ok(curve)
    }

    /// T = δ·T_max at every airspeed: the paper's linear throttle, as a table.
    pub fn linear(max_thrust_n: f64) -> Self {
        Self::new(&[0.0, 1.0], &[0.0], &[vec![0.0, max_thrust_n]]).expect("a rising two-point row")
    }

    pub fn throttle_points(&self) -> &[f64] {
        &self.throttle[..self.n_throttle]
    }

    pub fn airspeeds_mps(&self) -> &[f64] {
        &self.airspeed_mps[..self.n_airspeed]
    }

    /// The table's row at `airspeed_mps`, written into `row` (thrust at each throttle point).
    fn row_at(&self, airspeed_mps: f64, row: &mut [f64; MAX_THROTTLE_POINTS]) {
        let speeds = self.airspeeds_mps();
        let n = self.n_throttle;
        let v = if airspeed_mps.is_finite() {
            airspeed_mps
        } else {
            0.0
        };
        let j = speeds.partition_point(|s| *s <= v);
        if j == 0 || j == speeds.len() {
            let k = if j == 0 { 0 } else { speeds.len() - 1 };
            row[..n].copy_from_slice(&self.thrust_n[k][..n]);
            return;
        }
        let (a, b) = (j - 1, j);
        let w = (v - speeds[a]) / (speeds[b] - speeds[a]);
        for (i, r) in row.iter_mut().enumerate().take(n) {
            *r = self.thrust_n[a][i] + w * (self.thrust_n[b][i] - self.thrust_n[a][i]);
        }
    }

    /// Thrust at `throttle` (clamped to [0, 1]; NaN reads as 0) and `airspeed_mps`, N.
    pub fn thrust_n(&self, throttle: f64, airspeed_mps: f64) -> f64 {
        let mut row = [0.0; MAX_THROTTLE_POINTS];
        self.row_at(airspeed_mps, &mut row);
        let d = if throttle.is_nan() {
            0.0
        } else {
            throttle.clamp(0.0, 1.0)
        };
        let t = self.throttle_points();
        let i = t.partition_point(|x| *x <= d).clamp(1, t.len() - 1);
        row[i - 1] + (d - t[i - 1]) / (t[i] - t[i - 1]) * (row[i] - row[i - 1])
    }

    /// The throttle that gives `thrust_n` at `airspeed_mps`, and whether it had to be
    /// clamped to the row's ends (idle or full thrust). Exact inverse of
    /// [`ThrustCurve::thrust_n`] between them.
    pub fn throttle_for(&self, thrust_n: f64, airspeed_mps: f64) -> (f64, bool) {
        let mut row = [0.0; MAX_THROTTLE_POINTS];
        self.row_at(airspeed_mps, &mut row);
        let n = self.n_throttle;
        let t = self.throttle_points();
        if thrust_n.is_nan() || thrust_n <= row[0] {
            return (0.0, thrust_n != row[0]);
        }
        if thrust_n >= row[n - 1] {
            return (1.0, thrust_n != row[n - 1]);
        }
        let i = row[..n].partition_point(|x| *x <= thrust_n).clamp(1, n - 1);
        let d = t[i - 1] + (thrust_n - row[i - 1]) / (row[i] - row[i - 1]) * (t[i] - t[i - 1]);
        (d, false)
    }

    /// Full-throttle thrust at `airspeed_mps`, N.
    pub fn max_thrust_n(&self, airspeed_mps: f64) -> f64 {
        self.thrust_n(1.0, airspeed_mps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The light aircraft's numbers from issue #15: 456 N at 0.5, 1050 N at 0.7 and 2207 N
    /// at full throttle at 50 m/s.
    fn cessna_like() -> ThrustCurve {
        ThrustCurve::new(
            &[0.0, 0.3, 0.5, 0.7, 1.0],
            &[0.0, 50.0, 70.0],
            &[
                vec![0.0, 600.0, 1300.0, 2100.0, 3100.0],
                vec![0.0, 120.0, 456.0, 1050.0, 2207.0],
                vec![0.0, 40.0, 250.0, 700.0, 1700.0],
            ],
        )
        .unwrap()
    }

    #[test]
    fn the_table_reads_back_its_own_points() {
        let c = cessna_like();
        assert_eq!(c.thrust_n(0.5, 50.0), 456.0);
        assert_eq!(c.thrust_n(0.7, 50.0), 1050.0);
        assert_eq!(c.max_thrust_n(50.0), 2207.0);
        // Between airspeeds: the mean of the two rows at the midpoint.
        assert!((c.thrust_n(1.0, 60.0) - 0.5 * (2207.0 + 1700.0)).abs() < 1e-9);
        // Beyond the table: the end rows.
        assert_eq!(c.thrust_n(1.0, 90.0), 1700.0);
    }

    #[test]
    fn linear_is_the_paper_throttle() {
        let c = ThrustCurve::linear(300.0);
        for d in [0.0, 0.25, 0.5, 1.0] {
            assert!((c.thrust_n(d, 37.0) - 300.0 * d).abs() < 1e-12);
        }
    }

    #[test]
    fn bad_tables_are_refused_with_the_reason() {
        let e = ThrustCurve::new(&[0.0, 0.5, 1.0], &[30.0], &[vec![0.0, 500.0, 400.0]]).unwrap_err();
        assert!(matches!(e, CurveError::NotMonotonic { row: 1, .. }), "{e}");
        assert!(e.to_string().contains("not monotonic in throttle"));
        assert!(ThrustCurve::new(&[0.1, 1.0], &[30.0], &[vec![0.0, 1.0]]).is_err());
        assert!(ThrustCurve::new(&[0.0, 1.0], &[30.0, 20.0], &[vec![0.0, 1.0], vec![0.0, 1.0]]).is_err());
        assert!(ThrustCurve::new(&[0.0, 1.0], &[30.0], &[vec![0.0, 1.0, 2.0]]).is_err());
        assert!(ThrustCurve::new(&[0.0, 1.0], &[30.0], &[vec![0.0, f64::NAN]]).is_err());
    }

    proptest! {
        /// Inside the row's range, throttle → thrust → throttle is the identity, at any
        /// airspeed on or between the table's.
        #[test]
        fn throttle_for_inverts_thrust(d in 0.0..1.0f64, v in 0.0..90.0f64) {
            let c = cessna_like();
            let t = c.thrust_n(d, v);
            let (back, clipped) = c.throttle_for(t, v);
            prop_assume!(t > c.thrust_n(0.0, v) && t < c.max_thrust_n(v));
            prop_assert!(!clipped);
            prop_assert!((back - d).abs() < 1e-9, "{d} → {t} N → {back}");
        }

        /// Thrust rises with throttle at every airspeed (the interpolated rows keep the
        /// table's monotonicity), and a demand beyond the row is clamped and flagged.
        #[test]
        fn thrust_rises_with_throttle(a in 0.0..1.0f64, b in 0.0..1.0f64, v in 0.0..90.0f64) {
            let c = cessna_like();
            prop_assume!(a < b);
            prop_assert!(c.thrust_n(a, v) < c.thrust_n(b, v));
            prop_assert_eq!(c.throttle_for(c.max_thrust_n(v) + 1.0, v), (1.0, true));
            prop_assert_eq!(c.throttle_for(-1.0, v), (0.0, true));
        }
    }
}
