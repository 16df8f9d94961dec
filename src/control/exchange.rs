//! Information exchange: what vehicle i hears of its neighbours, with one age rule for the
//! headless simulator and the live bridge alike.
//!
//! Each vehicle publishes its tracking errors (e1, e2) with the mission time of the sample
//! they came from. Vehicle i's step at mission time t reads, for each j ∈ N_i, j's latest
//! publication, whose age is t − t_j:
//! - **A future publication is age 0.** Clocks and telemetry latency differ by vehicle, so
//!   a neighbour's sample may be stamped a little after i's; it is the freshest news there
//!   is, used as published and never carried backwards.
//! - **One drop rule.** A publication older than `max_age_s` (or with a NaN age) drops out
//!   of r_i for this step: c_ij = 0, which Remark 3 allows. Exactly at the limit is heard.
//! - **One extrapolation.** With `extrapolate`, a late publication is carried to t:
//!   e1 + e2·age, e2 unchanged (velocity × age, since the reference moves with ṗ^d).
//!
//! Without information exchange nobody is heard (the paper's Fig. 11 comparison).

use super::{Graph, NeighbourErrors, TrackingErrors};

/// How neighbours' publications are read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExchangePolicy {
    /// Information exchange on: off, r_i has no consensus terms.
    pub exchange: bool,
    pub max_age_s: f64,
    pub extrapolate: bool,
}

/// One vehicle's published errors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Published {
    /// Mission time of the sample, s.
    pub t_s: f64,
    pub errors: TrackingErrors,
}

/// What one gather found.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Gathered {
    /// Neighbours used in r_i.
    pub used: usize,
    /// Neighbours dropped: never heard, or too old.
    pub dropped: usize,
    /// The largest age among those used, s (a future publication counts as 0).
    pub max_age_s: f64,
}

/// N_i with weights, or none without information exchange.
#[inline(always)]
pub fn heard_of(graph: &Graph, policy: ExchangePolicy, i: usize) -> &[(usize, f64)] {
    let all = graph.neighbours(i);
    if policy.exchange {
        all
    } else {
        &all[..0]
    }
}

/// A neighbour's publication `p`, as heard at `t_s` with `weight`: the module's rule.
/// `None` when it drops out.
#[inline(always)]
pub fn as_heard(policy: ExchangePolicy, t_s: f64, weight: f64, p: Published) -> Option<NeighbourErrors> {
    let Published { t_s: at_s, errors } = p;
    let age = t_s - at_s;
    if age > policy.max_age_s || age.is_nan() {
        return None;
    }
    // A future publication (age < 0) is age 0: used as published.
    let errors = if policy.extrapolate && age > 0.0 {
        TrackingErrors {
            e1_m: errors.e1_m + errors.e2_mps * age,
            ..errors
        }
    } else {
        errors
    };
    Some(NeighbourErrors { weight, errors })
}

/// The latest publication of every vehicle, for a driver that hears them one at a time
/// (the bridge). The simulator publishes a whole tick at once and reads with
/// [`as_heard`] directly.
#[derive(Debug, Clone, Default)]
pub struct NeighbourTable {
    latest: Vec<Option<Published>>,
}

impl NeighbourTable {
    pub fn new(vehicles: usize) -> Self {
        Self {
            latest: vec![None; vehicles],
        }
    }

    /// Vehicle `j` publishes; an entry older than the one held is ignored.
    pub fn publish(&mut self, j: usize, entry: Published) {
        let slot = &mut self.latest[j];
        if slot.is_none_or(|held| entry.t_s >= held.t_s) {
            *slot = Some(entry);
        }
    }

    pub fn latest(&self, j: usize) -> Option<Published> {
        self.latest[j]
    }

    /// Vehicle `j` is no neighbour any more (it left the formation).
    pub fn forget(&mut self, j: usize) {
        self.latest[j] = None;
    }

    /// Fills `out` with the neighbours `i` hears at mission time `t_s`.
    pub fn gather(
        &self,
        graph: &Graph,
        i: usize,
        t_s: f64,
        policy: &ExchangePolicy,
        out: &mut Vec<NeighbourErrors>,
    ) -> Gathered {
        out.clear();
        let mut g = Gathered::default();
        for &(j, weight) in heard_of(graph, *policy, i) {
            match self.latest[j].and_then(|p| Some((p.t_s, as_heard(*policy, t_s, weight, p)?))) {
                Some((at_s, n)) => {
                    g.used += 1;
                    g.max_age_s = g.max_age_s.max(t_s - at_s);
                    out.push(n);
                }
                None => g.dropped += 1,
            }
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

    const POLICY: ExchangePolicy = ExchangePolicy {
        exchange: true,
        max_age_s: 0.5,
        extrapolate: false,
    };

    fn publish(t: &mut NeighbourTable, j: usize, t_s: f64, e1: f64, e2: f64) {
        t.publish(
            j,
            Published {
                t_s,
                errors: errors(e1, e2),
            },
        );
    }

    /// A publication is used as published while fresh, extrapolated along e_j2 when late
    /// (if the policy says so), and dropped once older than the age limit.
    #[test]
    fn neighbours_are_heard_by_their_age() {
        let errors = TrackingErrors {
            e1_m: Vec3::new(1.0, -2.0, 0.5),
            e2_mps: Vec3::new(4.0, 2.0, -8.0),
        };
        let policy = |extrapolate| ExchangePolicy {
            extrapolate,
            ..POLICY
        };
        let heard =
            |extrapolate, at_s| as_heard(policy(extrapolate), 2.0, 1.5, Published { t_s: at_s, errors });
        let fresh = NeighbourErrors { weight: 1.5, errors };
        assert_eq!(heard(true, 2.0), Some(fresh));
        assert_eq!(heard(false, 1.75), Some(fresh));
        let late = heard(true, 1.75).unwrap();
        assert_eq!(late.errors.e1_m, Vec3::new(2.0, -1.5, -1.5));
        assert_eq!(late.errors.e2_mps, errors.e2_mps);
        assert!(heard(true, 1.5).is_some(), "exactly at the limit is still heard");
        assert_eq!(heard(false, 1.49), None);
        assert_eq!(heard(true, 1.0), None);
        assert_eq!(heard(true, f64::NAN), None, "a NaN time is never usable");
        // Without information exchange nobody is heard.
        let g = Graph::complete(3, 1.0);
        let off = ExchangePolicy {
            exchange: false,
            ..POLICY
        };
        assert!(heard_of(&g, off, 0).is_empty());
        assert_eq!(heard_of(&g, POLICY, 0), &[(1, 1.0), (2, 1.0)]);
    }

    /// A publication from the future is age 0: used as published however far ahead, and
    /// never extrapolated backwards. (The bridge once dropped it beyond the age limit and
    /// carried it back by e2·age; the simulator did not.)
    #[test]
    fn a_future_publication_is_age_zero() {
        let e = errors(2.0, 3.0);
        let p = ExchangePolicy {
            extrapolate: true,
            ..POLICY
        };
        for ahead_s in [0.01, 0.5, 0.9, 30.0] {
            let n = as_heard(
                p,
                1.0,
                1.0,
                Published {
                    t_s: 1.0 + ahead_s,
                    errors: e,
                },
            )
            .unwrap();
            assert_eq!(n.errors, e, "{ahead_s} s ahead");
        }
        let g = Graph::complete(2, 1.0);
        let mut t = NeighbourTable::new(2);
        publish(&mut t, 1, 5.0, 2.0, 3.0);
        let mut out = Vec::new();
        let got = t.gather(&g, 0, 4.0, &p, &mut out);
        assert_eq!((got.used, got.dropped), (1, 0));
        assert_eq!(got.max_age_s, 0.0);
        assert_eq!(out[0].errors, e);
    }

    #[test]
    fn stale_neighbours_drop_out_and_come_back() {
        let g = Graph::ring(3, 1.0);
        let mut t = NeighbourTable::new(3);
        let mut out = Vec::new();
        // Nobody heard yet: vehicle 0 has no usable neighbours.
        assert_eq!(t.gather(&g, 0, 0.0, &POLICY, &mut out).dropped, 2);
        publish(&mut t, 1, 1.0, 2.0, 0.0);
        publish(&mut t, 2, 0.2, 3.0, 0.0);
        let got = t.gather(&g, 0, 1.1, &POLICY, &mut out);
        assert_eq!((got.used, got.dropped), (1, 1), "2 is 0.9 s old");
        assert_eq!(out[0].errors.e1_m.x, 2.0);
        // 2 speaks again: restored.
        publish(&mut t, 2, 1.05, 4.0, 0.0);
        let got = t.gather(&g, 0, 1.1, &POLICY, &mut out);
        assert_eq!((got.used, got.dropped), (2, 0));
        assert!((got.max_age_s - 0.1).abs() < 1e-12);
        // Forgotten (it left the formation): dropped, like c_ij = 0.
        t.forget(1);
        let got = t.gather(&g, 0, 1.1, &POLICY, &mut out);
        assert_eq!((got.used, got.dropped), (1, 1));
    }

    #[test]
    fn older_entries_never_replace_newer_ones() {
        let mut t = NeighbourTable::new(1);
        publish(&mut t, 0, 2.0, 1.0, 0.0);
        publish(&mut t, 0, 1.0, 5.0, 0.0);
        assert_eq!(t.latest(0).unwrap().t_s, 2.0);
    }

    /// The table's gather is the rule applied to each neighbour: the same errors, in the
    /// same order, as `as_heard` over N_i.
    #[test]
    fn the_table_and_the_rule_agree() {
        let g = Graph::complete(4, 0.5);
        let mut t = NeighbourTable::new(4);
        let at = [0.0, 0.9, 1.2, 2.5];
        for (j, a) in at.iter().enumerate() {
            publish(&mut t, j, *a, j as f64, 1.0);
        }
        let p = ExchangePolicy {
            extrapolate: true,
            ..POLICY
        };
        let mut out = Vec::new();
        t.gather(&g, 0, 1.3, &p, &mut out);
        let by_rule: Vec<NeighbourErrors> = heard_of(&g, p, 0)
            .iter()
            .filter_map(|&(j, w)| as_heard(p, 1.3, w, t.latest(j).unwrap()))
            .collect();
        assert_eq!(out, by_rule);
        assert_eq!(out.len(), 3, "0.9, 1.2 and the future 2.5");
    }
}
