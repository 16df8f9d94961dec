//! A mission judged while it flies, for the operator's console: the fleet sampled in
//! mission time, the paper's metrics of the latest sample, and where each `[[expect]]`
//! stands ([`expect::evaluate_live`]). The verdict that counts is still the one computed
//! from the whole record at the end; this one is what an operator watches.
//!
//! Memory is bounded whatever the mission clock does: at most [`MAX_SAMPLES`] samples are
//! kept, and when they are full every other one is dropped and the interval doubles, so
//! a long flight keeps an even, coarser record.

use crate::control::{Graph, Plan, Vec3};

use super::expect::{self, Context, Expect, Expectation, Standing};
use super::record::{MissionRecorder, MissionSample};
use super::{Event, VehicleMode};

/// Samples kept at most.
pub const MAX_SAMPLES: usize = 4096;
/// The finest interval between samples, mission time, s.
pub const SAMPLE_EVERY_S: f64 = 0.1;

/// What a live mission needs of its scenario.
#[derive(Debug, Clone)]
pub struct MissionPlan {
    pub plan: Plan,
    pub graph: Graph,
    pub expects: Vec<Expect>,
    pub events: Vec<Event>,
    pub infeasible: Vec<String>,
    /// Where each vehicle starts, north-east-up, m: its position until it reports one.
    pub initial_neu_m: Vec<Vec3>,
    pub duration_s: f64,
}

#[derive(Debug, Clone)]
pub struct LiveMission {
    pub mission: MissionPlan,
    recorder: MissionRecorder,
    every_s: f64,
    next_s: f64,
    pos_neu_m: Vec<Vec3>,
    modes: Vec<VehicleMode>,
    member: Vec<bool>,
}

impl LiveMission {
    pub fn new(mission: MissionPlan) -> Self {
        let n = mission.initial_neu_m.len();
        let judged = mission.expects.iter().any(|e| {
            matches!(
                e,
                Expect::Metric {
                    metric: crate::mission::MetricKind::Separation,
                    ..
                }
            )
        });
        let mut recorder = MissionRecorder::default();
        recorder.skip_separation = !judged;
        Self {
            pos_neu_m: mission.initial_neu_m.clone(),
            mission,
            recorder,
            every_s: SAMPLE_EVERY_S,
            next_s: 0.0,
            modes: vec![VehicleMode::Flying(skein_protocol::mode::Mode::Hold); n],
            member: vec![false; n],
        }
    }

    /// Counts one applied force of a commanded vehicle towards the next sample.
    pub fn record_force(&mut self, applied_n: &Vec3) {
        self.recorder.record_force(applied_n);
    }

    /// Samples the fleet at mission time `t_s` (each vehicle's latest position and mode,
    /// `None` before its first), if a sample is due; whether one was taken. Times before
    /// the mission's start, past its end, or not finite are not sampled.
    pub fn observe(&mut self, t_s: f64, fleet: &[Option<(Vec3, VehicleMode)>]) -> bool {
        if !(t_s.is_finite() && t_s >= self.next_s - 1e-9 && t_s <= self.mission.duration_s + 1e-9) {
            return false;
        }
        for (k, state) in fleet.iter().enumerate().take(self.pos_neu_m.len()) {
            if let Some((p, mode)) = state {
                self.pos_neu_m[k] = *p;
                self.modes[k] = *mode;
            }
            self.member[k] = self.modes[k] == VehicleMode::Flying(skein_protocol::mode::Mode::External);
        }
        let m = &self.mission;
        self.recorder
            .record(t_s, &m.plan, &m.graph, &self.pos_neu_m, &self.modes, &self.member);
        if self.recorder.samples.len() >= MAX_SAMPLES {
            // Keep every other sample, the first and the latest included.
            let samples = std::mem::take(&mut self.recorder.samples);
            let last = samples.len() - 1;
            self.recorder.samples = samples
                .into_iter()
                .enumerate()
                .filter(|(i, _)| i % 2 == 0 || *i == last)
                .map(|(_, s)| s)
                .collect();
            self.every_s *= 2.0;
        }
        self.next_s = t_s + self.every_s;
        true
    }

    pub fn samples(&self) -> &[MissionSample] {
        &self.recorder.samples
    }

    pub fn latest(&self) -> Option<&MissionSample> {
        self.recorder.samples.last()
    }

    /// Each expectation's verdict on the samples so far, and whether it is final, at
    /// mission time `t_s` (`ended`: the mission is over).
    pub fn standings(&self, t_s: f64, ended: bool) -> Vec<(Expectation, Standing)> {
        let m = &self.mission;
        let cx = Context {
            events: &m.events,
            // Counted by the live run when it ends (`Expect::SetpointsValid` waits for it).
            setpoints: (0, 0),
            infeasible: &m.infeasible,
        };
        expect::evaluate_live(&m.expects, &self.recorder.samples, &cx, t_s, ended)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::{Bound, MetricKind, Window};
    use skein_protocol::mode::Mode;

    fn mission(expects: Vec<Expect>, duration_s: f64) -> LiveMission {
        let s = crate::scenario::parse(
            include_str!("../../configs/paper-backstepping.toml"),
            "paper-backstepping.toml",
        )
        .expect("the paper's scenario");
        LiveMission::new(MissionPlan {
            plan: s.plan.clone(),
            graph: s.graph.clone(),
            expects,
            events: s.events.clone(),
            infeasible: Vec::new(),
            initial_neu_m: s.vehicles.iter().map(|v| v.initial.pos_neu_m).collect(),
            duration_s,
        })
    }

    /// Every vehicle exactly in its slot (μ1 = 0) or `off_m` north of it.
    fn fleet(m: &LiveMission, t_s: f64, off_m: f64) -> Vec<Option<(Vec3, VehicleMode)>> {
        let centre = m.mission.plan.centre(t_s).pos_neu_m;
        (0..4)
            .map(|k| {
                let slot = centre + m.mission.plan.offset(k, t_s).0;
                Some((
                    slot + Vec3::new(off_m, 0.0, 0.0),
                    VehicleMode::Flying(Mode::External),
                ))
            })
            .collect()
    }

    #[test]
    fn a_breach_is_final_at_once_and_a_pass_only_when_the_window_closes() {
        let below = |window| Expect::Metric {
            metric: MetricKind::Mu1,
            bound: Bound::Below(1.0),
            window,
        };
        let mut m = mission(vec![below(Window::During(0.0, 2.0)), below(Window::Whole)], 10.0);
        for k in 0..=15 {
            let t = k as f64 * 0.1;
            assert!(m.observe(t, &fleet(&m, t, 0.0)));
        }
        let mu1 = m.latest().unwrap().mu1_m;
        assert!(mu1 < 1e-9, "in the slots μ1 is zero, got {mu1}");
        let s: Vec<Standing> = m.standings(1.5, false).iter().map(|x| x.1).collect();
        assert_eq!(s, [Standing::Pending, Standing::Pending]);
        for k in 16..=25 {
            let t = k as f64 * 0.1;
            m.observe(t, &fleet(&m, t, 0.0));
        }
        let s: Vec<Standing> = m.standings(2.5, false).iter().map(|x| x.1).collect();
        assert_eq!(
            s,
            [Standing::Pass, Standing::Pending],
            "the 0–2 s window has closed"
        );
        // 2 m off: μ1 = 2 m breaks the whole-run bound for good.
        m.observe(2.6, &fleet(&m, 2.6, 2.0));
        assert!((m.latest().unwrap().mu1_m - 2.0).abs() < 1e-9);
        let s: Vec<Standing> = m.standings(2.6, false).iter().map(|x| x.1).collect();
        assert_eq!(s, [Standing::Pass, Standing::Fail]);
        // At the end the whole-run verdict is the full evaluation's.
        let s: Vec<Standing> = m.standings(10.0, true).iter().map(|x| x.1).collect();
        assert_eq!(s, [Standing::Pass, Standing::Fail]);
    }

    #[test]
    fn memory_is_bounded_whatever_the_clock_does() {
        let mut m = mission(Vec::new(), 1e9);
        let mut t = 0.0;
        let mut taken = 0usize;
        for _ in 0..200_000 {
            t += 0.5;
            taken += usize::from(m.observe(t, &fleet(&m, t, 0.0)));
        }
        assert!(m.samples().len() <= MAX_SAMPLES);
        assert!(taken > MAX_SAMPLES, "it kept sampling, more coarsely ({taken})");
        // Still in time order, first sample kept.
        assert!(m.samples().windows(2).all(|w| w[0].t_s < w[1].t_s));
        assert_eq!(m.samples()[0].t_s, 0.5);
        // Frames' nonsense times are not sampled.
        assert!(!m.observe(f64::NAN, &fleet(&m, 0.0, 0.0)));
        assert!(!m.observe(2e9, &fleet(&m, 0.0, 0.0)));
    }
}
