//! The envelope guard (issue #15): per vehicle, the limits of safe flight that, once
//! broken, end Skein's command of that vehicle — whatever the formation wants.
//!
//! The guard judges each own-state sample of a vehicle Skein commands:
//! - **floor**: altitude above home below a floor, or due to reach it within
//!   [`FLOOR_WARNING_S`] at the present sink rate;
//! - **sink**: descending faster than a rate;
//! - **airspeed**: slower than a margin over the 1 g stall speed;
//! - **fence**: outside a box around the mission;
//! - **divergence**: the vehicle's formation error above a bound for a time.
//!
//! A breach is final for the run: the bridge (and `skein sim`) hands the vehicle back to its
//! autopilot's hold, drops it from the graph as a lost link would be, raises an alert, and
//! the run's expectations fail. Pure: the caller brings the samples and their times.

use crate::control::Vec3;

/// How far ahead the floor rule looks at the present sink rate, s: the guard must act
/// before the floor, not at it.
pub const FLOOR_WARNING_S: f64 = 2.0;

/// A box in the local NEU frame, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fence {
    pub min_neu_m: Vec3,
    pub max_neu_m: Vec3,
}

impl Fence {
    pub fn contains(&self, p: &Vec3) -> bool {
        (0..3).all(|i| p[i] >= self.min_neu_m[i] && p[i] <= self.max_neu_m[i])
    }
}

/// One vehicle's envelope; each `None` is off.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Envelope {
    /// Lowest altitude above home, m.
    pub floor_m: Option<f64>,
    /// Fastest descent, m/s (positive down).
    pub max_sink_mps: Option<f64>,
    /// Slowest speed, m/s (a margin over the 1 g stall speed).
    pub min_speed_mps: Option<f64>,
    pub fence: Option<Fence>,
    /// Formation error above `.0` m for `.1` s in a row.
    pub divergence: Option<(f64, f64)>,
}

/// Which limit was broken, with the numbers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Breach {
    BelowFloor { alt_m: f64, floor_m: f64 },
    FloorAhead { alt_m: f64, floor_m: f64, sink_mps: f64 },
    Sinking { sink_mps: f64, max_mps: f64 },
    Slow { speed_mps: f64, min_mps: f64 },
    OutsideFence { pos_neu_m: Vec3 },
    Diverging { error_m: f64, bound_m: f64, for_s: f64 },
}

impl std::fmt::Display for Breach {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Breach::BelowFloor { alt_m, floor_m } => {
                write!(
                    f,
                    "altitude {alt_m:.1} m above home is below the {floor_m} m floor"
                )
            }
            Breach::FloorAhead { alt_m, floor_m, sink_mps } => write!(
                f,
                "sinking at {sink_mps:.1} m/s at {alt_m:.1} m above home: the {floor_m} m floor is less than {FLOOR_WARNING_S} s away"
            ),
            Breach::Sinking { sink_mps, max_mps } => {
                write!(f, "sinking at {sink_mps:.1} m/s, faster than {max_mps} m/s")
            }
            Breach::Slow { speed_mps, min_mps } => {
                write!(
                    f,
                    "speed {speed_mps:.1} m/s is below the {min_mps:.1} m/s stall margin"
                )
            }
            Breach::OutsideFence { pos_neu_m: p } => {
                write!(
                    f,
                    "outside the geofence at [{:.0}, {:.0}, {:.0}] m",
                    p.x, p.y, p.z
                )
            }
            Breach::Diverging {
                error_m,
                bound_m,
                for_s,
            } => write!(
                f,
                "formation error {error_m:.1} m has stayed above {bound_m} m for {for_s:.1} s"
            ),
        }
    }
}

/// One vehicle's guard: its envelope and how long its error has been above the bound.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Guard {
    pub envelope: Envelope,
    diverging_since_s: Option<f64>,
}

impl Guard {
    pub fn new(envelope: Envelope) -> Self {
        Self {
            envelope,
            diverging_since_s: None,
        }
    }

    /// Judges one sample at mission time `t_s`: NEU position and velocity (z up, above
    /// home) and the vehicle's formation error |e1|. The first limit broken, if any. A
    /// sample that is not finite breaks nothing here (the session refuses it upstream).
    pub fn check(&mut self, t_s: f64, pos_neu_m: &Vec3, vel_neu_mps: &Vec3, error_m: f64) -> Option<Breach> {
        let e = &self.envelope;
        if let Some(floor_m) = e.floor_m {
            if pos_neu_m.z < floor_m {
                return Some(Breach::BelowFloor {
                    alt_m: pos_neu_m.z,
                    floor_m,
                });
            }
            if pos_neu_m.z + FLOOR_WARNING_S * vel_neu_mps.z.min(0.0) < floor_m {
                return Some(Breach::FloorAhead {
                    alt_m: pos_neu_m.z,
                    floor_m,
                    sink_mps: -vel_neu_mps.z,
                });
            }
        }
        if let Some(max_mps) = e.max_sink_mps.filter(|m| -vel_neu_mps.z > *m) {
            return Some(Breach::Sinking {
                sink_mps: -vel_neu_mps.z,
                max_mps,
            });
        }
        let speed = vel_neu_mps.norm();
        if let Some(min_mps) = e.min_speed_mps.filter(|m| speed < *m) {
            return Some(Breach::Slow {
                speed_mps: speed,
                min_mps,
            });
        }
        if e.fence.is_some_and(|f| !f.contains(pos_neu_m)) {
            return Some(Breach::OutsideFence {
                pos_neu_m: *pos_neu_m,
            });
        }
        if let Some((bound_m, for_s)) = e.divergence {
            if error_m > bound_m {
                let since = *self.diverging_since_s.get_or_insert(t_s);
                if t_s - since >= for_s {
                    return Some(Breach::Diverging {
                        error_m,
                        bound_m,
                        for_s: t_s - since,
                    });
                }
            } else {
                self.diverging_since_s = None;
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn envelope() -> Envelope {
        Envelope {
            floor_m: Some(20.0),
            max_sink_mps: Some(10.0),
            min_speed_mps: Some(15.0),
            fence: Some(Fence {
                min_neu_m: Vec3::new(-1000.0, -1000.0, 0.0),
                max_neu_m: Vec3::new(1000.0, 3000.0, 600.0),
            }),
            divergence: Some((100.0, 5.0)),
        }
    }

    const CRUISE: Vec3 = Vec3::new(0.0, 20.0, 0.0);

    #[test]
    fn level_flight_inside_the_envelope_breaks_nothing() {
        let mut g = Guard::new(envelope());
        for k in 0..100 {
            let t = k as f64 * 0.1;
            assert_eq!(g.check(t, &Vec3::new(0.0, 20.0 * t, 100.0), &CRUISE, 3.0), None);
        }
    }

    #[test]
    fn each_limit_trips_with_its_numbers() {
        let mut g = Guard::new(envelope());
        let low = g.check(0.0, &Vec3::new(0.0, 0.0, 19.0), &CRUISE, 0.0);
        assert_eq!(
            low,
            Some(Breach::BelowFloor {
                alt_m: 19.0,
                floor_m: 20.0
            })
        );
        assert!(low
            .unwrap()
            .to_string()
            .contains("19.0 m above home is below the 20 m floor"));
        let sink = g.check(
            0.0,
            &Vec3::new(0.0, 0.0, 100.0),
            &Vec3::new(0.0, 18.0, -18.0),
            0.0,
        );
        assert_eq!(
            sink,
            Some(Breach::Sinking {
                sink_mps: 18.0,
                max_mps: 10.0
            })
        );
        let slow = g.check(0.0, &Vec3::new(0.0, 0.0, 100.0), &Vec3::new(0.0, 12.0, 0.0), 0.0);
        assert!(matches!(slow, Some(Breach::Slow { .. })));
        let out = g.check(0.0, &Vec3::new(1500.0, 0.0, 100.0), &CRUISE, 0.0);
        assert!(matches!(out, Some(Breach::OutsideFence { .. })));
    }

    /// The divergence rule needs the error above its bound for the whole time: a dip below
    /// the bound starts the count again.
    #[test]
    fn divergence_trips_only_after_its_time_above_the_bound() {
        let mut g = Guard::new(envelope());
        let p = Vec3::new(0.0, 0.0, 100.0);
        assert_eq!(g.check(0.0, &p, &CRUISE, 150.0), None);
        assert_eq!(g.check(4.0, &p, &CRUISE, 150.0), None);
        assert_eq!(
            g.check(4.5, &p, &CRUISE, 90.0),
            None,
            "back inside: the count restarts"
        );
        assert_eq!(g.check(5.0, &p, &CRUISE, 150.0), None);
        assert_eq!(g.check(9.9, &p, &CRUISE, 150.0), None);
        let b = g.check(10.0, &p, &CRUISE, 160.0);
        assert_eq!(
            b,
            Some(Breach::Diverging {
                error_m: 160.0,
                bound_m: 100.0,
                for_s: 5.0
            })
        );
    }

    #[test]
    fn an_envelope_that_is_off_never_trips() {
        let mut g = Guard::new(Envelope::default());
        let nowhere = Vec3::new(1e9, -1e9, -1e6);
        assert_eq!(g.check(1e6, &nowhere, &Vec3::new(0.0, 0.0, -1e3), 1e9), None);
    }
}
