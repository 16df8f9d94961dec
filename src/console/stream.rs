//! The stream's wire form: one compact JSON message per view, per client, so that a
//! client of a 250-vehicle fleet needs well under 300 KB/s at 10 updates a second.
//!
//! What changes every view (a vehicle's position, slot, errors, setpoint) goes as one
//! array of rounded numbers per vehicle, in slot order and in the order of [`FAST`].
//! Everything else (a vehicle's phase, mode, flags, command; the graph; the alerts; the
//! mission's timeline and verdicts) goes only when it differs from what this client was
//! last sent. The page rebuilds the [`FleetView`] from them (`apply` in `page.html`); an
//! edge's age is the older of its two vehicles' sample ages, as in the core.
//!
//! ```json
//! {"t": bridge_s, "m": mission_s, "f": [[...], ...], "mu": [μ1, μ2, formation error],
//!  "s": [changed vehicles], "e": [[a, b], ...], "a": [alerts], "x": mission, "r": replay,
//!  "q": [[telemetry Hz, loss %], ...], "c": [centre ahead, NED],
//!  "n": [[slot, nearest m], ...], ...}
//! ```
//! `n` lists the vehicles whose safety filter acts (`[safety]`), in every message while
//! any does.
//! `s`, `e`, `a`, `x` and `q` are present only when they changed; `r` in every message of
//! a replay, `c` in every one with a mission. The per-vehicle counters
//! (`samples`, `setpoints_sent`) are in `GET /api/v1/state` only.

use std::fmt::Write;

use serde::Serialize;

use crate::bridge::view::{Alert, CommandView, FleetView, MissionView, VehicleView};

/// The fast columns, in order, with the decimals each is rounded to.
pub const FAST: [(&str, usize); 12] = [
    ("sample_age_s", 2),
    ("rtt_ms", 1),
    ("pos_ned_m", 1),
    ("slot_ned_m", 1),
    ("heading_deg", 0),
    ("e1_m", 2),
    ("e2_mps", 2),
    ("thrust", 3),
    ("bank_deg", 1),
    ("mass_estimate_kg", 1),
    ("saturated", 0),
    ("airspeed_mps", 1),
];

/// What changes rarely about a vehicle.
#[derive(Serialize, PartialEq)]
struct Slow<'a> {
    slot: usize,
    sysid: u8,
    flavour: &'a str,
    phase: &'a str,
    mode: &'a Option<String>,
    armed: bool,
    commanded: bool,
    under_control: bool,
    link_lost: bool,
    own_stale: bool,
    tripped: &'a Option<String>,
    command: &'a Option<CommandView>,
    status_text: &'a Option<String>,
}

impl<'a> Slow<'a> {
    fn of(v: &'a VehicleView) -> Self {
        Self {
            slot: v.slot,
            sysid: v.sysid,
            flavour: &v.flavour,
            phase: &v.phase,
            mode: &v.mode,
            armed: v.armed,
            commanded: v.commanded,
            under_control: v.under_control,
            link_lost: v.link_lost,
            own_stale: v.own_stale,
            tripped: &v.tripped,
            command: &v.command,
            status_text: &v.status_text,
        }
    }
}

/// One client's encoder: it remembers what it sent.
#[derive(Default)]
pub struct Encoder {
    /// Each vehicle's slow part as last sent (compared as values, serialised only when
    /// it changed: the steady state formats no JSON for it).
    slow: Vec<Option<VehicleView>>,
    edges: Option<Vec<[usize; 2]>>,
    alerts: String,
    mission: String,
    /// The link rates as last sent (they change once a second).
    quality: String,
}

/// `x` with `decimals` digits after the point, or `null`. Written as a scaled integer
/// (integer formatting is several times cheaper than `{:.N}`, and this runs for every
/// number of every message); beyond ±9·10¹⁵ after scaling it falls back to `{:.N}`.
fn number(out: &mut String, x: Option<f64>, decimals: usize) {
    const SCALE: [f64; 4] = [1.0, 10.0, 100.0, 1000.0];
    const INT_SCALE: [i64; 4] = [1, 10, 100, 1000];
    match x {
        Some(x) if x.is_finite() => {
            let d = decimals.min(3);
            let scaled = (x * SCALE[d]).round();
            if scaled.abs() > 9e15 {
                let _ = write!(out, "{x:.d$}");
                return;
            }
            let v = scaled as i64;
            if v < 0 {
                out.push('-');
            }
            let (whole, frac) = (
                v.unsigned_abs() / INT_SCALE[d] as u64,
                v.unsigned_abs() % INT_SCALE[d] as u64,
            );
            let _ = write!(out, "{whole}");
            if d > 0 {
                let _ = write!(out, ".{frac:0d$}");
            }
        }
        _ => out.push_str("null"),
    }
}

fn triple(out: &mut String, x: Option<[f64; 3]>, decimals: usize) {
    match x {
        Some(p) => {
            out.push('[');
            for (i, c) in p.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                number(out, Some(*c), decimals);
            }
            out.push(']');
        }
        None => out.push_str("null"),
    }
}

/// One fast column's value.
enum Cell {
    Number(Option<f64>),
    Point(Option<[f64; 3]>),
}

fn fast_row(out: &mut String, v: &VehicleView) {
    use Cell::{Number, Point};
    // In the order of FAST, whose decimals they take.
    let cells = [
        Number(v.sample_age_s),
        Number(v.rtt_ms),
        Point(v.pos_ned_m),
        Point(v.slot_ned_m),
        Number(v.heading_deg),
        Number(v.e1_m),
        Number(v.e2_mps),
        Number(v.thrust),
        Number(v.bank_deg),
        Number(v.mass_estimate_kg),
        Number(Some(if v.saturated { 1.0 } else { 0.0 })),
        Number(v.airspeed_mps),
    ];
    out.push('[');
    for (i, (cell, (_, decimals))) in cells.iter().zip(FAST).enumerate() {
        if i > 0 {
            out.push(',');
        }
        match cell {
            Number(x) => number(out, *x, decimals),
            Point(p) => triple(out, *p, decimals),
        }
    }
    out.push(']');
}

/// `value` as JSON if it differs from `last` (which is then updated).
fn changed<T: Serialize + ?Sized>(last: &mut String, value: &T) -> Option<String> {
    let now = serde_json::to_string(value).ok()?;
    if *last == now {
        return None;
    }
    *last = now.clone();
    Some(now)
}

impl Encoder {
    /// The message for `view`: everything the first time, then what changed.
    pub fn encode(&mut self, view: &FleetView) -> String {
        let mut out = String::with_capacity(96 * view.vehicles.len() + 256);
        out.push_str("{\"t\":");
        number(&mut out, Some(view.bridge_s), 3);
        out.push_str(",\"m\":");
        number(&mut out, view.mission_s, 3);
        out.push_str(",\"f\":[");
        for (i, v) in view.vehicles.iter().enumerate() {
            if i > 0 {
                out.push(',');
            }
            fast_row(&mut out, v);
        }
        out.push(']');
        if let Some(m) = &view.metrics {
            out.push_str(",\"mu\":[");
            number(&mut out, m.mu1_m, 3);
            out.push(',');
            number(&mut out, m.mu2_m, 3);
            out.push(',');
            number(&mut out, m.formation_error_m, 3);
            out.push(']');
        }
        // The vehicles whose safety filter acts, with their nearest neighbour's distance:
        // sparse, and absent when none does.
        let mut first = true;
        for v in view.vehicles.iter().filter(|v| v.avoiding) {
            out.push_str(if first { ",\"n\":[[" } else { ",[" });
            first = false;
            let _ = write!(out, "{},", v.slot);
            number(&mut out, v.nearest_m, 1);
            out.push(']');
        }
        if !first {
            out.push(']');
        }
        self.slow.resize(view.vehicles.len(), None);
        let mut slow = Vec::new();
        for (v, last) in view.vehicles.iter().zip(self.slow.iter_mut()) {
            let now = Slow::of(v);
            if last.as_ref().is_some_and(|l| Slow::of(l) == now) {
                continue;
            }
            if let Ok(json) = serde_json::to_string(&now) {
                slow.push(json);
            }
            *last = Some(v.clone());
        }
        if !slow.is_empty() {
            out.push_str(",\"s\":[");
            out.push_str(&slow.join(","));
            out.push(']');
        }
        let same_edges = self.edges.as_ref().is_some_and(|last| {
            last.len() == view.edges.len() && last.iter().zip(&view.edges).all(|(l, e)| *l == [e.a, e.b])
        });
        if !same_edges {
            let pairs: Vec<[usize; 2]> = view.edges.iter().map(|e| [e.a, e.b]).collect();
            if let Ok(json) = serde_json::to_string(&pairs) {
                out.push_str(",\"e\":");
                out.push_str(&json);
            }
            self.edges = Some(pairs);
        }
        if let Some(json) = changed::<[Alert]>(&mut self.alerts, &view.alerts) {
            out.push_str(",\"a\":");
            out.push_str(&json);
        }
        // The link's rate and loss, [[hz, loss %], ...], when they changed.
        let mut quality = String::with_capacity(12 * view.vehicles.len());
        for (i, v) in view.vehicles.iter().enumerate() {
            quality.push(if i > 0 { ',' } else { '[' });
            quality.push('[');
            number(&mut quality, v.telemetry_hz, 0);
            quality.push(',');
            number(&mut quality, v.loss.map(|l| l * 100.0), 1);
            quality.push(']');
        }
        quality.push_str(if view.vehicles.is_empty() { "[]" } else { "]" });
        if quality != self.quality {
            out.push_str(",\"q\":");
            out.push_str(&quality);
            self.quality = quality;
        }
        if !view.centre_ahead_ned_m.is_empty() {
            out.push_str(",\"c\":[");
            for (i, p) in view.centre_ahead_ned_m.iter().enumerate() {
                if i > 0 {
                    out.push(',');
                }
                triple(&mut out, Some(*p), 0);
            }
            out.push(']');
        }
        if let Some(r) = &view.replay {
            let _ = write!(
                out,
                ",\"r\":{}",
                serde_json::to_string(r).unwrap_or_else(|_| "null".into())
            );
        }
        if let Some(json) = changed::<Option<MissionView>>(&mut self.mission, &view.mission) {
            out.push_str(",\"x\":");
            out.push_str(&json);
        }
        out.push('}');
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::view::{EdgeView, FleetMetrics};
    use serde_json::Value;

    fn vehicle(slot: usize, x: f64) -> VehicleView {
        VehicleView {
            slot,
            sysid: slot as u8,
            flavour: "Px4".into(),
            phase: "Engaged".into(),
            mode: Some("External".into()),
            armed: true,
            commanded: true,
            under_control: true,
            sample_age_s: Some(0.013),
            rtt_ms: Some(2.345),
            pos_ned_m: Some([x, -234.567, -100.04]),
            slot_ned_m: Some([x + 1.0, -230.0, -100.0]),
            heading_deg: Some(87.6),
            e1_m: Some(4.1234),
            e2_mps: Some(0.5),
            saturated: slot == 2,
            avoiding: slot == 3,
            // The stream carries the distance of the vehicles that are avoiding only.
            nearest_m: (slot == 3).then_some(12.25 + x),
            thrust: Some(0.4567),
            bank_deg: Some(-12.34),
            mass_estimate_kg: Some(13.55),
            telemetry_hz: Some(49.6),
            loss: Some(0.0213),
            airspeed_mps: Some(17.26),
            status_text: Some("Takeoff complete".into()),
            samples: 100,
            setpoints_sent: 90,
            ..Default::default()
        }
    }

    fn fleet(n: usize, x: f64) -> FleetView {
        FleetView {
            bridge_s: 12.5,
            mission_s: Some(10.25),
            vehicles: (1..=n).map(|k| vehicle(k, x + k as f64)).collect(),
            edges: vec![EdgeView {
                a: 1,
                b: 2,
                age_s: Some(0.01),
            }],
            alerts: Vec::new(),
            metrics: Some(FleetMetrics {
                t_s: 10.2,
                mu1_m: Some(3.21),
                mu2_m: None,
                formation_error_m: Some(0.5),
            }),
            mission: None,
            replay: None,
            centre_ahead_ned_m: Vec::new(),
        }
    }

    /// The page's decoding, in Rust: what it rebuilds equals the view, rounded.
    fn apply(state: &mut Value, msg: &Value) {
        state["bridge_s"] = msg["t"].clone();
        state["mission_s"] = msg["m"].clone();
        let rows = msg["f"].as_array().unwrap();
        let vehicles = state["vehicles"].as_array_mut().unwrap();
        vehicles.resize(rows.len(), Value::Object(Default::default()));
        for s in msg["s"].as_array().into_iter().flatten() {
            let k = s["slot"].as_u64().unwrap() as usize - 1;
            for (key, value) in s.as_object().unwrap() {
                vehicles[k][key] = value.clone();
            }
        }
        if let Some(q) = msg["q"].as_array() {
            for (v, pair) in vehicles.iter_mut().zip(q) {
                v["telemetry_hz"] = pair[0].clone();
                v["loss"] = serde_json::json!(pair[1].as_f64().map(|p| p / 100.0));
            }
        }
        for (v, row) in vehicles.iter_mut().zip(rows) {
            for ((name, _), value) in FAST.iter().zip(row.as_array().unwrap()) {
                v[*name] = if *name == "saturated" {
                    Value::Bool(value.as_u64() == Some(1))
                } else {
                    value.clone()
                };
            }
            v["avoiding"] = Value::Bool(false);
            v["nearest_m"] = Value::Null;
        }
        for pair in msg["n"].as_array().into_iter().flatten() {
            let k = pair[0].as_u64().unwrap() as usize - 1;
            vehicles[k]["avoiding"] = Value::Bool(true);
            vehicles[k]["nearest_m"] = pair[1].clone();
        }
    }

    #[test]
    fn what_the_page_rebuilds_is_the_view_rounded() {
        let mut enc = Encoder::default();
        let mut state = serde_json::json!({ "vehicles": [] });
        let view = fleet(4, 1234.5678);
        let first: Value = serde_json::from_str(&enc.encode(&view)).unwrap();
        assert!(first.get("s").is_some() && first.get("e").is_some() && first.get("a").is_some());
        apply(&mut state, &first);
        let full = serde_json::to_value(&view).unwrap();
        for (rebuilt, original) in state["vehicles"]
            .as_array()
            .unwrap()
            .iter()
            .zip(full["vehicles"].as_array().unwrap())
        {
            for (key, value) in original.as_object().unwrap() {
                if key == "samples" || key == "setpoints_sent" {
                    continue;
                }
                let got = &rebuilt[key];
                match (value.as_f64(), got.as_f64()) {
                    (Some(a), Some(b)) => {
                        assert!((a - b).abs() <= 0.5 * a.abs().max(0.01), "{key}: {a} vs {b}")
                    }
                    _ if value.is_array() => {
                        for (a, b) in value.as_array().unwrap().iter().zip(got.as_array().unwrap()) {
                            assert!((a.as_f64().unwrap() - b.as_f64().unwrap()).abs() <= 0.05, "{key}");
                        }
                    }
                    _ => assert_eq!(got, value, "{key}"),
                }
            }
        }
        // Then only the fast part, unless something slow changed.
        let mut moved = fleet(4, 1240.0);
        let second: Value = serde_json::from_str(&enc.encode(&moved)).unwrap();
        assert!(second.get("s").is_none() && second.get("e").is_none() && second.get("x").is_none());
        moved.vehicles[2].phase = "Released".into();
        let third: Value = serde_json::from_str(&enc.encode(&moved)).unwrap();
        assert_eq!(third["s"].as_array().unwrap().len(), 1);
        apply(&mut state, &third);
        assert_eq!(state["vehicles"][2]["phase"], "Released");
        assert_eq!(state["vehicles"][2]["pos_ned_m"][0].as_f64(), Some(1243.0));
    }

    #[test]
    fn numbers_round_as_the_format_does() {
        for x in [
            0.0,
            -0.0,
            0.004,
            0.005,
            1.25,
            -1.25,
            2.675,
            -234.567,
            1e6 + 0.05,
            123456.789,
            -0.04,
            9.995,
        ] {
            for d in 0..=3 {
                let mut ours = String::new();
                number(&mut ours, Some(x), d);
                let theirs: f64 = format!("{x:.d$}").parse().unwrap();
                let got: f64 = ours.parse().unwrap();
                // Round-half-away (ours) and the format's exact decimal rounding differ only
                // at exact ties of the binary value: by one unit in the last place at most.
                assert!(
                    (got - theirs).abs() <= 10f64.powi(-(d as i32)) + 1e-12,
                    "{x} at {d}: {ours}"
                );
                assert!(!ours.contains('e'), "{ours}");
            }
        }
        let mut out = String::new();
        number(&mut out, Some(-0.04), 1);
        assert_eq!(out, "0.0", "no negative zero");
        out.clear();
        number(&mut out, Some(f64::NAN), 2);
        assert_eq!(out, "null");
        out.clear();
        number(&mut out, Some(-12.3456), 2);
        assert_eq!(out, "-12.35");
    }

    #[test]
    fn a_250_vehicle_update_is_small() {
        let mut enc = Encoder::default();
        enc.encode(&fleet(250, -1234.5678));
        let steady = enc.encode(&fleet(250, -1236.5678)).len();
        // 300 KB/s at 10 updates a second is 30 000 bytes an update.
        assert!(steady < 25_000, "{steady} bytes");
        assert!(!serde_json::from_str::<Value>(&enc.encode(&fleet(250, 0.0))).unwrap()["f"].is_null());
    }
}
