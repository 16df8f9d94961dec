//! `[[event]]` and `[[expect]]` → the mission timeline, compiled plant profiles and plan,
//! and the expectations. Every error names the entry (1-based) and its field.

use skein_sitl::net::impair::Impairment;
use skein_sitl::profile::{presets, VectorProfile};

use super::check::Checker;
use super::raw::{RawEvent, RawExpect, RawProfile};
use super::{PlantConfig, Scenario, ScenarioError};
use crate::control::{Gains, Leg, Plan, ShapeChange, Vec3};
use crate::mission::expect::{Bound, Expect, MetricKind, Window, METRIC_NAMES};
use crate::mission::{parse_mode, Action, Event, MODE_NAMES};

type Result<T> = std::result::Result<T, ScenarioError>;

/// A `reboot` event's boot time (its `duration_s`) when none is given, s, and the most.
const DEFAULT_BOOT_S: f64 = 2.0;
const MAX_BOOT_S: f64 = 60.0;

/// Event kinds and the fields each takes (besides id, kind and its timing).
const KINDS: &[(&str, &[&str])] = &[
    (
        "actuator_fault",
        &["vehicle", "vehicles", "duration_s", "effectiveness"],
    ),
    (
        "disturbance",
        &["vehicle", "vehicles", "duration_s", "disturbance"],
    ),
    ("gust", &["vehicle", "vehicles", "duration_s", "gust"]),
    ("link_cut", &["vehicle", "duration_s"]),
    (
        "link_impair",
        &["vehicle", "duration_s", "loss", "latency_ms", "jitter_ms"],
    ),
    ("vehicle_loss", &["vehicle"]),
    ("reboot", &["vehicle", "duration_s"]),
    ("pilot_mode", &["vehicle", "mode"]),
    ("trajectory", &["trajectory"]),
    (
        "formation",
        &["offsets_m", "assign", "transition_s", "leave", "join"],
    ),
    ("gains", &["vehicle", "vehicles", "k1", "k2", "k3", "lambda"]),
];

/// The optional fields `e` sets, by name.
fn present(e: &RawEvent) -> Vec<&'static str> {
    let mut out = Vec::new();
    let mut add = |set: bool, name: &'static str| {
        if set {
            out.push(name);
        }
    };
    add(e.vehicle.is_some(), "vehicle");
    add(e.vehicles.is_some(), "vehicles");
    add(e.duration_s.is_some(), "duration_s");
    add(e.effectiveness.is_some(), "effectiveness");
    add(e.disturbance.is_some(), "disturbance");
    add(e.gust.is_some(), "gust");
    add(e.loss.is_some(), "loss");
    add(e.latency_ms.is_some(), "latency_ms");
    add(e.jitter_ms.is_some(), "jitter_ms");
    add(e.mode.is_some(), "mode");
    add(e.trajectory.is_some(), "trajectory");
    add(e.offsets_m.is_some(), "offsets_m");
    add(e.assign.is_some(), "assign");
    add(e.transition_s.is_some(), "transition_s");
    add(e.leave.is_some(), "leave");
    add(e.join.is_some(), "join");
    add(e.k1.is_some(), "k1");
    add(e.k2.is_some(), "k2");
    add(e.k3.is_some(), "k3");
    add(e.lambda.is_some(), "lambda");
    out
}

/// What the mission adds to a scenario.
pub(super) struct Mission {
    pub events: Vec<Event>,
    pub expects: Vec<Expect>,
}

struct EventBuilder<'a, 'c> {
    c: &'a Checker<'c>,
    n: usize,
    base_gains: Gains,
}

impl EventBuilder<'_, '_> {
    /// A 1-based slot → 0-based, or an error naming `field`.
    fn slot(&self, field: &str, v: usize) -> Result<usize> {
        if v == 0 || v > self.n {
            return Err(self.c.err(
                field,
                format!("{v} is not a vehicle (the scenario has vehicles 1..={})", self.n),
            ));
        }
        Ok(v - 1)
    }

    fn one_vehicle(&self, at: &str, e: &RawEvent) -> Result<usize> {
        match e.vehicle {
            Some(v) => self.slot(&format!("{at}.vehicle"), v),
            None => Err(self.c.err(
                format!("{at}.vehicle"),
                format!("a `{}` event needs `vehicle`", e.kind),
            )),
        }
    }

    /// `vehicle` or `vehicles` (0-based), or every vehicle when neither is given.
    fn some_vehicles(&self, at: &str, e: &RawEvent) -> Result<Vec<usize>> {
        match (e.vehicle, &e.vehicles) {
            (Some(_), Some(_)) => Err(self
                .c
                .err(format!("{at}.vehicles"), "give `vehicle` or `vehicles`, not both")),
            (Some(v), None) => Ok(vec![self.slot(&format!("{at}.vehicle"), v)?]),
            (None, Some(vs)) => vs
                .iter()
                .enumerate()
                .map(|(k, &v)| self.slot(&format!("{at}.vehicles[{}]", k + 1), v))
                .collect(),
            (None, None) => Ok((0..self.n).collect()),
        }
    }
}

/// Builds the events (compiling plant events into `plant` and plan events into `plan`)
/// and the expectations.
pub(super) fn build(
    c: &Checker<'_>,
    raw_events: &[RawEvent],
    raw_expects: &[RawExpect],
    s: &mut Scenario,
) -> Result<Mission> {
    let b = EventBuilder {
        c,
        n: s.vehicles.len(),
        base_gains: s.controller.common.gains,
    };
    let mut events: Vec<Event> = Vec::with_capacity(raw_events.len());
    let mut legs: Vec<(f64, usize, Leg)> = Vec::new();
    let mut changes: Vec<(f64, usize, ShapeChange, Option<Vec<usize>>)> = Vec::new();
    let mut joined: Vec<usize> = Vec::new();
    for (k, e) in raw_events.iter().enumerate() {
        let at = format!("event[{}]", k + 1);
        let Some(&(kind, allowed)) = KINDS.iter().find(|(name, _)| *name == e.kind) else {
            let known: Vec<&str> = KINDS.iter().map(|(n, _)| *n).collect();
            return Err(c.err(
                format!("{at}.kind"),
                format!("unknown event kind `{}` (known: {})", e.kind, known.join(", ")),
            ));
        };
        if let Some(stray) = present(e).into_iter().find(|f| !allowed.contains(f)) {
            return Err(c.err(format!("{at}.{stray}"), format!("not used by a `{kind}` event")));
        }
        let name = match &e.id {
            Some(id) if id.trim().is_empty() => return Err(c.err(format!("{at}.id"), "must not be empty")),
            Some(id) if events.iter().any(|o| &o.name == id) => {
                return Err(c.err(
                    format!("{at}.id"),
                    format!("`{id}` is already another event's id"),
                ))
            }
            Some(id) => id.clone(),
            None => at.clone(),
        };
        let at_s = start_time(c, &at, e, &events)?;
        let end_s = match e.duration_s {
            Some(d) => Some(at_s + c.positive(&format!("{at}.duration_s"), d)?),
            None => None,
        };
        let action = match kind {
            "actuator_fault" | "disturbance" | "gust" => {
                let vehicles = b.some_vehicles(&at, e)?;
                compile_profile(c, &at, kind, e, &vehicles, at_s, end_s, &mut s.plant, b.n)?;
                Action::Compiled
            }
            "link_cut" => Action::LinkCut {
                vehicle: b.one_vehicle(&at, e)?,
            },
            "link_impair" => {
                let vehicle = b.one_vehicle(&at, e)?;
                let impairment = Impairment {
                    loss: e.loss.unwrap_or(0.0),
                    latency_ms: e.latency_ms.unwrap_or(0.0),
                    jitter_ms: e.jitter_ms.unwrap_or(0.0),
                    ..Impairment::default()
                };
                impairment.validate().map_err(|r| c.err(&at, r))?;
                if s.vehicles[vehicle].sitl_link.as_ref().is_some_and(|l| {
                    matches!(
                        l,
                        skein_protocol::connection::Connection::TcpIn(_)
                            | skein_protocol::connection::Connection::TcpOut(_)
                    )
                }) {
                    return Err(c.err(
                        format!("{at}.vehicle"),
                        "impairments act on datagrams and apply to udpin:/udpout: links only",
                    ));
                }
                Action::LinkImpair { vehicle, impairment }
            }
            "vehicle_loss" => Action::VehicleLoss {
                vehicle: b.one_vehicle(&at, e)?,
            },
            "reboot" => {
                let gap_s = e.duration_s.unwrap_or(DEFAULT_BOOT_S);
                if !(gap_s > 0.0 && gap_s <= MAX_BOOT_S) {
                    return Err(c.err(
                        format!("{at}.duration_s"),
                        format!("a reboot's boot time must be in (0, {MAX_BOOT_S}] s, not {gap_s}"),
                    ));
                }
                Action::Reboot {
                    vehicle: b.one_vehicle(&at, e)?,
                    gap_s,
                }
            }
            "pilot_mode" => {
                let vehicle = b.one_vehicle(&at, e)?;
                let text = e
                    .mode
                    .as_deref()
                    .ok_or_else(|| c.err(format!("{at}.mode"), "a `pilot_mode` event needs `mode`"))?;
                let mode = parse_mode(text).ok_or_else(|| {
                    c.err(
                        format!("{at}.mode"),
                        format!("unknown mode `{text}` ({MODE_NAMES})"),
                    )
                })?;
                Action::PilotMode { vehicle, mode }
            }
            "trajectory" => {
                let spec = e.trajectory.as_ref().ok_or_else(|| {
                    c.err(
                        format!("{at}.trajectory"),
                        "a `trajectory` event needs `trajectory`",
                    )
                })?;
                let t = spec.build().map_err(|err| {
                    let sub = if err.field.is_empty() {
                        String::new()
                    } else {
                        format!(".{}", err.field)
                    };
                    c.err(format!("{at}.trajectory{sub}"), err.reason)
                })?;
                legs.push((
                    at_s,
                    k,
                    Leg {
                        start_s: at_s,
                        trajectory: t,
                    },
                ));
                Action::Compiled
            }
            "formation" => {
                let list = |name: &str, vs: &Option<Vec<usize>>| -> Result<Vec<usize>> {
                    vs.iter()
                        .flatten()
                        .enumerate()
                        .map(|(j, &v)| b.slot(&format!("{at}.{name}[{}]", j + 1), v))
                        .collect()
                };
                let leave = list("leave", &e.leave)?;
                let join = list("join", &e.join)?;
                if !leave.is_empty() && !join.is_empty() {
                    return Err(c.err(
                        format!("{at}.join"),
                        "give `leave` or `join` in one event, not both",
                    ));
                }
                for (j, v) in join.iter().enumerate() {
                    if joined.contains(v) {
                        return Err(c.err(
                            format!("{at}.join[{}]", j + 1),
                            format!("vehicle {} already joins in an earlier event", v + 1),
                        ));
                    }
                    joined.push(*v);
                }
                if let Some(change) = shape_change(c, &at, e, b.n, at_s)? {
                    changes.push((at_s, k, change, e.assign.clone()));
                } else if leave.is_empty() && join.is_empty() {
                    return Err(c.err(
                        &at,
                        "a `formation` event needs `offsets_m`, `assign`, `leave` or `join`",
                    ));
                }
                if !leave.is_empty() {
                    Action::Leave { vehicles: leave }
                } else if !join.is_empty() {
                    Action::Join { vehicles: join }
                } else {
                    Action::Compiled
                }
            }
            "gains" => {
                let vehicles = b.some_vehicles(&at, e)?;
                let mut g = b.base_gains;
                let set = |field: &str, v: Option<f64>, slot: &mut f64, allow_zero: bool| -> Result<()> {
                    if let Some(x) = v {
                        let f = format!("{at}.{field}");
                        *slot = if allow_zero {
                            c.non_negative(&f, x)?
                        } else {
                            c.positive(&f, x)?
                        };
                    }
                    Ok(())
                };
                set("k1", e.k1, &mut g.k1, false)?;
                set("k2", e.k2, &mut g.k2, false)?;
                set("k3", e.k3, &mut g.k3, false)?;
                set("lambda", e.lambda, &mut g.lambda, true)?;
                if [e.k1, e.k2, e.k3, e.lambda].iter().all(Option::is_none) {
                    return Err(c.err(&at, "a `gains` event needs at least one of k1, k2, k3, lambda"));
                }
                Action::Gains { vehicles, gains: g }
            }
            _ => unreachable!("every kind in KINDS is handled"),
        };
        events.push(Event {
            name,
            kind,
            at_s,
            end_s,
            action,
        });
    }
    s.plan = build_plan(c, s, legs, changes)?;
    let expects = raw_expects
        .iter()
        .enumerate()
        .map(|(k, e)| build_expect(c, &format!("expect[{}]", k + 1), e, &events, s.vehicles.len()))
        .collect::<Result<Vec<_>>>()?;
    Ok(Mission { events, expects })
}

/// The event's start: `at_s`, or `delay_s` after the start or end of an earlier event.
fn start_time(c: &Checker<'_>, at: &str, e: &RawEvent, earlier: &[Event]) -> Result<f64> {
    match (e.at_s, &e.after) {
        (Some(_), Some(_)) => Err(c.err(format!("{at}.after"), "give `at_s` or `after`, not both")),
        (None, None) => Err(c.err(
            format!("{at}.at_s"),
            "give `at_s` or `after` (an earlier event's id)",
        )),
        (Some(t), None) => {
            if e.from.is_some() || e.delay_s.is_some() {
                return Err(c.err(format!("{at}.from"), "`from` and `delay_s` go with `after`"));
            }
            c.non_negative(&format!("{at}.at_s"), t)
        }
        (None, Some(id)) => {
            let other = earlier.iter().find(|o| &o.name == id).ok_or_else(|| {
                c.err(
                    format!("{at}.after"),
                    format!("`{id}` is not an earlier event's id"),
                )
            })?;
            let base = match e.from.as_deref() {
                None | Some("start") => other.at_s,
                Some("end") => other.end_s.ok_or_else(|| {
                    c.err(
                        format!("{at}.from"),
                        format!("`{id}` has no duration_s, so no end"),
                    )
                })?,
                Some(x) => {
                    return Err(c.err(
                        format!("{at}.from"),
                        format!("`{x}`: expected \"start\" or \"end\""),
                    ))
                }
            };
            Ok(base + c.finite(&format!("{at}.delay_s"), e.delay_s.unwrap_or(0.0))?)
        }
    }
}

/// Folds a plant event into the plant's profile: in its window and for its vehicles the
/// event's expressions, elsewhere what was there before. The SITL and the headless
/// simulator then evaluate the very same expressions.
#[allow(clippy::too_many_arguments)]
fn compile_profile(
    c: &Checker<'_>,
    at: &str,
    kind: &str,
    e: &RawEvent,
    vehicles: &[usize],
    at_s: f64,
    end_s: Option<f64>,
    plant: &mut PlantConfig,
    plant_n: usize,
) -> Result<()> {
    let (field, raw, table, target): (&str, Option<&RawProfile>, _, &mut VectorProfile) = match kind {
        "actuator_fault" => (
            "effectiveness",
            e.effectiveness.as_ref(),
            presets::EFFECTIVENESS,
            &mut plant.effectiveness,
        ),
        "disturbance" => (
            "disturbance",
            e.disturbance.as_ref(),
            presets::DISTURBANCE,
            &mut plant.disturbance_n,
        ),
        _ => ("gust", e.gust.as_ref(), presets::GUST, &mut plant.gust_neu_mps),
    };
    let field = format!("{at}.{field}");
    if raw.is_none() {
        return Err(c.err(
            &field,
            format!(
                "a `{kind}` event needs `{}`",
                field.rsplit('.').next().unwrap_or("")
            ),
        ));
    }
    let new = c.profile(&field, raw, table)?;
    let mut cond = format!("(t >= {at_s:?})");
    if let Some(end) = end_s {
        cond += &format!(" && (t < {end:?})");
    }
    let everyone = vehicles.len() == plant_n && vehicles.iter().enumerate().all(|(k, &v)| k == v);
    if !everyone {
        let who: Vec<String> = vehicles.iter().map(|v| format!("i == {}", v + 1)).collect();
        cond += &format!(" && ({})", who.join(" || "));
    }
    let old = target.texts();
    let texts: [String; 3] =
        std::array::from_fn(|j| format!("if({cond}, ({}), ({}))", new.texts()[j], old[j]));
    *target =
        VectorProfile::parse(&texts).map_err(|(j, err)| c.err(format!("{field}[{j}]"), err.to_string()))?;
    if kind == "actuator_fault" {
        // Eq. (25): 0 < δ ≤ 1, checked where the event applies.
        for &v in vehicles {
            let bound = target.bind_vehicle(v + 1);
            let stop = end_s.unwrap_or(at_s + 60.0);
            for step in 0..=100 {
                let t = at_s + (stop - at_s) * step as f64 / 100.0;
                let g = bound.eval(t);
                if let Some(j) = (0..3).find(|&j| !(g[j] > 0.0 && g[j] <= 1.0)) {
                    return Err(c.err(
                        format!("{field}[{j}]"),
                        format!(
                            "δ = {} for vehicle {} at t = {t:.2} s; Eq. (25) needs 0 < δ ≤ 1",
                            g[j],
                            v + 1
                        ),
                    ));
                }
            }
        }
    }
    Ok(())
}

/// A `formation` event's new shape, if it has one: `offsets_m` (per slot) permuted by
/// `assign`, reached over `transition_s`. Slot assignment is resolved against the shape in
/// force when the change starts in [`build_plan`].
fn shape_change(c: &Checker<'_>, at: &str, e: &RawEvent, n: usize, at_s: f64) -> Result<Option<ShapeChange>> {
    if e.offsets_m.is_none() && e.assign.is_none() {
        return Ok(None);
    }
    let offsets_m = match &e.offsets_m {
        Some(o) if o.len() != n => {
            return Err(c.err(
                format!("{at}.offsets_m"),
                format!("has {} offsets but there are {n} vehicles", o.len()),
            ))
        }
        Some(o) => o
            .iter()
            .enumerate()
            .map(|(k, v)| c.vec3(&format!("{at}.offsets_m[{}]", k + 1), *v))
            .collect::<Result<Vec<_>>>()?,
        None => Vec::new(),
    };
    if let Some(a) = &e.assign {
        let mut seen = vec![false; n];
        if a.len() != n {
            return Err(c.err(
                format!("{at}.assign"),
                format!("has {} entries but there are {n} vehicles", a.len()),
            ));
        }
        for (k, &slot) in a.iter().enumerate() {
            if slot == 0 || slot > n || std::mem::replace(&mut seen[slot - 1], true) {
                return Err(c.err(
                    format!("{at}.assign[{}]", k + 1),
                    format!("{slot}: assign must be a permutation of 1..={n}"),
                ));
            }
        }
    }
    let duration_s = c.positive(&format!("{at}.transition_s"), e.transition_s.unwrap_or(10.0))?;
    Ok(Some(ShapeChange {
        start_s: at_s,
        duration_s,
        offsets_m,
    }))
}

type RawChange = (f64, usize, ShapeChange, Option<Vec<usize>>);

fn build_plan(
    c: &Checker<'_>,
    s: &Scenario,
    mut legs: Vec<(f64, usize, Leg)>,
    mut changes: Vec<RawChange>,
) -> Result<Plan> {
    let mut plan = Plan::fixed(s.trajectory.clone(), s.offsets_m.clone());
    legs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    for (_, _, leg) in legs {
        plan.push_leg(leg);
    }
    changes.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut shape: Vec<Vec3> = s.offsets_m.clone();
    let mut busy_until = f64::NEG_INFINITY;
    for (at_s, k, mut change, assign) in changes {
        if at_s < busy_until - 1e-9 {
            return Err(c.err(
                format!("event[{}].at_s", k + 1),
                format!(
                    "this shape change starts at {at_s} s, before the previous one ends at {busy_until} s"
                ),
            ));
        }
        let target = if change.offsets_m.is_empty() {
            shape.clone()
        } else {
            change.offsets_m.clone()
        };
        change.offsets_m = match assign {
            Some(a) => a.iter().map(|&slot| target[slot - 1]).collect(),
            None => target,
        };
        busy_until = at_s + change.duration_s;
        shape = change.offsets_m.clone();
        plan.push_change(change);
    }
    Ok(plan)
}

fn build_expect(c: &Checker<'_>, at: &str, e: &RawExpect, events: &[Event], n: usize) -> Result<Expect> {
    let which = [
        e.metric.is_some(),
        e.mode.is_some(),
        e.setpoints.is_some(),
        e.feasible.is_some(),
    ];
    if which.iter().filter(|x| **x).count() != 1 {
        return Err(c.err(
            at,
            "give exactly one of `metric`, `mode`, `setpoints` or `feasible`",
        ));
    }
    let slot = |v: usize| -> Result<usize> {
        if v == 0 || v > n {
            return Err(c.err(
                format!("{at}.vehicle"),
                format!("{v} is not a vehicle (the scenario has vehicles 1..={n})"),
            ));
        }
        Ok(v - 1)
    };
    let stray = |fields: &[(&str, bool)]| -> Result<()> {
        match fields.iter().find(|(_, set)| *set) {
            Some((f, _)) => Err(c.err(format!("{at}.{f}"), "not used by this kind of expectation")),
            None => Ok(()),
        }
    };
    if let Some(name) = &e.metric {
        stray(&[
            ("of", e.of.is_some()),
            ("from", e.from.is_some()),
            ("within_s", e.within_s.is_some()),
            ("never", e.never),
        ])?;
        let vehicle = e.vehicle.map(slot).transpose()?;
        let metric = match MetricKind::parse(name, vehicle) {
            None => {
                return Err(c.err(
                    format!("{at}.metric"),
                    format!("unknown metric `{name}` (known: {METRIC_NAMES})"),
                ))
            }
            Some(Err(why)) => return Err(c.err(format!("{at}.vehicle"), why)),
            Some(Ok(m)) => m,
        };
        if vehicle.is_some() && !matches!(metric, MetricKind::VehicleError(_)) {
            return Err(c.err(format!("{at}.vehicle"), format!("`{name}` is a fleet metric")));
        }
        let bound = match (e.below, e.above) {
            (Some(x), None) => Bound::Below(c.finite(&format!("{at}.below"), x)?),
            (None, Some(x)) => Bound::Above(c.finite(&format!("{at}.above"), x)?),
            _ => return Err(c.err(format!("{at}.below"), "give exactly one of `below` or `above`")),
        };
        let window = match (e.after_s, e.during_s) {
            (None, None) => Window::Whole,
            (Some(a), None) => Window::After(c.non_negative(&format!("{at}.after_s"), a)?),
            (None, Some([a, b])) => {
                let a = c.non_negative(&format!("{at}.during_s[0]"), a)?;
                let b = c.finite(&format!("{at}.during_s[1]"), b)?;
                if b < a {
                    return Err(c.err(format!("{at}.during_s"), format!("[{a}, {b}] is empty")));
                }
                Window::During(a, b)
            }
            (Some(_), Some(_)) => {
                return Err(c.err(format!("{at}.during_s"), "give `after_s` or `during_s`, not both"))
            }
        };
        return Ok(Expect::Metric {
            metric,
            bound,
            window,
        });
    }
    if let Some(text) = &e.mode {
        stray(&[
            ("below", e.below.is_some()),
            ("above", e.above.is_some()),
            ("after_s", e.after_s.is_some()),
            ("during_s", e.during_s.is_some()),
        ])?;
        let mode = if text == "lost" {
            None
        } else {
            Some(parse_mode(text).ok_or_else(|| {
                c.err(
                    format!("{at}.mode"),
                    format!("unknown mode `{text}` ({MODE_NAMES}, lost)"),
                )
            })?)
        };
        let vehicle = slot(
            e.vehicle
                .ok_or_else(|| c.err(format!("{at}.vehicle"), "a mode expectation needs `vehicle`"))?,
        )?;
        let id =
            e.of.as_deref()
                .ok_or_else(|| c.err(format!("{at}.of"), "a mode expectation needs `of` (an event id)"))?;
        let event = events
            .iter()
            .position(|o| o.name == id)
            .ok_or_else(|| c.err(format!("{at}.of"), format!("`{id}` is not an event's id")))?;
        let from_end = match e.from.as_deref() {
            None | Some("start") => false,
            Some("end") if events[event].end_s.is_some() => true,
            Some("end") => {
                return Err(c.err(
                    format!("{at}.from"),
                    format!("`{id}` has no duration_s, so no end"),
                ))
            }
            Some(x) => {
                return Err(c.err(
                    format!("{at}.from"),
                    format!("`{x}`: expected \"start\" or \"end\""),
                ))
            }
        };
        let within_s = e
            .within_s
            .map(|w| c.positive(&format!("{at}.within_s"), w))
            .transpose()?;
        if within_s.is_none() && !e.never {
            return Err(c.err(format!("{at}.within_s"), "give `within_s`, or `never = true`"));
        }
        return Ok(Expect::Mode {
            vehicle,
            mode,
            event,
            from_end,
            within_s,
            never: e.never,
        });
    }
    stray(&[
        ("below", e.below.is_some()),
        ("above", e.above.is_some()),
        ("after_s", e.after_s.is_some()),
        ("during_s", e.during_s.is_some()),
        ("vehicle", e.vehicle.is_some()),
        ("of", e.of.is_some()),
        ("from", e.from.is_some()),
        ("within_s", e.within_s.is_some()),
        ("never", e.never),
    ])?;
    if let Some(v) = &e.setpoints {
        if v != "valid" {
            return Err(c.err(
                format!("{at}.setpoints"),
                format!("`{v}`: the only check is \"valid\""),
            ));
        }
        return Ok(Expect::SetpointsValid);
    }
    Ok(Expect::Feasible(e.feasible.expect("one of four was given")))
}
