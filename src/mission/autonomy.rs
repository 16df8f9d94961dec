//! Who flies a vehicle in the headless simulator: its formation controller, or its
//! autopilot's own hold. The same rules the live system follows, at their configured times:
//! - a cut link stops the setpoints; the autopilot falls back to hold after its offboard
//!   loss (PX4) or guided timeout (ArduPlane);
//! - any mode change the bridge did not ask for releases the vehicle, and only
//!   `reengage` takes it back, with the full handshake (PX4's pre-stream first);
//! - a lost vehicle is gone; a vehicle that leaves the formation is sent to hold.
//!
//! The live bridge notices a mode change at the next HEARTBEAT (1 Hz); this model notices
//! at once, so a headless re-engagement comes up to a second earlier than a live one.

use skein_protocol::mode::Mode;

use super::VehicleMode;

/// The timings that matter, from the scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AutonomyConfig {
    /// Setpoint silence after which the autopilot leaves external control, s.
    pub setpoint_timeout_s: f64,
    /// Setpoints streamed before a mode request (PX4's rule; 0 for ArduPlane), s.
    pub prestream_s: f64,
    /// Whether the bridge may take back a released vehicle.
    pub reengage: bool,
}

/// One vehicle's control state.
#[derive(Debug, Clone, PartialEq)]
pub struct Autonomy {
    cfg: AutonomyConfig,
    mode: VehicleMode,
    /// The link is cut, since this time.
    cut_since: Option<f64>,
    /// Last time a setpoint reached the autopilot (while commanded and connected).
    last_setpoint_s: f64,
    /// A re-engagement handshake completes at this time.
    engage_at: Option<f64>,
    left: bool,
    /// The envelope guard released it: final, no join takes it back.
    released: bool,
}

impl Autonomy {
    /// A vehicle under formation control from t = 0.
    pub fn new(cfg: AutonomyConfig) -> Self {
        Self {
            cfg,
            mode: VehicleMode::Flying(Mode::External),
            cut_since: None,
            last_setpoint_s: 0.0,
            engage_at: None,
            left: false,
            released: false,
        }
    }

    /// A vehicle outside the formation until it joins: its autopilot holds it.
    pub fn outside(cfg: AutonomyConfig) -> Self {
        Self {
            mode: VehicleMode::Flying(Mode::Hold),
            ..Self::new(cfg)
        }
    }

    /// Joins the formation: the bridge engages it (no matter `reengage`: this is a planned
    /// hand-over, not a take-back). It has streamed setpoints since the start, so only a
    /// join inside the first pre-stream waits for it to end.
    pub fn on_join(&mut self, t_s: f64) {
        if self.mode != VehicleMode::Lost && !self.commanded() && !self.released {
            self.left = false;
            self.engage_at = Some(t_s.max(self.cfg.prestream_s));
        }
    }

    pub fn mode(&self) -> VehicleMode {
        self.mode
    }

    /// The formation controller's force drives the plant.
    #[inline]
    pub fn commanded(&self) -> bool {
        self.mode == VehicleMode::Flying(Mode::External)
    }

    /// Its neighbours hear its errors: it is connected and under formation control (a
    /// vehicle in its own hold would drag the formation after it through the consensus).
    #[inline]
    pub fn heard(&self) -> bool {
        self.cut_since.is_none() && self.member()
    }

    /// It counts in the formation metrics: under formation control and still a member.
    #[inline]
    pub fn member(&self) -> bool {
        self.commanded() && !self.left
    }

    pub fn is_lost(&self) -> bool {
        self.mode == VehicleMode::Lost
    }

    /// A change of mode not asked for by the bridge: released, and re-engaged after a
    /// full handshake only when allowed and possible.
    fn unrequested(&mut self, t_s: f64, to: Mode) {
        self.mode = VehicleMode::Flying(to);
        self.engage_at = (self.cfg.reengage && self.cut_since.is_none() && !self.left)
            .then_some(t_s + self.cfg.prestream_s);
    }

    pub fn on_link_cut(&mut self, t_s: f64) {
        if self.mode != VehicleMode::Lost {
            self.cut_since = Some(t_s);
            self.engage_at = None;
        }
    }

    pub fn on_link_restored(&mut self, t_s: f64) {
        if self.cut_since.take().is_none() || self.mode == VehicleMode::Lost {
            return;
        }
        self.last_setpoint_s = t_s;
        // The bridge now hears the failsafe's hold: a change it did not ask for.
        if let VehicleMode::Flying(m) = self.mode {
            if m != Mode::External {
                self.unrequested(t_s, m);
            }
        }
    }

    pub fn on_pilot(&mut self, t_s: f64, to: Mode) {
        if self.mode == VehicleMode::Lost || self.mode == VehicleMode::Flying(to) {
            return;
        }
        self.unrequested(t_s, to);
    }

    /// Its autopilot reboots at `t_s` and comes up `gap_s` later in its hold; returns
    /// whether that changed its mode (its hold starts where it is, as in the SITL). The bridge takes a rebooted vehicle for a
    /// new one: one it was flying, or about to take back, it engages again after
    /// discovery and the pre-stream; one that a pilot or a failsafe took from it (without
    /// `reengage`), that left, or that the guard released, it leaves alone.
    pub fn on_reboot(&mut self, t_s: f64, gap_s: f64) -> bool {
        let VehicleMode::Flying(_) = self.mode else {
            return false;
        };
        let ours = self.commanded() || self.engage_at.is_some();
        let changed = self.mode != VehicleMode::Flying(Mode::Hold);
        self.mode = VehicleMode::Flying(Mode::Hold);
        self.engage_at = (ours && self.cut_since.is_none() && !self.left && !self.released)
            .then_some(t_s + gap_s + self.cfg.prestream_s);
        changed
    }

    pub fn on_loss(&mut self) {
        self.mode = VehicleMode::Lost;
        self.engage_at = None;
    }

    /// Leaves the formation: the bridge commands hold and never takes it back.
    pub fn on_leave(&mut self) {
        self.hand_over(Mode::Hold);
    }

    /// The envelope guard's release: handed to its autopilot's `mode` (hold or RTL) for
    /// good; unlike a leave, no later join takes it back.
    pub fn on_release(&mut self, mode: Mode) {
        self.hand_over(mode);
        self.released = true;
    }

    /// The operator hands it to its autopilot in `mode`: out of the formation, as a
    /// leave (a later engage may take it back).
    pub fn on_hand_over(&mut self, mode: Mode) {
        self.hand_over(mode);
    }

    fn hand_over(&mut self, mode: Mode) {
        if self.mode != VehicleMode::Lost {
            self.mode = VehicleMode::Flying(mode);
            self.left = true;
            self.engage_at = None;
        }
    }

    /// Runs the timers to `t_s`; returns the new mode if it changed.
    pub fn advance(&mut self, t_s: f64) -> Option<VehicleMode> {
        let before = self.mode;
        if self.commanded() {
            match self.cut_since {
                None => self.last_setpoint_s = t_s,
                Some(_) if t_s - self.last_setpoint_s > self.cfg.setpoint_timeout_s => {
                    self.mode = VehicleMode::Flying(Mode::Hold);
                }
                Some(_) => {}
            }
        } else if let Some(at) = self.engage_at {
            if t_s >= at {
                self.engage_at = None;
                self.mode = VehicleMode::Flying(Mode::External);
                self.last_setpoint_s = t_s;
            }
        }
        (self.mode != before).then_some(self.mode)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(reengage: bool) -> AutonomyConfig {
        AutonomyConfig {
            setpoint_timeout_s: 0.5,
            prestream_s: 1.2,
            reengage,
        }
    }

    /// Runs `a` from `from` to `to` in 1 ms ticks; returns the times of mode changes.
    fn run(a: &mut Autonomy, from: f64, to: f64) -> Vec<(f64, VehicleMode)> {
        let mut out = Vec::new();
        let mut t = from;
        while t <= to {
            if let Some(m) = a.advance(t) {
                out.push((t, m));
            }
            t += 0.001;
        }
        out
    }

    /// A rebooted vehicle that was flying the formation is engaged again after its boot
    /// and the pre-stream; one its pilot had taken stays with the pilot.
    #[test]
    fn a_reboot_takes_back_only_a_vehicle_that_was_ours() {
        let mut ours = Autonomy::new(cfg(false));
        run(&mut ours, 0.0, 5.0);
        assert!(ours.on_reboot(5.0, 2.0));
        assert_eq!(ours.mode(), VehicleMode::Flying(Mode::Hold));
        let changes = run(&mut ours, 5.0, 10.0);
        assert_eq!(changes.len(), 1, "{changes:?}");
        assert!((changes[0].0 - 8.2).abs() < 0.002, "{changes:?}");
        assert_eq!(changes[0].1, VehicleMode::Flying(Mode::External));

        let mut taken = Autonomy::new(cfg(false));
        run(&mut taken, 0.0, 3.0);
        taken.on_pilot(3.0, Mode::Rtl);
        assert!(taken.on_reboot(5.0, 2.0));
        assert!(run(&mut taken, 5.0, 20.0).is_empty());
        assert_eq!(taken.mode(), VehicleMode::Flying(Mode::Hold));
    }

    #[test]
    fn a_cut_link_holds_after_the_timeout_and_stays_released() {
        let mut a = Autonomy::new(cfg(false));
        run(&mut a, 0.0, 10.0);
        a.on_link_cut(10.0);
        assert!(!a.heard());
        let changes = run(&mut a, 10.0, 15.0);
        assert_eq!(changes.len(), 1);
        assert!((changes[0].0 - 10.5).abs() < 0.002, "{changes:?}");
        assert_eq!(changes[0].1, VehicleMode::Flying(Mode::Hold));
        a.on_link_restored(15.0);
        // Released: connected again, but neither commanded nor counted as a neighbour.
        assert!(!a.heard() && run(&mut a, 15.0, 30.0).is_empty() && !a.commanded());
    }

    #[test]
    fn reengage_takes_the_vehicle_back_after_the_prestream() {
        let mut a = Autonomy::new(cfg(true));
        run(&mut a, 0.0, 10.0);
        a.on_link_cut(10.0);
        run(&mut a, 10.0, 15.0);
        a.on_link_restored(15.0);
        let changes = run(&mut a, 15.0, 20.0);
        assert_eq!(changes.len(), 1);
        assert!((changes[0].0 - 16.2).abs() < 0.002 && a.commanded());
    }

    #[test]
    fn a_short_cut_inside_the_timeout_changes_nothing() {
        let mut a = Autonomy::new(cfg(false));
        run(&mut a, 0.0, 1.0);
        a.on_link_cut(1.0);
        assert!(run(&mut a, 1.0, 1.4).is_empty());
        a.on_link_restored(1.4);
        assert!(run(&mut a, 1.4, 5.0).is_empty() && a.commanded());
    }

    #[test]
    fn a_joining_vehicle_is_held_until_it_joins() {
        let mut a = Autonomy::outside(cfg(false));
        assert!(!a.member() && run(&mut a, 0.0, 10.0).is_empty());
        a.on_join(10.0);
        let changes = run(&mut a, 10.0, 12.0);
        assert_eq!(changes.len(), 1);
        assert!((changes[0].0 - 10.0).abs() < 0.002 && a.member());
        // Inside the first pre-stream, it waits for the pre-stream to end.
        let mut b = Autonomy::outside(cfg(false));
        b.on_join(0.5);
        assert!((run(&mut b, 0.5, 2.0)[0].0 - 1.2).abs() < 0.002);
    }

    #[test]
    fn a_guard_release_is_final_where_a_leave_is_not() {
        let mut a = Autonomy::new(cfg(false));
        a.on_leave();
        a.on_join(5.0);
        assert!(!run(&mut a, 5.0, 8.0).is_empty() && a.member());
        a.on_release(Mode::Rtl);
        a.on_join(10.0);
        assert!(run(&mut a, 10.0, 15.0).is_empty());
        assert_eq!(a.mode(), VehicleMode::Flying(Mode::Rtl));
        assert!(!a.member());
    }

    #[test]
    fn a_pilot_switch_releases_and_loss_is_final() {
        let mut a = Autonomy::new(cfg(false));
        a.on_pilot(3.0, Mode::Rtl);
        assert_eq!(a.mode(), VehicleMode::Flying(Mode::Rtl));
        assert!(run(&mut a, 3.0, 10.0).is_empty() && !a.member());
        a.on_loss();
        a.on_link_restored(11.0);
        a.on_pilot(12.0, Mode::Hold);
        assert!(a.is_lost() && !a.heard());
    }
}
