//! A headless rehearsal before flight (issue #15): the scenario flown by `skein sim` on its
//! own plant, and what in it must stop the flight before any vehicle is commanded.
//!
//! The earlier checks look at numbers (gains × rates, the trajectory against the
//! envelope); a scenario can pass them all and still ask an aircraft for a hundred times
//! its thrust at its initial errors, saturate for the whole flight and diverge. A headless
//! run of the scenario sees that in well under a second for a small fleet, so `skein check`
//! and the pre-flight check of `fly` and `run` fly one. It refuses a run that:
//! - **diverges**: the simulator's own divergence rule, or μ1 ending more than twice its
//!   start (and at least [`GROWTH_M`] above it);
//! - **stays saturated**: some vehicle's force at one of its bounds (idle or full thrust
//!   included) for more than [`SATURATED_S`] in a row (the paper's own transients saturate
//!   for their first 7 s; a vehicle rejoining after a pilot override for about 10);
//! - **trips the envelope guard** ([`crate::guard`]) on any vehicle;
//! - **breaks the envelope** of `[guard]`: a vehicle below the altitude floor above home
//!   (default 20 m), slower than the stall margin × its 1 g stall speed (default 1.1), or
//!   two vehicles closer than the minimum separation (default 5 m). The paper's abstract
//!   point mass has none of these (it starts its vehicles 4 m apart at under 1 m/s), and
//!   its scenarios turn them off.
//!
//! Each problem carries its numbers and a suggested fix. The rehearsal flies the
//! scenario's own plant, the airframe plant too (`plant.model = "airframe"`), through the
//! mapping with the calibration the scenario believes.

use super::{run, RunOptions};
use crate::control::ForceBounds;
use crate::report::trace::col;
use crate::report::RunResult;
use crate::scenario::Scenario;
use skein_sitl::vehicle::stall_speed_mps;

/// The longest a vehicle's force may stay at a bound, s.
pub const SATURATED_S: f64 = 20.0;
/// The largest share of the flight's second half a vehicle's thrust may spend at a bound:
/// more is a limit cycle on the thrust axis, saturating on and off, which
/// [`SATURATED_S`] (a run in a row) does not see. light-aircraft.toml's gains on the
/// c172p's two-stage engine spend 14–70 % there headless (and held 30–42 % of their
/// setpoints at a throttle limit on JSBSim's c172p itself, in the shim's count of five
/// flights); the shipped airframe files spend 0–22 % (light-aircraft-miscalibrated the
/// most, light-aircraft 19 %), so the margin below this bound is thin.
pub const THRUST_AT_BOUND_SHARE: f64 = 0.25;
/// μ1 must not end this much above its start (besides doubling), m.
pub const GROWTH_M: f64 = 20.0;
/// Vehicle pairs × trace rows the separation scan looks at, at most (rows are strided
/// beyond it).
const SEPARATION_BUDGET: usize = 4_000_000;

/// What the rehearsal found; no problems means fit to fly.
#[derive(Debug, Clone, PartialEq)]
pub struct Rehearsal {
    pub flown_s: f64,
    pub problems: Vec<String>,
    /// Said but not refused: what the rehearsal could not judge.
    pub notes: Vec<String>,
    /// When μ1 went below 1 m, s (`None`: never).
    pub mu1_settle_1m_s: Option<f64>,
    /// μ1 at the end, m.
    pub mu1_final_m: f64,
}

/// The engine lag a scenario on the airframe plant is also rehearsed with, against its
/// calibrated one. A real engine is seldom the one first-order lag a calibration fits:
/// JSBSim's Cessna 172P is two lags of about 0.7 s (63 % of a step in 1.5 s, as one lag of
/// 1.5 s, but 10 % in 0.4 s), and gains that passed with one 1.5 s lag held its throttle
/// in a 0 ↔ 1 limit cycle (`tests/interop_jsbsim.rs`); headless, with one lag of 2 s,
/// they never bring μ1 below 1 m (9.3 m at 60 s, saturated to the end).
pub const ENGINE_LAG_MARGIN: f64 = 1.5;

/// How a scenario flew with its airframe's engine [`ENGINE_LAG_MARGIN`] times slower.
#[derive(Debug, Clone, PartialEq)]
pub struct SlowEngine {
    pub engine_tau_s: f64,
    pub rehearsal: Rehearsal,
}

impl Rehearsal {
    /// Fit to fly, and μ1 came below 1 m: what `skein tune` asks of a candidate.
    pub fn settles(&self) -> bool {
        self.problems.is_empty() && self.mu1_settle_1m_s.is_some()
    }
}

fn fly(s: &Scenario) -> RunResult {
    run(
        s,
        &RunOptions {
            record_trace: true,
            ..RunOptions::default()
        },
    )
}

/// Flies `s` headless with its airframe's engine [`ENGINE_LAG_MARGIN`] times slower;
/// `None` without an airframe plant.
pub fn with_slower_engine(s: &Scenario) -> Option<SlowEngine> {
    let mut c = s.clone();
    let m = c.plant.airframe_model.as_mut()?;
    m.engine_tau_s *= ENGINE_LAG_MARGIN;
    let engine_tau_s = m.engine_tau_s;
    let r = fly(&c);
    Some(SlowEngine {
        engine_tau_s,
        rehearsal: judge(&c, &r),
    })
}

/// Flies `s` headless, on its own seed and duration, and judges it.
pub fn rehearse(s: &Scenario) -> Rehearsal {
    judge(s, &fly(s))
}

/// For `skein check`, on the airframe plant: a note if `s`, whose rehearsal as calibrated
/// is `nominal`, fails it with its engine [`ENGINE_LAG_MARGIN`] times slower
/// ([`with_slower_engine`]), or no longer brings μ1 below 1 m.
pub fn engine_margin_note(s: &Scenario, nominal: &Rehearsal) -> Option<String> {
    let slow = with_slower_engine(s)?;
    let what = match (
        slow.rehearsal.problems.first(),
        nominal.mu1_settle_1m_s,
        slow.rehearsal.mu1_settle_1m_s,
    ) {
        (Some(problem), _, _) => format!("the rehearsal fails: {problem}"),
        (None, Some(t), None) => format!(
            "μ1 never comes below 1 m (it ends at {:.2} m; as calibrated, below 1 m after {t:.1} s)",
            slow.rehearsal.mu1_final_m
        ),
        _ => return None,
    };
    Some(format!(
        "with the engine {ENGINE_LAG_MARGIN}× slower than calibrated (τ = {:.2} s) {what}; an engine slower than its calibration, or of higher order, may hold the throttle in a limit cycle with these gains (`skein tune` proposes gains that keep this margin)",
        slow.engine_tau_s
    ))
}

/// The verdicts on a finished headless run of `s`.
pub fn judge(s: &Scenario, r: &RunResult) -> Rehearsal {
    let m = &r.metrics;
    let mut problems = Vec::new();
    let mut notes = Vec::new();
    let flown_s = r.series.last().map_or(0.0, |x| x.t_s);
    if m.diverged {
        problems.push(format!(
            "the headless rehearsal diverges at {flown_s:.1} s: {} (lower the graph weights and gains, or start closer to the slots)",
            m.divergence_reason.as_deref().unwrap_or("the simulator's divergence rule")
        ));
    } else if m.mu1_final_m > (2.0 * m.mu1_initial_m).max(m.mu1_initial_m + GROWTH_M) {
        problems.push(format!(
            "the headless rehearsal diverges: μ1 grew from {:.1} m to {:.1} m over {flown_s:.0} s (lower the graph weights and gains, or start closer to the slots)",
            m.mu1_initial_m, m.mu1_final_m
        ));
    }
    if let Some((k, from, to)) = r
        .trace
        .as_ref()
        .and_then(|t| longest_saturation(t, &s.bounds()))
        .filter(|(_, from, to)| to - from > SATURATED_S)
    {
        problems.push(format!(
            "vehicle {}'s force stays at its bounds for {:.1} s ({from:.1}–{to:.1} s of {:.0}; |F| up to [{:.0}, {:.0}, {:.0}] N against [{:.0}, {:.0}, {:.0}] N): the gains and weights ask for more than the airframe has — scale the graph weights and k3 down",
            k + 1,
            to - from,
            m.duration_s,
            m.max_abs_force_n[0],
            m.max_abs_force_n[1],
            m.max_abs_force_n[2],
            m.force_bound_n[0],
            m.force_bound_n[1],
            m.force_bound_n[2],
        ));
    }
    if let Some((k, share)) = r
        .trace
        .as_ref()
        .and_then(|t| thrust_at_bound(t, &s.bounds(), flown_s / 2.0))
        .filter(|(_, share)| *share > THRUST_AT_BOUND_SHARE)
    {
        problems.push(format!(
            "vehicle {}'s thrust is at a bound in {:.0} % of the flight's second half (from {:.1} s): a limit cycle on the thrust axis, the engine not following what the gains ask — lower the thrust axis's k2 and k3 (k2_axes, k3_axes) or the gains (skein tune)",
            k + 1,
            share * 100.0,
            flown_s / 2.0
        ));
    }
    if let Some(e) = m
        .expectations
        .iter()
        .find(|e| !e.passed && e.text.starts_with("no envelope guard tripped"))
    {
        problems.push(format!(
            "the envelope guard would release vehicles in flight: {} (see [guard])",
            e.detail
        ));
    }
    let g = &s.guard;
    let stall = s
        .vehicles
        .iter()
        .map(|v| stall_speed_mps(v.mass_kg, &s.plant.airframe, &s.airframe_limits()))
        .fold(0.0, f64::max);
    if let Some(margin) = g.stall_margin.filter(|k| m.min_speed_mps < k * stall) {
        problems.push(format!(
            "a vehicle slows to {:.1} m/s, below {margin} × the 1 g stall speed of {stall:.1} m/s (guard.stall_margin)",
            m.min_speed_mps
        ));
    }
    if let Some((k, axis, ratio, f)) = r.trace.as_ref().and_then(|t| initial_demand(t, &s.bounds())) {
        notes.push(format!(
            "at its initial errors the law asks vehicle {} for {f:.0} N of {axis}, {ratio:.1}× the force bound: expect saturation until the errors shrink (the paper's own start asks for 130×; what the rehearsal judges is the flight that follows)",
            k + 1
        ));
    }
    if let Some(note) = r.trace.as_ref().and_then(|t| authority_note(s, t)) {
        notes.push(note);
    }
    if let Some(trace) = &r.trace {
        let n = trace.vehicles();
        let lowest = (0..trace.rows())
            .flat_map(|row| (0..n).map(move |k| (row, k)))
            .map(|(row, k)| (trace.times_s[row], k, trace.get(row, k, col::POS + 2)))
            .min_by(|a, b| a.2.total_cmp(&b.2));
        if let (Some(floor), Some((t, k, z))) = (g.altitude_floor_m, lowest) {
            if z < floor {
                problems.push(format!(
                    "vehicle {} descends to {z:.1} m above home at {t:.1} s, below the {floor} m floor (guard.altitude_floor_m)",
                    k + 1
                ));
            }
        }
        if let Some(min) = g.min_separation_m {
            if let Some((t, a, b, d)) = closest_pair(trace).filter(|c| c.3 < min) {
                problems.push(format!(
                    "vehicles {} and {} pass {d:.1} m apart at {t:.1} s, closer than {min} m (guard.min_separation_m)",
                    a + 1,
                    b + 1
                ));
            }
        }
    }
    Rehearsal {
        flown_s,
        problems,
        notes,
        mu1_settle_1m_s: r.metrics.mu1_settle_1m_s,
        mu1_final_m: r.metrics.mu1_final_m,
    }
}

/// The largest ratio of the law's first designed force to the bound, over vehicles and
/// axes: (vehicle, axis, ratio, force).
fn initial_demand(
    trace: &crate::report::trace::Trace,
    bounds: &ForceBounds,
) -> Option<(usize, &'static str, f64, f64)> {
    const AXES: [&str; 3] = ["thrust", "side lift", "vertical lift"];
    if trace.rows() == 0 {
        return None;
    }
    let mut best: Option<(usize, &'static str, f64, f64)> = None;
    for k in 0..trace.vehicles() {
        for (i, axis) in AXES.iter().enumerate() {
            let f = trace.get(0, k, col::DESIGNED + i);
            let bound = bounds.lo_n[i].abs().max(bounds.hi_n[i].abs());
            let ratio = f.abs() / bound;
            if best.is_none_or(|b| ratio > b.2) {
                best = Some((k, axis, ratio, f));
            }
        }
    }
    best
}

/// One wind axis's demand at the start against the airframe's authority there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisDemand {
    pub vehicle: usize,
    pub axis: &'static str,
    /// What the law's first designed force asks beyond trimmed flight, m/s².
    pub demand_mps2: f64,
    /// What the airframe can give in that direction, m/s² (signed like the demand).
    pub authority_mps2: f64,
}

/// The acceleration each vehicle's first designed force asks for beyond trimmed level
/// flight, per wind axis, against what its airframe has in that direction: along the path
/// (T_max − D)/m forward and −D/m back (no reverse thrust); across it g·tan φ_max (the
/// turn a level bank at the limit makes); normal to it (min(q̄S·C_L,max, y0) − W)/m up and
/// −g down (zero lift). The worst ratio, per vehicle and axis. Eq. (3) at the start: F is
/// [T, L sin φ, L cos φ], trimmed it is [D, 0, W].
pub fn initial_authority(s: &Scenario, trace: &crate::report::trace::Trace) -> Option<AxisDemand> {
    if trace.rows() == 0 {
        return None;
    }
    let a = &s.plant.airframe;
    let limits = s.airframe_limits();
    let bounds = s.bounds();
    let g = skein_sitl::aircraft::GRAVITY_MPS2;
    let mut worst: Option<(f64, AxisDemand)> = None;
    for (k, v) in s.vehicles.iter().enumerate() {
        let m = v.mass_kg;
        let speed = v.initial.vel_neu_mps.norm();
        let weight = m * g;
        let drag = a.drag_n(speed, weight);
        let qbar_s = 0.5 * a.rho_kgpm3 * speed.max(a.min_airspeed_mps).powi(2) * a.wing_area_m2;
        let lift_max = (qbar_s * limits.cl_max).min(bounds.hi_n.z);
        let f = |i| trace.get(0, k, col::DESIGNED + i);
        let axes = [
            (
                "thrust",
                (f(0) - drag) / m,
                (bounds.hi_n.x.min(limits.max_thrust_n) - drag) / m,
                -drag / m,
            ),
            (
                "lateral",
                f(1) / m,
                g * limits.max_bank_rad.tan(),
                -g * limits.max_bank_rad.tan(),
            ),
            ("vertical", (f(2) - weight) / m, (lift_max - weight) / m, -g),
        ];
        for (axis, demand, up, down) in axes {
            let authority = if demand >= 0.0 { up } else { down };
            let ratio = if authority.abs() > 1e-9 {
                demand / authority
            } else {
                f64::INFINITY
            };
            if ratio.is_finite() && worst.is_none_or(|w| ratio > w.0) {
                worst = Some((
                    ratio,
                    AxisDemand {
                        vehicle: k,
                        axis,
                        demand_mps2: demand,
                        authority_mps2: authority,
                    },
                ));
            }
        }
    }
    worst.map(|w| w.1)
}

fn authority_note(s: &Scenario, trace: &crate::report::trace::Trace) -> Option<String> {
    let d = initial_authority(s, trace)?;
    let ratio = d.demand_mps2 / d.authority_mps2;
    (ratio > 1.0).then(|| {
        format!(
            "at its initial errors the law asks vehicle {} for {:+.1} m/s² along its {} axis, where its airframe has {:+.1} m/s² ({ratio:.1}×); `skein tune` scales the gains and weights to what it has",
            d.vehicle + 1,
            d.demand_mps2,
            d.axis,
            d.authority_mps2
        )
    })
}

/// The longest stretch of trace rows in which one vehicle's applied force sits at a bound
/// on some axis: (vehicle, from, to).
fn longest_saturation(
    trace: &crate::report::trace::Trace,
    bounds: &ForceBounds,
) -> Option<(usize, f64, f64)> {
    let at_bound = |f: f64, b: f64| (f - b).abs() <= 1e-6 * b.abs().max(1.0);
    let mut best: Option<(usize, f64, f64)> = None;
    for k in 0..trace.vehicles() {
        let mut since: Option<f64> = None;
        for row in 0..trace.rows() {
            let t = trace.times_s[row];
            let saturated = (0..3).any(|i| {
                let f = trace.get(row, k, col::APPLIED + i);
                at_bound(f, bounds.lo_n[i]) || at_bound(f, bounds.hi_n[i])
            });
            match (saturated, since) {
                (true, None) => since = Some(t),
                (false, Some(_)) => since = None,
                _ => {}
            }
            if let Some(from) = since {
                if best.is_none_or(|b| t - from > b.2 - b.1) {
                    best = Some((k, from, t));
                }
            }
        }
    }
    best
}

/// The vehicle whose applied thrust is at a bound in the largest share of the trace rows
/// from `after_s` on, and that share.
fn thrust_at_bound(
    trace: &crate::report::trace::Trace,
    bounds: &ForceBounds,
    after_s: f64,
) -> Option<(usize, f64)> {
    let at_bound = |f: f64, b: f64| (f - b).abs() <= 1e-6 * b.abs().max(1.0);
    let rows: Vec<usize> = (0..trace.rows())
        .filter(|&r| trace.times_s[r] >= after_s)
        .collect();
    if rows.is_empty() {
        return None;
    }
    (0..trace.vehicles())
        .map(|k| {
            let at = rows
                .iter()
                .filter(|&&r| {
                    let f = trace.get(r, k, col::APPLIED);
                    at_bound(f, bounds.lo_n.x) || at_bound(f, bounds.hi_n.x)
                })
                .count();
            (k, at as f64 / rows.len() as f64)
        })
        .max_by(|a, b| a.1.total_cmp(&b.1))
}

/// The closest approach of any two vehicles in the trace: (time, a, b, distance).
fn closest_pair(trace: &crate::report::trace::Trace) -> Option<(f64, usize, usize, f64)> {
    let n = trace.vehicles();
    let pairs = n * n.saturating_sub(1) / 2;
    if pairs == 0 {
        return None;
    }
    let stride = (pairs * trace.rows() / SEPARATION_BUDGET).max(1);
    let mut best: Option<(f64, usize, usize, f64)> = None;
    for row in (0..trace.rows()).step_by(stride) {
        let pos = |k: usize| [0, 1, 2].map(|c| trace.get(row, k, col::POS + c));
        for a in 0..n {
            let pa = pos(a);
            for b in a + 1..n {
                let pb = pos(b);
                let d = ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2) + (pa[2] - pb[2]).powi(2)).sqrt();
                if best.is_none_or(|x| d < x.3) {
                    best = Some((trace.times_s[row], a, b, d));
                }
            }
        }
    }
    best
}
