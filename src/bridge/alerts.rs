//! The operator's alerts: what needs attention, told once when it starts, with its time
//! and vehicle, until it ends or is dismissed. Pure: fed the core's events and the fleet's
//! snapshots, with bridge time.

use std::collections::VecDeque;
use std::time::Duration;

use super::view::{Alert, FleetView};
use crate::link::Event;

/// Saturation lasting longer than this is an alert, s (bridge time).
pub const SATURATED_FOR_S: f64 = 2.0;
/// Neighbour data older than this on a graph edge between two engaged vehicles is stale, s.
pub const NEIGHBOUR_STALE_S: f64 = 0.5;
/// Alerts kept (the oldest dismissed or ended ones go first).
const KEPT: usize = 256;

#[derive(Debug, Default)]
pub struct AlertBoard {
    alerts: VecDeque<Alert>,
    next_id: u64,
    /// Per slot, since when its force has been saturated (bridge s).
    saturated_since: Vec<Option<f64>>,
    /// Edges (a, b) whose stale alert is up.
    stale_edges: Vec<(usize, usize)>,
    /// Per slot, whether its setpoints had stopped (stale or lost) when last heard of.
    setpoints_stopped: Vec<bool>,
    /// The newest alert id [`AlertBoard::take_new`] has handed out.
    logged: u64,
}

impl AlertBoard {
    /// A board that starts with the feasibility findings of the scenario.
    pub fn new(vehicles: usize, infeasible: &[String]) -> Self {
        let mut b = Self {
            saturated_since: vec![None; vehicles],
            setpoints_stopped: vec![false; vehicles],
            ..Self::default()
        };
        for finding in infeasible {
            b.raise(0.0, None, "infeasible", finding.clone());
        }
        b
    }

    fn raise(&mut self, t_s: f64, slot: Option<usize>, kind: &'static str, text: String) {
        self.next_id += 1;
        if self.alerts.len() >= KEPT {
            let old = self
                .alerts
                .iter()
                .position(|a| a.dismissed || !a.active)
                .unwrap_or(0);
            self.alerts.remove(old);
        }
        self.alerts.push_back(Alert {
            id: self.next_id,
            t_s,
            slot,
            kind,
            text,
            active: true,
            dismissed: false,
        });
    }

    fn end(&mut self, slot: Option<usize>, kind: &str) {
        for a in self
            .alerts
            .iter_mut()
            .filter(|a| a.slot == slot && a.kind == kind)
        {
            a.active = false;
        }
    }

    /// One of the core's events for slot `k` (0-based) at bridge time `now`.
    pub fn on_event(&mut self, now: Duration, k: usize, e: &Event) {
        let t = now.as_secs_f64();
        let slot = Some(k + 1);
        let stopped = self.setpoints_stopped.get(k).copied().unwrap_or(false);
        match e {
            Event::LinkLost => {
                self.set_stopped(k, true);
                self.raise(t, slot, "link_lost", "nothing heard from its autopilot".into());
            }
            Event::LinkRestored => self.end(slot, "link_lost"),
            Event::OwnTelemetryStale => self.set_stopped(k, true),
            Event::OwnTelemetryFresh => self.set_stopped(k, false),
            Event::Released { mode, will_reengage } => {
                let to = mode.map_or("an unknown mode".to_string(), |m| format!("{m:?}"));
                let back = if *will_reengage {
                    "; Skein will take it back"
                } else {
                    ""
                };
                if stopped {
                    self.raise(
                        t,
                        slot,
                        "offboard_lost",
                        format!(
                            "its setpoints had stopped and its autopilot went to {to} (offboard lost){back}"
                        ),
                    );
                } else {
                    self.raise(
                        t,
                        slot,
                        "pilot_override",
                        format!("left external control for {to} while setpoints flowed: its pilot, another ground station or its own failsafe{back}"),
                    );
                }
            }
            Event::Engaged { .. } => {
                self.end(slot, "offboard_lost");
                self.end(slot, "pilot_override");
                self.end(slot, "rebooted");
            }
            Event::GuardTripped { breach } => self.raise(
                t,
                slot,
                "failsafe",
                format!("the envelope guard released it: {breach}"),
            ),
            Event::EngageFailed => {
                self.raise(t, slot, "engage_failed", "it never took external control".into())
            }
            Event::Rebooted { .. } => {
                self.raise(t, slot, "rebooted", "its autopilot rebooted in flight".into())
            }
            _ => {}
        }
    }

    fn set_stopped(&mut self, k: usize, stopped: bool) {
        if let Some(s) = self.setpoints_stopped.get_mut(k) {
            *s = stopped;
        }
    }

    /// A snapshot of the fleet: saturation that lasts, and stale neighbour data.
    pub fn on_view(&mut self, view: &FleetView) {
        let t = view.bridge_s;
        for v in &view.vehicles {
            let k = v.slot - 1;
            let Some(since) = self.saturated_since.get_mut(k) else {
                continue;
            };
            let engaged = v.phase == "Engaged";
            match (*since, v.saturated && engaged) {
                (None, true) => *since = Some(t),
                (Some(_), false) => {
                    *since = None;
                    self.end(Some(v.slot), "saturated");
                }
                (Some(s), true) if t - s > SATURATED_FOR_S => {
                    let up = self
                        .alerts
                        .iter()
                        .any(|a| a.slot == Some(v.slot) && a.kind == "saturated" && a.active);
                    if !up {
                        self.raise(
                            s,
                            Some(v.slot),
                            "saturated",
                            format!("its force has been saturated for over {SATURATED_FOR_S} s"),
                        );
                    }
                }
                _ => {}
            }
        }
        let engaged = |slot: usize| view.vehicles.get(slot - 1).is_some_and(|v| v.phase == "Engaged");
        for e in &view.edges {
            let stale = engaged(e.a) && engaged(e.b) && e.age_s.is_none_or(|a| a > NEIGHBOUR_STALE_S);
            let up = self.stale_edges.contains(&(e.a, e.b));
            if stale && !up {
                self.stale_edges.push((e.a, e.b));
                self.raise(
                    t,
                    Some(e.a),
                    "neighbour_stale",
                    format!("its neighbour {}'s data is over {NEIGHBOUR_STALE_S} s old", e.b),
                );
            } else if !stale && up {
                self.stale_edges.retain(|x| *x != (e.a, e.b));
                self.end(Some(e.a), "neighbour_stale");
            }
        }
    }

    /// Dismisses alert `id`; false if there is none.
    pub fn dismiss(&mut self, id: u64) -> bool {
        match self.alerts.iter_mut().find(|a| a.id == id) {
            Some(a) => {
                a.dismissed = true;
                true
            }
            None => false,
        }
    }

    /// The alerts raised since the last call, for the event log.
    pub fn take_new(&mut self) -> Vec<Alert> {
        // Called at every wake-up of the service: nothing new costs nothing.
        if self.logged == self.next_id {
            return Vec::new();
        }
        let new: Vec<Alert> = self
            .alerts
            .iter()
            .filter(|a| a.id > self.logged)
            .cloned()
            .collect();
        self.logged = self.next_id;
        new
    }

    /// The alerts not dismissed, oldest first.
    pub fn shown(&self) -> Vec<Alert> {
        self.alerts.iter().filter(|a| !a.dismissed).cloned().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::view::{EdgeView, VehicleView};
    use skein_protocol::mode::Mode;

    fn view(t: f64, saturated: bool, age_s: f64) -> FleetView {
        let v = |slot| VehicleView {
            slot,
            phase: "Engaged".into(),
            saturated: saturated && slot == 1,
            ..Default::default()
        };
        FleetView {
            bridge_s: t,
            mission_s: Some(t),
            vehicles: vec![v(1), v(2)],
            edges: vec![EdgeView {
                a: 1,
                b: 2,
                age_s: Some(age_s),
            }],
            ..Default::default()
        }
    }

    #[test]
    fn saturation_is_told_after_two_seconds_once_and_ends() {
        let mut b = AlertBoard::new(2, &[]);
        for k in 0..30 {
            b.on_view(&view(f64::from(k) * 0.1, true, 0.01));
        }
        let shown = b.shown();
        assert_eq!(shown.len(), 1, "{shown:?}");
        assert_eq!(
            (shown[0].kind, shown[0].slot, shown[0].t_s),
            ("saturated", Some(1), 0.0)
        );
        b.on_view(&view(3.1, false, 0.01));
        assert!(!b.shown()[0].active);
        assert!(b.dismiss(shown[0].id) && b.shown().is_empty() && !b.dismiss(99));
    }

    #[test]
    fn a_release_is_an_offboard_loss_only_when_setpoints_had_stopped() {
        let mut b = AlertBoard::new(2, &["vehicle 2 cannot fly the turn".into()]);
        let released = Event::Released {
            mode: Some(Mode::Rtl),
            will_reengage: false,
        };
        b.on_event(Duration::from_secs(5), 0, &released);
        b.on_event(Duration::from_secs(6), 1, &Event::OwnTelemetryStale);
        b.on_event(Duration::from_secs(7), 1, &released);
        let kinds: Vec<_> = b.shown().iter().map(|a| (a.kind, a.slot)).collect();
        assert_eq!(
            kinds,
            [
                ("infeasible", None),
                ("pilot_override", Some(1)),
                ("offboard_lost", Some(2))
            ]
        );
        b.on_view(&view(8.0, false, 0.9));
        assert_eq!(b.shown().last().unwrap().kind, "neighbour_stale");
        b.on_view(&view(8.1, false, 0.01));
        assert!(!b.shown().last().unwrap().active);
    }
}
