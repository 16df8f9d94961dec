//! A mission's run-time events, compiled once into [`Step`]s in time order: each step is
//! one thing done to one vehicle, with nothing left to look up (an impairment's end
//! already carries the configured link it restores).
//!
//! One program serves every interpreter. `skein sim` plays all of it. In `skein run` the
//! SITL director plays the [`Side::World`] steps (links, power, the pilot's switch) and
//! the bridge core the [`Side::Bridge`] steps (gains, leave, join), each from its own
//! [`Program::for_side`] (built by `Scenario::program_for`).

use skein_protocol::mode::Mode;
use skein_sitl::net::impair::Impairment;

use super::{Action, Event};
use crate::control::Gains;

/// One thing a mission does to one vehicle (a 0-based slot).
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// Its link is cut (`cut`) or restored.
    LinkCut { vehicle: usize, cut: bool },
    /// Its link gets `impairment`: an event's, or at the event's end the configured one.
    /// `event` is the event's index (the simulator seeds the impaired link with it).
    Impair {
        vehicle: usize,
        impairment: Impairment,
        event: usize,
    },
    /// It is lost for good.
    Lose { vehicle: usize },
    /// Its autopilot reboots, taking `gap_s` to come up.
    Reboot { vehicle: usize, gap_s: f64 },
    /// Its pilot switches its mode.
    Pilot { vehicle: usize, mode: Mode },
    /// It leaves the formation: held by its autopilot, forgotten by its neighbours.
    Leave { vehicle: usize },
    /// It joins the formation.
    Join { vehicle: usize },
    /// Its controller gets new gains.
    Gains { vehicle: usize, gains: Gains },
    /// The operator hands it back to its autopilot in `mode` (hold or RTL): out of the
    /// formation, as a leave.
    Release { vehicle: usize, mode: Mode },
    /// The operator takes it (back) under formation control.
    Engage { vehicle: usize },
}

/// Who carries a step out in a live run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// The world around the bridge, which the SITL plays: links, power, the pilot.
    World,
    /// The formation's controller: the bridge.
    Bridge,
}

impl Step {
    pub fn side(&self) -> Side {
        match self {
            Step::LinkCut { .. }
            | Step::Impair { .. }
            | Step::Lose { .. }
            | Step::Reboot { .. }
            | Step::Pilot { .. } => Side::World,
            Step::Leave { .. }
            | Step::Join { .. }
            | Step::Gains { .. }
            | Step::Release { .. }
            | Step::Engage { .. } => Side::Bridge,
        }
    }
}

/// The steps of a mission in time order, consumed as time passes.
#[derive(Debug, Clone, Default)]
pub struct Program {
    /// (mission time s, step), sorted by time; ties keep the file's order.
    steps: Vec<(f64, Step)>,
    next: usize,
}

impl Program {
    /// Every step of `events`; `configured[v]` is vehicle v's link outside impairment
    /// events.
    pub fn new(events: &[Event], configured: &[Impairment]) -> Self {
        // Each event's start and (if it lasts) end, by time; a stable sort keeps the
        // file's order between edges at the same time.
        let mut edges: Vec<(f64, usize, bool)> = Vec::new();
        for (k, e) in events.iter().enumerate() {
            if e.action == Action::Compiled {
                continue;
            }
            edges.push((e.at_s, k, true));
            if let Some(end) = e.end_s {
                edges.push((end, k, false));
            }
        }
        edges.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut steps = Vec::new();
        for (t, k, start) in edges {
            let mut push = |s: Step| steps.push((t, s));
            match (&events[k].action, start) {
                (Action::LinkCut { vehicle }, cut) => push(Step::LinkCut {
                    vehicle: *vehicle,
                    cut,
                }),
                (Action::LinkImpair { vehicle, impairment }, start) => push(Step::Impair {
                    vehicle: *vehicle,
                    impairment: if start {
                        impairment.clone()
                    } else {
                        configured[*vehicle].clone()
                    },
                    event: k,
                }),
                (Action::VehicleLoss { vehicle }, true) => push(Step::Lose { vehicle: *vehicle }),
                (Action::Reboot { vehicle, gap_s }, true) => push(Step::Reboot {
                    vehicle: *vehicle,
                    gap_s: *gap_s,
                }),
                (Action::PilotMode { vehicle, mode }, true) => push(Step::Pilot {
                    vehicle: *vehicle,
                    mode: *mode,
                }),
                (Action::Leave { vehicles }, true) => {
                    vehicles.iter().for_each(|&vehicle| push(Step::Leave { vehicle }))
                }
                (Action::Join { vehicles }, true) => {
                    vehicles.iter().for_each(|&vehicle| push(Step::Join { vehicle }))
                }
                (Action::Gains { vehicles, gains }, true) => vehicles.iter().for_each(|&vehicle| {
                    push(Step::Gains {
                        vehicle,
                        gains: *gains,
                    })
                }),
                // A loss, a reboot (its end is its boot), a pilot's switch, a leave, a join
                // and new gains do not end.
                (_, false) | (Action::Compiled, _) => {}
            }
        }
        Self { steps, next: 0 }
    }

    /// Only the steps `side` carries out (all of them for `None`).
    pub fn for_side(events: &[Event], configured: &[Impairment], side: Option<Side>) -> Self {
        let mut p = Self::new(events, configured);
        p.steps.retain(|(_, s)| side.is_none_or(|side| s.side() == side));
        p
    }

    /// The next step due at or before `t_s`, if any (call until `None`).
    pub fn pop_due(&mut self, t_s: f64) -> Option<Step> {
        let (at, step) = self.steps.get(self.next)?;
        (*at <= t_s).then(|| {
            self.next += 1;
            step.clone()
        })
    }

    /// Whether the mission has no run-time step at all (not: none left).
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(at_s: f64, end_s: Option<f64>, action: Action) -> Event {
        Event {
            name: "e".into(),
            kind: "test",
            at_s,
            end_s,
            action,
        }
    }

    #[test]
    fn steps_come_in_time_order_once_and_ends_restore() {
        let configured = vec![Impairment::default(), Impairment::default()];
        let heavy = Impairment {
            loss: 0.5,
            ..Impairment::default()
        };
        let events = vec![
            event(5.0, Some(10.0), Action::LinkCut { vehicle: 0 }),
            event(2.0, None, Action::Leave { vehicles: vec![1, 0] }),
            event(1.0, None, Action::Compiled),
            event(
                3.0,
                Some(4.0),
                Action::LinkImpair {
                    vehicle: 1,
                    impairment: heavy.clone(),
                },
            ),
        ];
        let mut p = Program::new(&events, &configured);
        assert!(!p.is_empty());
        assert_eq!(p.pop_due(1.9), None);
        assert_eq!(p.pop_due(3.5), Some(Step::Leave { vehicle: 1 }));
        assert_eq!(p.pop_due(3.5), Some(Step::Leave { vehicle: 0 }));
        let impaired = Step::Impair {
            vehicle: 1,
            impairment: heavy,
            event: 3,
        };
        assert_eq!(p.pop_due(3.5), Some(impaired));
        assert_eq!(p.pop_due(3.5), None);
        let restored = Step::Impair {
            vehicle: 1,
            impairment: Impairment::default(),
            event: 3,
        };
        assert_eq!(p.pop_due(100.0), Some(restored));
        assert_eq!(
            p.pop_due(100.0),
            Some(Step::LinkCut {
                vehicle: 0,
                cut: true
            })
        );
        assert_eq!(
            p.pop_due(100.0),
            Some(Step::LinkCut {
                vehicle: 0,
                cut: false
            })
        );
        assert_eq!(p.pop_due(100.0), None);
    }

    #[test]
    fn each_side_gets_its_own_steps_and_together_they_are_the_whole() {
        let events = vec![
            event(1.0, Some(2.0), Action::LinkCut { vehicle: 0 }),
            event(1.5, None, Action::Join { vehicles: vec![2] }),
            event(1.5, None, Action::VehicleLoss { vehicle: 1 }),
        ];
        let configured = vec![Impairment::default(); 3];
        let drain = |mut p: Program| std::iter::from_fn(move || p.pop_due(f64::INFINITY)).collect::<Vec<_>>();
        let all = drain(Program::new(&events, &configured));
        let world = drain(Program::for_side(&events, &configured, Some(Side::World)));
        let bridge = drain(Program::for_side(&events, &configured, Some(Side::Bridge)));
        assert_eq!(world.len() + bridge.len(), all.len());
        assert!(world.iter().all(|s| s.side() == Side::World));
        assert_eq!(bridge, vec![Step::Join { vehicle: 2 }]);
        assert!(Program::new(&[], &[]).is_empty());
    }
}
