//! Expectations: what a mission must show, judged on its [`MissionSample`]s, each result
//! saying what was measured and by how much it passed or failed.

use skein_protocol::mode::Mode;
use skein_protocol::setpoint::AttitudeSetpoint;
use skein_sitl::mapping::AirframeLimits;

use super::{Event, MissionSample, VehicleMode};
use serde::Serialize;

/// One expectation's verdict, as `metrics.json` and the report carry it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Expectation {
    pub text: String,
    pub passed: bool,
    /// What was measured against the bound (for example "μ1 = 1.42 m at t = 31.0 s,
    /// 0.42 m over"); empty when the text says it all.
    #[serde(skip_serializing_if = "String::is_empty")]
    pub detail: String,
}

/// A metric of the fleet over time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MetricKind {
    Mu1,
    Mu2,
    FormationError,
    /// One vehicle's ‖e_1‖ (0-based slot).
    VehicleError(usize),
    /// The largest applied |F| component.
    MaxAbsForce,
    /// The smallest distance between two vehicles.
    Separation,
}

/// Metric names as a mission writes them.
pub const METRIC_NAMES: &str = "mu1, mu2, formation_error, vehicle_error, max_abs_force, separation";

impl MetricKind {
    /// `None` for an unknown name; `vehicle` is required by `vehicle_error` only.
    pub fn parse(name: &str, vehicle: Option<usize>) -> Option<Result<Self, &'static str>> {
        Some(Ok(match name {
            "mu1" => MetricKind::Mu1,
            "mu2" => MetricKind::Mu2,
            "formation_error" => MetricKind::FormationError,
            "vehicle_error" => match vehicle {
                Some(k) => MetricKind::VehicleError(k),
                None => return Some(Err("vehicle_error needs `vehicle`")),
            },
            "max_abs_force" => MetricKind::MaxAbsForce,
            "separation" => MetricKind::Separation,
            _ => return None,
        }))
    }

    fn name(self) -> String {
        match self {
            MetricKind::Mu1 => "μ1".into(),
            MetricKind::Mu2 => "μ2".into(),
            MetricKind::FormationError => "formation error".into(),
            MetricKind::VehicleError(k) => format!("vehicle {} error", k + 1),
            MetricKind::MaxAbsForce => "max |F|".into(),
            MetricKind::Separation => "separation".into(),
        }
    }

    fn unit(self) -> &'static str {
        match self {
            MetricKind::MaxAbsForce => "N",
            _ => "m",
        }
    }

    /// The value at a sample; `None` where it is undefined (μ2 without four members, a
    /// metric with no members).
    fn value(self, s: &MissionSample) -> Option<f64> {
        let v = match self {
            MetricKind::Mu1 => s.mu1_m,
            MetricKind::Mu2 => s.mu2_m?,
            MetricKind::FormationError => s.formation_error_m,
            MetricKind::VehicleError(k) => *s.vehicle_error_m.get(k)?,
            MetricKind::MaxAbsForce => s.max_abs_force_n.iter().fold(0.0, |m: f64, x| m.max(*x)),
            MetricKind::Separation => s.min_separation_m,
        };
        // With one vehicle left, separation is +∞: vacuously above any bound.
        let defined = v.is_finite() || (v == f64::INFINITY && self == MetricKind::Separation);
        defined.then_some(v)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bound {
    Below(f64),
    Above(f64),
}

/// The part of the mission a metric expectation covers (mission time, s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Window {
    Whole,
    After(f64),
    During(f64, f64),
}

impl Window {
    fn contains(self, t_s: f64) -> bool {
        match self {
            Window::Whole => true,
            Window::After(a) => t_s >= a - 1e-9,
            Window::During(a, b) => t_s >= a - 1e-9 && t_s <= b + 1e-9,
        }
    }

    fn describe(self) -> String {
        match self {
            Window::Whole => "throughout".into(),
            Window::After(a) => format!("after {a} s"),
            Window::During(a, b) => format!("during {a}–{b} s"),
        }
    }
}

/// One expectation, validated.
#[derive(Debug, Clone, PartialEq)]
pub enum Expect {
    Metric {
        metric: MetricKind,
        bound: Bound,
        window: Window,
    },
    /// Vehicle reaches (or never reaches) a mode within `within_s` of an event's start or
    /// end. `mode: None` means lost.
    Mode {
        vehicle: usize,
        mode: Option<Mode>,
        event: usize,
        from_end: bool,
        within_s: Option<f64>,
        never: bool,
    },
    /// No NaN or out-of-limit setpoint went out (live runs count them; the headless
    /// simulator checks every applied force against the bounds).
    SetpointsValid,
    /// The pre-flight feasibility analysis judged the mission feasible (or not).
    Feasible(bool),
}

/// What the evaluation needs besides the samples.
#[derive(Debug, Clone, Copy)]
pub struct Context<'a> {
    pub events: &'a [Event],
    /// (bad, total) setpoints or applied forces.
    pub setpoints: (usize, usize),
    /// The feasibility analysis' findings; empty means feasible.
    pub infeasible: &'a [String],
}

/// Judges every expectation.
pub fn evaluate(expects: &[Expect], samples: &[MissionSample], cx: &Context<'_>) -> Vec<Expectation> {
    expects.iter().map(|e| judge(e, samples, cx)).collect()
}

/// Where an expectation stands part-way through a mission.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Standing {
    /// It could still go either way.
    Pending,
    Pass,
    Fail,
}

impl Standing {
    pub fn name(self) -> &'static str {
        match self {
            Standing::Pending => "pending",
            Standing::Pass => "pass",
            Standing::Fail => "fail",
        }
    }
}

/// Judges every expectation on the samples so far, up to mission time `t_s` (`ended`: the
/// mission is over), and says which verdicts are already final. A verdict is final when no
/// later sample can change it: a metric's worst sample only gets worse, so a breach is
/// final at once and a pass once its window has closed; a mode reached in time is final,
/// and a deadline passed without it; a "never" is final once broken. The rest wait for the
/// end (the setpoint check too: a live run counts its setpoints when it ends).
pub fn evaluate_live(
    expects: &[Expect],
    samples: &[MissionSample],
    cx: &Context<'_>,
    t_s: f64,
    ended: bool,
) -> Vec<(Expectation, Standing)> {
    expects
        .iter()
        .map(|e| {
            let verdict = judge(e, samples, cx);
            let standing = if ended {
                if verdict.passed {
                    Standing::Pass
                } else {
                    Standing::Fail
                }
            } else {
                standing(e, verdict.passed, samples, cx, t_s)
            };
            (verdict, standing)
        })
        .collect()
}

fn standing(e: &Expect, passed: bool, samples: &[MissionSample], cx: &Context<'_>, t_s: f64) -> Standing {
    let settled = |final_pass: bool, final_fail: bool| {
        if passed && final_pass {
            Standing::Pass
        } else if !passed && final_fail {
            Standing::Fail
        } else {
            Standing::Pending
        }
    };
    match *e {
        Expect::Metric { metric, window, .. } => {
            let closed = matches!(window, Window::During(_, b) if t_s > b + 1e-9);
            let measured = samples
                .iter()
                .any(|s| window.contains(s.t_s) && metric.value(s).is_some());
            settled(closed, measured)
        }
        Expect::Mode {
            event,
            from_end,
            within_s,
            never,
            ..
        } => {
            let t0 = edge_s(&cx.events[event], from_end);
            let deadline_passed = within_s.is_some_and(|w| t_s > t0 + w + 1e-9);
            if never {
                settled(false, true)
            } else {
                settled(true, deadline_passed)
            }
        }
        Expect::SetpointsValid => Standing::Pending,
        Expect::Feasible(_) => settled(true, true),
    }
}

/// When an event starts, or ends (`from_end`; an event without an end ends as it starts).
fn edge_s(event: &Event, from_end: bool) -> f64 {
    if from_end {
        event.end_s.unwrap_or(event.at_s)
    } else {
        event.at_s
    }
}

fn judge(e: &Expect, samples: &[MissionSample], cx: &Context<'_>) -> Expectation {
    match *e {
        Expect::Metric {
            metric,
            bound,
            window,
        } => judge_metric(metric, bound, window, samples),
        Expect::Mode {
            vehicle,
            mode,
            event,
            from_end,
            within_s,
            never,
        } => judge_mode(
            vehicle,
            mode,
            &cx.events[event],
            from_end,
            within_s,
            never,
            samples,
        ),
        Expect::SetpointsValid => {
            let (bad, total) = cx.setpoints;
            Expectation {
                text: "no NaN or out-of-limit setpoint".into(),
                passed: bad == 0 && total > 0,
                detail: format!("{bad} of {total} bad"),
            }
        }
        Expect::Feasible(want) => {
            let feasible = cx.infeasible.is_empty();
            Expectation {
                text: format!(
                    "the mission is judged {}",
                    if want { "feasible" } else { "infeasible" }
                ),
                passed: feasible == want,
                detail: if feasible {
                    "no finding".into()
                } else {
                    cx.infeasible.join("; ")
                },
            }
        }
    }
}

fn judge_metric(metric: MetricKind, bound: Bound, window: Window, samples: &[MissionSample]) -> Expectation {
    let (name, unit) = (metric.name(), metric.unit());
    let (relation, limit) = match bound {
        Bound::Below(x) => ("below", x),
        Bound::Above(x) => ("above", x),
    };
    let text = format!("{name} {relation} {limit} {unit} {}", window.describe());
    // The worst sample: the largest value for "below", the smallest for "above".
    let mut worst: Option<(f64, f64)> = None;
    let mut count = 0usize;
    for s in samples.iter().filter(|s| window.contains(s.t_s)) {
        let Some(v) = metric.value(s) else { continue };
        count += 1;
        let worse = match (bound, worst) {
            (_, None) => true,
            (Bound::Below(_), Some((_, w))) => v > w,
            (Bound::Above(_), Some((_, w))) => v < w,
        };
        if worse {
            worst = Some((s.t_s, v));
        }
    }
    let Some((t, v)) = worst else {
        return Expectation {
            text,
            passed: false,
            detail: format!("no sample of {name} in the window (the run ended, or it was undefined)"),
        };
    };
    let (passed, margin) = match bound {
        Bound::Below(x) => (v < x, x - v),
        Bound::Above(x) => (v > x, v - x),
    };
    let detail = if passed {
        format!("worst {v:.3} {unit} at t = {t:.2} s, {margin:.3} {unit} inside ({count} samples)")
    } else {
        format!(
            "{v:.3} {unit} at t = {t:.2} s, {:.3} {unit} {}",
            margin.abs(),
            if matches!(bound, Bound::Below(_)) {
                "over"
            } else {
                "under"
            }
        )
    };
    Expectation { text, passed, detail }
}

fn mode_matches(m: VehicleMode, want: Option<Mode>) -> bool {
    match (m, want) {
        (VehicleMode::Lost, None) => true,
        (VehicleMode::Flying(a), Some(b)) => a == b,
        _ => false,
    }
}

fn judge_mode(
    vehicle: usize,
    mode: Option<Mode>,
    event: &Event,
    from_end: bool,
    within_s: Option<f64>,
    never: bool,
    samples: &[MissionSample],
) -> Expectation {
    let mode_name = mode.map_or("lost", |m| VehicleMode::Flying(m).name());
    let edge = if from_end { "end" } else { "start" };
    let t0 = edge_s(event, from_end);
    // A sample at the event's own instant was taken before the event acted: "never" looks
    // strictly after it.
    let reached = samples
        .iter()
        .filter(|s| {
            if never {
                s.t_s > t0 + 1e-9
            } else {
                s.t_s >= t0 - 1e-9
            }
        })
        .find(|s| s.modes.get(vehicle).is_some_and(|m| mode_matches(*m, mode)))
        .map(|s| s.t_s - t0);
    let last_t = samples.last().map_or(f64::NAN, |s| s.t_s);
    if never {
        let text = format!(
            "vehicle {} never {mode_name} after the {edge} of {}",
            vehicle + 1,
            event.name
        );
        return match reached {
            Some(dt) => Expectation {
                text,
                passed: false,
                detail: format!("{mode_name} {dt:.2} s after it"),
            },
            None => Expectation {
                text,
                passed: true,
                detail: format!("not {mode_name} up to t = {last_t:.1} s"),
            },
        };
    }
    let within = within_s.unwrap_or(f64::INFINITY);
    let text = format!(
        "vehicle {} {mode_name} within {within} s of the {edge} of {}",
        vehicle + 1,
        event.name
    );
    match reached {
        Some(dt) if dt <= within + 1e-9 => Expectation {
            text,
            passed: true,
            detail: format!("{mode_name} {dt:.2} s after it"),
        },
        Some(dt) => Expectation {
            text,
            passed: false,
            detail: format!("{mode_name} only {dt:.2} s after it, {:.2} s late", dt - within),
        },
        None => Expectation {
            text,
            passed: false,
            detail: format!("never {mode_name} up to t = {last_t:.1} s"),
        },
    }
}

/// The checks every live flight must pass, whatever its scenario expects: every
/// commanded vehicle engaged (`engaged` = (engaged, commanded)), and no setpoint was NaN
/// or out of limits (`setpoints` = (bad, total), judged by [`setpoint_in_limits`]).
///
/// `given_up` are the vehicles the discovery deadline gave up, (vehicle from 1, why).
/// `trips` are the envelope guard's releases, (vehicle from 1, what broke): a run in which
/// the guard had to act never passes.
pub fn live_checks(
    engaged: (usize, usize),
    given_up: &[(usize, String)],
    setpoints: (usize, usize),
    trips: &[(usize, String)],
) -> Vec<Expectation> {
    let ((engaged, commanded), (bad, total)) = (engaged, setpoints);
    vec![
        Expectation {
            text: format!("every commanded vehicle engaged ({engaged}/{commanded})"),
            passed: engaged == commanded,
            detail: by_vehicle(given_up),
        },
        Expectation {
            text: format!("no NaN or out-of-limit setpoint ({bad} of {total} bad)"),
            passed: bad == 0,
            detail: String::new(),
        },
        guard_check(trips),
    ]
}

/// "No envelope guard tripped", failed with every breach when one did.
pub fn guard_check(trips: &[(usize, String)]) -> Expectation {
    Expectation {
        text: format!("no envelope guard tripped ({} tripped)", trips.len()),
        passed: trips.is_empty(),
        detail: by_vehicle(trips),
    }
}

/// `vehicle 2: why; vehicle 3: why`.
fn by_vehicle(reasons: &[(usize, String)]) -> String {
    reasons
        .iter()
        .map(|(v, why)| format!("vehicle {v}: {why}"))
        .collect::<Vec<_>>()
        .join("; ")
}

/// Whether a setpoint the bridge sent is finite and inside the airframe's limits: throttle
/// in 0..1, pitch within its limits, roll within ±π.
pub fn setpoint_in_limits(sp: &AttitudeSetpoint, lim: &AirframeLimits) -> bool {
    [sp.roll_rad, sp.pitch_rad, sp.yaw_rad, sp.thrust]
        .iter()
        .all(|x| x.is_finite())
        && (0.0..=1.0).contains(&sp.thrust)
        && sp.pitch_rad >= lim.min_pitch_rad
        && sp.pitch_rad <= lim.max_pitch_rad
        && sp.roll_rad.abs() <= std::f64::consts::PI
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::Action;

    fn sample(t_s: f64, mu1_m: f64, mode: VehicleMode) -> MissionSample {
        MissionSample {
            t_s,
            mu1_m,
            mu2_m: None,
            formation_error_m: 0.0,
            vehicle_error_m: vec![mu1_m],
            min_separation_m: 50.0,
            max_abs_force_n: [10.0, 0.0, 0.0],
            modes: vec![mode],
        }
    }

    fn series() -> Vec<MissionSample> {
        let ext = VehicleMode::Flying(Mode::External);
        let hold = VehicleMode::Flying(Mode::Hold);
        (0..100)
            .map(|k| {
                let t = k as f64 * 0.1;
                sample(
                    t,
                    10.0 / (1.0 + t),
                    if (5.0..7.0).contains(&t) { hold } else { ext },
                )
            })
            .collect()
    }

    fn cx(events: &[Event]) -> Context<'_> {
        Context {
            events,
            setpoints: (0, 10),
            infeasible: &[],
        }
    }

    #[test]
    fn metric_windows_judge_the_worst_sample_and_say_by_how_much() {
        let s = series();
        let pass = judge_metric(MetricKind::Mu1, Bound::Below(2.0), Window::After(4.05), &s);
        assert!(pass.passed, "{pass:?}");
        let fail = judge_metric(MetricKind::Mu1, Bound::Below(2.0), Window::After(3.0), &s);
        // μ1(3.0) = 2.5: 0.5 m over.
        assert!(!fail.passed && fail.detail.contains("0.500 m over"), "{fail:?}");
        let above = judge_metric(MetricKind::Mu1, Bound::Above(4.5), Window::During(0.0, 1.0), &s);
        assert!(above.passed);
        let empty = judge_metric(MetricKind::Mu1, Bound::Below(2.0), Window::After(100.0), &s);
        assert!(!empty.passed, "an empty window cannot pass");
        let mu2 = judge_metric(MetricKind::Mu2, Bound::Below(1.0), Window::Whole, &s);
        assert!(!mu2.passed, "an undefined metric cannot pass");
    }

    #[test]
    fn mode_expectations_time_the_transition_from_the_event() {
        let s = series();
        let ev = [Event {
            name: "cut".into(),
            kind: "link_cut",
            at_s: 4.0,
            end_s: Some(6.5),
            action: Action::LinkCut { vehicle: 0 },
        }];
        let hold = |within, never, from_end| Expect::Mode {
            vehicle: 0,
            mode: Some(Mode::Hold),
            event: 0,
            from_end,
            within_s: within,
            never,
        };
        let r = evaluate(
            &[
                hold(Some(1.5), false, false),
                hold(Some(0.5), false, false),
                hold(None, true, true),
            ],
            &s,
            &cx(&ev),
        );
        assert!(r[0].passed, "{:?}", r[0]);
        assert!(!r[1].passed && r[1].detail.contains("late"), "{:?}", r[1]);
        assert!(!r[2].passed, "still in hold at the cut's end: {:?}", r[2]);
        let back = Expect::Mode {
            vehicle: 0,
            mode: Some(Mode::External),
            event: 0,
            from_end: true,
            within_s: Some(1.0),
            never: false,
        };
        assert!(evaluate(&[back], &s, &cx(&ev))[0].passed);
    }

    #[test]
    fn live_checks_fail_on_a_missed_engagement_or_one_bad_setpoint() {
        let all = |v: Vec<Expectation>| v.iter().map(|e| e.passed).collect::<Vec<_>>();
        assert_eq!(
            all(live_checks((4, 4), &[], (0, 100), &[])),
            vec![true, true, true]
        );
        assert_eq!(
            all(live_checks((3, 4), &[], (1, 100), &[])),
            vec![false, false, true]
        );
        assert_eq!(
            live_checks((3, 4), &[], (1, 100), &[])[1].text,
            "no NaN or out-of-limit setpoint (1 of 100 bad)"
        );
        // A tripped guard fails the run, with what broke.
        let trip = [(2, "sinking at 18.0 m/s, faster than 10 m/s".to_string())];
        let c = &live_checks((4, 4), &[], (0, 100), &trip)[2];
        assert!(
            !c.passed && c.detail == "vehicle 2: sinking at 18.0 m/s, faster than 10 m/s",
            "{c:?}"
        );
        let lim = AirframeLimits::PAPER;
        let ok = AttitudeSetpoint {
            roll_rad: 0.3,
            pitch_rad: 0.0,
            yaw_rad: 1.0,
            thrust: 0.5,
        };
        assert!(setpoint_in_limits(&ok, &lim));
        for bad in [
            AttitudeSetpoint { thrust: 1.01, ..ok },
            AttitudeSetpoint {
                thrust: f64::NAN,
                ..ok
            },
            AttitudeSetpoint {
                yaw_rad: f64::INFINITY,
                ..ok
            },
            AttitudeSetpoint {
                pitch_rad: lim.max_pitch_rad + 1e-9,
                ..ok
            },
            AttitudeSetpoint {
                pitch_rad: lim.min_pitch_rad - 1e-9,
                ..ok
            },
            AttitudeSetpoint { roll_rad: 3.2, ..ok },
        ] {
            assert!(!setpoint_in_limits(&bad, &lim), "{bad:?}");
        }
    }
}
