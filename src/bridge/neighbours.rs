//! The shared latest-state table that vehicles' controllers read their neighbours from.
//!
//! Each vehicle publishes its tracking errors (e1, e2) with the mission time of the sample
//! they came from. Vehicle i's step at mission time t reads, for each j ∈ N_i, the latest
//! entry of j; one older than `max_age_s` (or from further in the future than that) drops
//! out of r_i for this step, which is c_ij = 0 and allowed by Remark 3. With extrapolation
//! on, a kept entry is carried to t: e1 + e2·(t − t_j), e2 unchanged (velocity × age,
//! since the reference moves with ṗ^d).

use crate::control::{Graph, NeighbourErrors, TrackingErrors};

/// One vehicle's published errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Published {
    /// Mission time of the sample, s.
    pub t_s: f64,
    pub errors: TrackingErrors,
}

/// How stale neighbours are treated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeighbourPolicy {
    pub max_age_s: f64,
    pub extrapolate: bool,
}

/// What one gather found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Gathered {
    /// Neighbours used in r_i.
    pub used: usize,
    /// Neighbours dropped: never heard, or too old.
    pub dropped: usize,
    /// The largest |age| among those used, s.
    pub max_age_s: f64,
}

/// The latest published errors of every slot.
#[derive(Debug, Clone, Default)]
pub struct NeighbourTable {
    latest: Vec<Option<Published>>,
}

impl NeighbourTable {
    pub fn new(slots: usize) -> Self {
        Self {
            latest: vec![None; slots],
        }
    }

    /// Slot `j` publishes; an entry older than the one held is ignored.
    pub fn publish(&mut self, j: usize, entry: Published) {
        let slot = &mut self.latest[j];
        if slot.is_none_or(|held| entry.t_s >= held.t_s) {
            *slot = Some(entry);
        }
    }

    pub fn latest(&self, j: usize) -> Option<Published> {
        self.latest[j]
    }

    /// Slot `j` is no neighbour any more (it left the formation).
    pub fn forget(&mut self, j: usize) {
        self.latest[j] = None;
    }

    /// Fills `out` with the usable neighbours of `i` at mission time `t_s`.
    pub fn gather(
        &self,
        graph: &Graph,
        i: usize,
        t_s: f64,
        policy: &NeighbourPolicy,
        out: &mut Vec<NeighbourErrors>,
    ) -> Gathered {
        out.clear();
        let mut g = Gathered::default();
        for &(j, weight) in graph.neighbours(i) {
            let Some(p) = self.latest[j] else {
                g.dropped += 1;
                continue;
            };
            let age_s = t_s - p.t_s;
            // A NaN age is never usable.
            let fresh = age_s.abs() <= policy.max_age_s;
            if !fresh {
                g.dropped += 1;
                continue;
            }
            let mut errors = p.errors;
            if policy.extrapolate {
                errors.e1_m += errors.e2_mps * age_s;
            }
            g.used += 1;
            g.max_age_s = g.max_age_s.max(age_s.abs());
            out.push(NeighbourErrors { weight, errors });
        }
        g
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Vec3;

    fn errors(e1: f64, e2: f64) -> TrackingErrors {
        TrackingErrors {
            e1_m: Vec3::new(e1, 0.0, 0.0),
            e2_mps: Vec3::new(e2, 0.0, 0.0),
        }
    }

    const POLICY: NeighbourPolicy = NeighbourPolicy {
        max_age_s: 0.5,
        extrapolate: false,
    };

    #[test]
    fn stale_neighbours_drop_out_and_come_back() {
        let g = Graph::ring(3, 1.0);
        let mut t = NeighbourTable::new(3);
        let mut out = Vec::new();
        // Nobody heard yet: vehicle 0 has no usable neighbours.
        assert_eq!(t.gather(&g, 0, 0.0, &POLICY, &mut out).dropped, 2);
        t.publish(
            1,
            Published {
                t_s: 1.0,
                errors: errors(2.0, 0.0),
            },
        );
        t.publish(
            2,
            Published {
                t_s: 0.2,
                errors: errors(3.0, 0.0),
            },
        );
        let got = t.gather(&g, 0, 1.1, &POLICY, &mut out);
        assert_eq!((got.used, got.dropped), (1, 1), "2 is 0.9 s old");
        assert_eq!(out[0].errors.e1_m.x, 2.0);
        // 2 speaks again: restored.
        t.publish(
            2,
            Published {
                t_s: 1.05,
                errors: errors(4.0, 0.0),
            },
        );
        let got = t.gather(&g, 0, 1.1, &POLICY, &mut out);
        assert_eq!((got.used, got.dropped), (2, 0));
        assert!((got.max_age_s - 0.1).abs() < 1e-12);
        // The consensus term with a dropped neighbour equals the one on a graph without that
        // edge (c_ij = 0).
        t.publish(
            2,
            Published {
                t_s: 0.0,
                errors: errors(9.0, 0.0),
            },
        );
        let got = t.gather(&g, 0, 3.0, &POLICY, &mut out);
        assert_eq!((got.used, got.dropped), (0, 2));
    }

    #[test]
    fn older_entries_never_replace_newer_ones() {
        let mut t = NeighbourTable::new(1);
        t.publish(
            0,
            Published {
                t_s: 2.0,
                errors: errors(1.0, 0.0),
            },
        );
        t.publish(
            0,
            Published {
                t_s: 1.0,
                errors: errors(5.0, 0.0),
            },
        );
        assert_eq!(t.latest(0).unwrap().t_s, 2.0);
    }

    #[test]
    fn extrapolation_carries_e1_by_e2_times_age() {
        let g = Graph::complete(2, 1.0);
        let mut t = NeighbourTable::new(2);
        t.publish(
            1,
            Published {
                t_s: 1.0,
                errors: errors(2.0, 3.0),
            },
        );
        let mut out = Vec::new();
        let p = NeighbourPolicy {
            max_age_s: 0.5,
            extrapolate: true,
        };
        t.gather(&g, 0, 1.2, &p, &mut out);
        assert!((out[0].errors.e1_m.x - 2.6).abs() < 1e-12);
        assert_eq!(out[0].errors.e2_mps.x, 3.0);
        // A NaN time is never usable.
        assert_eq!(t.gather(&g, 0, f64::NAN, &p, &mut out).used, 0);
    }
}
