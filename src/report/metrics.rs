//! The paper's performance metrics (Section IV) and the `metrics.json` contract.
//!
//! μ1 = (1/4) Σ‖e_i1‖ (here: the mean over N vehicles), and μ2 = |d12 − d13| + |d12 − d34| +
//! |d24 − d34| with d_ij = ‖p_i − p_j‖, which is specific to the paper's four-vehicle
//! square. For any N, the formation error is the mean over graph edges of
//! |‖p_i − p_j‖ − ‖p_i^F − p_j^F‖| (all pairs when the graph has no edges).
//! All are computed from the *true* state.

use serde::Serialize;

use crate::control::{Graph, Plan, Vec3};
use crate::mission::expect::Expectation;

/// μ1: the mean position-error norm (NaN for no errors).
pub fn mu1(e1_true_m: &[Vec3]) -> f64 {
    let (sum_m, count) = norm_sum(e1_true_m.iter().copied());
    sum_m / count as f64
}

/// The sum of the norms, in order, and how many there were: μ1 before its division.
#[inline]
fn norm_sum(e1_true_m: impl Iterator<Item = Vec3>) -> (f64, usize) {
    let (mut sum_m, mut count) = (0.0, 0usize);
    for e in e1_true_m {
        sum_m += e.norm();
        count += 1;
    }
    (sum_m, count)
}

/// μ2 as printed; `None` unless there are exactly four vehicles.
#[inline]
pub fn mu2(pos_m: &[Vec3]) -> Option<f64> {
    if pos_m.len() != 4 {
        return None;
    }
    let d = |i: usize, j: usize| (pos_m[i - 1] - pos_m[j - 1]).norm();
    let (d12, d13, d24, d34) = (d(1, 2), d(1, 3), d(2, 4), d(3, 4));
    Some((d12 - d13).abs() + (d12 - d34).abs() + (d24 - d34).abs())
}

/// The general formation-keeping error over graph edges (or all pairs if none).
pub fn formation_error(graph: &Graph, pos_m: &[Vec3], offsets_m: &[Vec3]) -> f64 {
    formation_error_among(graph, pos_m, offsets_m, None)
}

/// [`formation_error`] over the pairs whose both ends are members (`None`: everyone); NaN
/// when no such pair exists.
#[inline]
fn formation_error_among(graph: &Graph, pos_m: &[Vec3], offsets_m: &[Vec3], member: Option<&[bool]>) -> f64 {
    #[inline(always)]
    fn counts(member: Option<&[bool]>, i: usize, j: usize) -> bool {
        member.is_none_or(|m| m[i] && m[j])
    }
    let term =
        |i: usize, j: usize| ((pos_m[i] - pos_m[j]).norm() - (offsets_m[i] - offsets_m[j]).norm()).abs();
    let (mut sum, mut count) = (0.0, 0usize);
    // A plain loop over the edges: run at every tick, a filtered iterator was a call.
    for (i, j, _) in graph.edges() {
        if counts(member, i, j) {
            sum += term(i, j);
            count += 1;
        }
    }
    if graph.edge_count() == 0 {
        for i in 0..pos_m.len() {
            for j in (i + 1..pos_m.len()).filter(|&j| counts(member, i, j)) {
                sum += term(i, j);
                count += 1;
            }
        }
    }
    match (count, member) {
        (0, None) => 0.0,
        (0, Some(_)) => f64::NAN,
        _ => sum / count as f64,
    }
}

/// Scratch for [`sample_at`], reused between calls.
#[derive(Debug, Clone, Default)]
pub struct SampleScratch {
    /// p_o^d and every slot's p_i^F at the last sample's time.
    pub centre_m: Vec3,
    pub offsets: Vec<Vec3>,
}

/// The metrics of positions `pos_m` at mission time `t_s` against the plan's reference
/// per slot, over the vehicles under formation control (`member`; `None`: all of them),
/// with the centre p_o^d(`t_s`) = `centre_m` already sampled (a simulation has it from
/// its tick; otherwise `plan.centre(t_s)`). μ2 is defined only while all four of the
/// paper's vehicles are members and the formation keeps its initial shape (the printed
/// μ2 measures the paper's square, nothing else).
pub fn sample_at(
    t_s: f64,
    centre_m: Vec3,
    plan: &Plan,
    graph: &Graph,
    pos_m: &[Vec3],
    member: Option<&[bool]>,
    scratch: &mut SampleScratch,
) -> MetricSample {
    scratch.centre_m = centre_m;
    plan.offsets_into(t_s, &mut scratch.offsets);
    let is_member = |k: usize| member.is_none_or(|m| m[k]);
    // μ1 over the members, without collecting their errors (NaN for none).
    let (e1_sum_m, members) = norm_sum(
        pos_m
            .iter()
            .zip(&scratch.offsets)
            .enumerate()
            .filter(|&(k, _)| is_member(k))
            .map(|(_, (p, o))| p - (centre_m + o)),
    );
    let all = members == pos_m.len();
    MetricSample {
        t_s,
        mu1_m: e1_sum_m / members as f64,
        mu2_m: if all && plan.initial_shape_at(t_s) {
            mu2(pos_m)
        } else {
            None
        },
        formation_error_m: formation_error_among(graph, pos_m, &scratch.offsets, member.filter(|_| !all)),
    }
}

/// μ1, μ2 and the formation error at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MetricSample {
    pub t_s: f64,
    pub mu1_m: f64,
    pub mu2_m: Option<f64>,
    pub formation_error_m: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Checkpoint {
    pub t_s: f64,
    pub mu1_m: f64,
    pub mu2_m: Option<f64>,
}

/// What a run was, as its report states it: everything [`MetricsRecorder::finish`] needs
/// besides what it recorded. The caller builds it (`Scenario::run_header`), so the report
/// knows nothing of a scenario's internals.
#[derive(Debug, Clone, PartialEq)]
pub struct RunHeader {
    pub scenario: String,
    pub controller: String,
    pub seed: u64,
    pub duration_s: f64,
    pub vehicles: usize,
    pub plant_rate_hz: f64,
    pub control_rate_hz: f64,
    /// |F|∞ bound y0 per component, N.
    pub force_bound_n: Vec3,
    /// What the feasibility analysis found the vehicles cannot fly (empty: feasible).
    pub infeasible: Vec<String>,
}

/// The `metrics.json` contract (see the README); extra fields are additive.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Metrics {
    pub scenario: String,
    pub controller: String,
    pub seed: u64,
    pub duration_s: f64,
    pub vehicles: usize,
    pub plant_rate_hz: f64,
    pub control_rate_hz: f64,
    pub max_abs_force_n: [f64; 3],
    pub force_bound_n: [f64; 3],
    pub saturated_until_s: Option<f64>,
    /// μ1 at the first instant it is defined (a vehicle under formation control).
    pub mu1_initial_m: f64,
    pub mu1_final_m: f64,
    pub mu2_final_m: Option<f64>,
    pub formation_error_final_m: f64,
    pub formation_error_m: f64,
    pub mu1_settle_1m_s: Option<f64>,
    pub mu1_settle_0p1m_s: Option<f64>,
    pub mu2_settle_1m_s: Option<f64>,
    pub mu2_settle_0p1m_s: Option<f64>,
    pub min_speed_mps: f64,
    pub checkpoints: Vec<Checkpoint>,
    pub diverged: bool,
    pub divergence_reason: Option<String>,
    pub expectations: Vec<Expectation>,
    /// What the feasibility analysis found the vehicles cannot fly (empty: feasible).
    pub infeasible: Vec<String>,
    /// Live runs only: the SITL time (s since boot) at which mission time started.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mission_start_s: Option<f64>,
    /// Live runs only: what the bridge heard, and what it refused to believe.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub link: Option<LinkCounts>,
    /// Each vehicle's true position at the last sample, north-east-up, m, and that
    /// sample's mission time, s.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub final_pos_neu_m: Vec<[f64; 3]>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_t_s: Option<f64>,
    /// With `[safety]`: what the filter did and each vehicle's closest approach.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub separation: Option<super::separation::SeparationReport>,
}

/// The bridge's ingress counters of a live run, as `metrics.json` carries them.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct LinkCounts {
    pub frames_in: u64,
    pub frames_out: u64,
    /// Byte runs that were not valid frames.
    pub frames_rejected: u64,
    pub unknown_systems: u64,
    /// Frames from ground stations on the vehicles' links (PX4 forwards its GCS link).
    pub ground_station_frames: u64,
    pub duplicate_sysids: u64,
    /// SYSTEM_TIME claims the mission clock refused for disagreeing with the fleet's time.
    pub clock_claims_refused: u64,
    /// Own-state samples stamped with the fleet clock instead of their vehicle's.
    pub samples_restamped: u64,
    /// HEARTBEATs whose autopilot, type or mode encoding contradicted discovery.
    pub inconsistent_heartbeats: u64,
    /// With MAVLink 2 signing on: the frames refused, by reason.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub signing_refused: Option<skein_protocol::signing::RejectCounts>,
    /// Frames from new sources on a link that already knew as many as it keeps.
    pub sources_refused: u64,
    /// `skein run` only: the share of own-state samples whose setpoint reached the SITL
    /// vehicle before its next sample, while setpoints flowed (`latency.csv` per second).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub setpoints_on_time: Option<f64>,
}

/// "Last time ≥ threshold", tracked online.
#[derive(Debug, Clone, Copy, Default)]
struct Settle {
    last_at_or_above_s: Option<f64>,
    latest_above: bool,
}

impl Settle {
    fn record(&mut self, t_s: f64, value: f64, threshold: f64) {
        // NaN counts as not settled.
        self.latest_above = value.is_nan() || value >= threshold;
        if self.latest_above {
            self.last_at_or_above_s = Some(t_s);
        }
    }

    /// The last time the metric was ≥ the threshold; null if it never fell below it; 0 if
    /// it was always below.
    fn result(&self) -> Option<f64> {
        if self.latest_above {
            None
        } else {
            Some(self.last_at_or_above_s.unwrap_or(0.0))
        }
    }
}

/// Checkpoint times, s.
pub const CHECKPOINTS_S: [f64; 6] = [1.0, 5.0, 10.0, 20.0, 40.0, 60.0];

/// Accumulates metrics over a run.
#[derive(Debug, Clone)]
pub struct MetricsRecorder {
    mu1_1: Settle,
    mu1_0p1: Settle,
    mu2_1: Settle,
    mu2_0p1: Settle,
    max_abs_force_n: Vec3,
    saturated_until_s: Option<f64>,
    checkpoints: Vec<Checkpoint>,
    next_checkpoint: usize,
    first: Option<MetricSample>,
    last: Option<MetricSample>,
    formation_error_sum: f64,
    samples: usize,
    min_speed_mps: f64,
    /// Decimated series for figures.
    pub series: Vec<MetricSample>,
}

impl Default for MetricsRecorder {
    fn default() -> Self {
        Self {
            mu1_1: Settle::default(),
            mu1_0p1: Settle::default(),
            mu2_1: Settle::default(),
            mu2_0p1: Settle::default(),
            max_abs_force_n: Vec3::zeros(),
            saturated_until_s: None,
            checkpoints: Vec::new(),
            next_checkpoint: 0,
            first: None,
            last: None,
            formation_error_sum: 0.0,
            samples: 0,
            min_speed_mps: f64::INFINITY,
            series: Vec::new(),
        }
    }
}

impl MetricsRecorder {
    /// Records the metrics at one control instant; `keep` adds it to the figure series.
    pub fn record(&mut self, sample: MetricSample, min_speed_mps: f64, keep: bool) {
        let t = sample.t_s;
        self.mu1_1.record(t, sample.mu1_m, 1.0);
        self.mu1_0p1.record(t, sample.mu1_m, 0.1);
        if let Some(mu2) = sample.mu2_m {
            self.mu2_1.record(t, mu2, 1.0);
            self.mu2_0p1.record(t, mu2, 0.1);
        }
        while self.next_checkpoint < CHECKPOINTS_S.len() && t + 1e-9 >= CHECKPOINTS_S[self.next_checkpoint] {
            self.checkpoints.push(Checkpoint {
                t_s: CHECKPOINTS_S[self.next_checkpoint],
                mu1_m: sample.mu1_m,
                mu2_m: sample.mu2_m,
            });
            self.next_checkpoint += 1;
        }
        // μ1 is undefined (NaN) until a vehicle is under formation control, as in `skein run`
        // before the first HEARTBEAT shows OFFBOARD: the initial value is the first defined.
        if self.first.is_none() && sample.mu1_m.is_finite() {
            self.first = Some(sample);
        }
        self.last = Some(sample);
        // Undefined while no two members are neighbours (NaN): those instants do not count.
        if sample.formation_error_m.is_finite() {
            self.formation_error_sum += sample.formation_error_m;
            self.samples += 1;
        }
        self.min_speed_mps = self.min_speed_mps.min(min_speed_mps);
        if keep {
            self.series.push(sample);
        }
    }

    /// Records one vehicle's applied force at `t_s`.
    #[inline]
    pub fn record_force(&mut self, t_s: f64, applied_n: &Vec3, saturated: bool) {
        self.max_abs_force_n = self.max_abs_force_n.sup(&applied_n.abs());
        if saturated {
            self.saturated_until_s = Some(t_s);
        }
    }

    pub fn finish(&self, header: RunHeader, divergence_reason: Option<String>) -> Metrics {
        let last = self.last.unwrap_or(MetricSample {
            t_s: 0.0,
            mu1_m: f64::NAN,
            mu2_m: None,
            formation_error_m: f64::NAN,
        });
        let first = self.first.unwrap_or(last);
        Metrics {
            scenario: header.scenario,
            controller: header.controller,
            seed: header.seed,
            duration_s: header.duration_s,
            vehicles: header.vehicles,
            plant_rate_hz: header.plant_rate_hz,
            control_rate_hz: header.control_rate_hz,
            max_abs_force_n: self.max_abs_force_n.into(),
            force_bound_n: header.force_bound_n.into(),
            saturated_until_s: self.saturated_until_s,
            mu1_initial_m: first.mu1_m,
            mu1_final_m: last.mu1_m,
            mu2_final_m: last.mu2_m,
            formation_error_final_m: last.formation_error_m,
            formation_error_m: if self.samples > 0 {
                self.formation_error_sum / self.samples as f64
            } else {
                f64::NAN
            },
            mu1_settle_1m_s: self.mu1_1.result(),
            mu1_settle_0p1m_s: self.mu1_0p1.result(),
            mu2_settle_1m_s: last.mu2_m.and(self.mu2_1.result()),
            mu2_settle_0p1m_s: last.mu2_m.and(self.mu2_0p1.result()),
            min_speed_mps: self.min_speed_mps,
            checkpoints: self.checkpoints.clone(),
            diverged: divergence_reason.is_some(),
            divergence_reason,
            expectations: Vec::new(),
            infeasible: header.infeasible,
            mission_start_s: None,
            link: None,
            final_pos_neu_m: Vec::new(),
            final_t_s: None,
            separation: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Vec<Vec3> {
        let s = 60.0 * 2f64.sqrt();
        vec![
            Vec3::new(-60.0, -60.0, s),
            Vec3::new(60.0, 60.0, s),
            Vec3::new(-60.0, -60.0, -s),
            Vec3::new(60.0, 60.0, -s),
        ]
    }

    #[test]
    fn the_paper_square_has_zero_mu2_and_equal_sides() {
        let p = square();
        assert!(mu2(&p).unwrap() < 1e-12);
        assert!(((p[0] - p[1]).norm() - 169.7056).abs() < 1e-3);
        let g = Graph::complete(4, 1.0);
        assert!(formation_error(&g, &p, &p) < 1e-12);
        // Translating the whole formation changes neither.
        let moved: Vec<Vec3> = p.iter().map(|x| x + Vec3::new(5.0, 100.0, -3.0)).collect();
        assert!(mu2(&moved).unwrap() < 1e-9 && formation_error(&g, &moved, &p) < 1e-9);
    }

    #[test]
    fn mu1_is_the_mean_error_norm() {
        let e = [
            Vec3::new(3.0, 4.0, 0.0),
            Vec3::zeros(),
            Vec3::new(0.0, 0.0, 2.0),
            Vec3::new(1.0, 0.0, 0.0),
        ];
        assert_eq!(mu1(&e), 2.0);
        assert_eq!(mu2(&e[..3]), None);
        assert!(mu1(&[]).is_nan());
    }

    /// `sample_at`'s μ1 is [`mu1`] of the members' errors, and NaN without members.
    #[test]
    fn sampled_mu1_is_mu1_of_the_members() {
        let plan = Plan::fixed(
            crate::control::Trajectory::Line {
                start_m: [0.0, 0.0, 500.0],
                velocity_mps: [0.0, 100.0, 0.0],
            },
            square(),
        );
        let g = Graph::complete(4, 1.0);
        let t = 2.0;
        let centre_m = plan.centre(t).pos_neu_m;
        let pos: Vec<Vec3> = (0..4)
            .map(|k| plan.reference(k, t).pos_neu_m + Vec3::new(k as f64, 0.5, -1.0))
            .collect();
        let errors: Vec<Vec3> = (0..4).map(|k| pos[k] - (centre_m + square()[k])).collect();
        let mut scratch = SampleScratch::default();
        let member = [true, false, true, true];
        let some = sample_at(t, centre_m, &plan, &g, &pos, Some(&member), &mut scratch);
        assert_eq!(some.mu1_m, mu1(&[errors[0], errors[2], errors[3]]));
        let all = sample_at(t, centre_m, &plan, &g, &pos, None, &mut scratch);
        assert_eq!(all.mu1_m, mu1(&errors));
        let none = sample_at(t, centre_m, &plan, &g, &pos, Some(&[false; 4]), &mut scratch);
        assert!(none.mu1_m.is_nan());
    }

    /// Before any vehicle is under formation control μ1 is NaN (`skein run` before the first
    /// HEARTBEAT shows OFFBOARD); the initial μ1 is the first defined one.
    #[test]
    fn the_initial_mu1_is_the_first_defined() {
        let mut r = MetricsRecorder::default();
        let at = |t_s, mu1_m| MetricSample {
            t_s,
            mu1_m,
            mu2_m: None,
            formation_error_m: f64::NAN,
        };
        for (t, mu1) in [(0.0, f64::NAN), (0.1, 7.5), (0.2, 7.0)] {
            r.record(at(t, mu1), 10.0, true);
        }
        assert_eq!(r.first.map(|f| (f.t_s, f.mu1_m)), Some((0.1, 7.5)));
        assert_eq!(r.last.map(|f| f.mu1_m), Some(7.0));
        // Undefined formation errors (NaN) are left out of the mean.
        let mut r = MetricsRecorder::default();
        for (t, fe) in [(0.0, f64::NAN), (0.1, 2.0), (0.2, 4.0)] {
            r.record(
                MetricSample {
                    formation_error_m: fe,
                    ..at(t, 1.0)
                },
                10.0,
                false,
            );
        }
        assert_eq!((r.formation_error_sum, r.samples), (6.0, 2));
    }

    /// μ2 measures the paper's square: defined until a shape change begins, not after.
    #[test]
    fn mu2_is_undefined_once_the_shape_changes() {
        use crate::control::plan::{Plan, ShapeChange};
        use crate::control::Trajectory;
        let line = Trajectory::Line {
            start_m: [0.0, 0.0, 500.0],
            velocity_mps: [0.0, 100.0, 0.0],
        };
        let mut plan = Plan::fixed(line, square());
        plan.push_change(ShapeChange {
            start_s: 10.0,
            duration_s: 5.0,
            offsets_m: square().iter().map(|o| o * 2.0).collect(),
        });
        let g = Graph::complete(4, 1.0);
        let mut scratch = SampleScratch::default();
        let mut at = |t: f64| {
            let pos: Vec<Vec3> = (0..4).map(|k| plan.reference(k, t).pos_neu_m).collect();
            sample_at(t, plan.centre(t).pos_neu_m, &plan, &g, &pos, None, &mut scratch)
        };
        let before = at(9.0);
        assert!(before.mu2_m.is_some_and(|m| m < 1e-9) && before.mu1_m < 1e-9);
        let after = at(12.0);
        assert_eq!(after.mu2_m, None);
        assert!(after.mu1_m < 1e-9 && after.formation_error_m < 1e-9);
    }

    #[test]
    fn settle_time_is_the_last_time_at_or_above() {
        let mut s = Settle::default();
        for (t, v) in [(0.0, 5.0), (1.0, 0.5), (2.0, 1.5), (3.0, 0.2)] {
            s.record(t, v, 1.0);
        }
        assert_eq!(s.result(), Some(2.0));
        s.record(4.0, 3.0, 1.0);
        assert_eq!(s.result(), None);
        let mut below = Settle::default();
        below.record(0.0, 0.1, 1.0);
        assert_eq!(below.result(), Some(0.0));
    }
}
