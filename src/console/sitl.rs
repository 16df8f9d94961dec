//! The console of `skein sitl --console`: the emulated vehicles as the simulator knows
//! them (true state, mode, arming), and the operator as their pilot. A hold or RTL is the
//! pilot's mode switch on the vehicle (`Vehicle::pilot_switch`), exactly what a mission's
//! `pilot_mode` event does; engage is refused, since the SITL flies no formation (that is
//! the bridge's, `skein fly`). Pure: the caller owns the clock and the channels.

use std::time::Duration;

use skein_protocol::mode::Mode;
use skein_sitl::vehicle::Vehicle;

use crate::bridge::view::{FleetView, OperatorAction, Refusal, VehicleView};

/// The vehicles at simulated time `now`.
pub fn view(now: Duration, vehicles: &[Vehicle]) -> FleetView {
    let vehicles = vehicles
        .iter()
        .enumerate()
        .map(|(k, v)| {
            let s = v.state();
            let external = v.mode() == Mode::External;
            let (vn, ve) = (s.vel_neu_mps.x, s.vel_neu_mps.y);
            VehicleView {
                slot: k + 1,
                sysid: v.config().system_id,
                flavour: format!("{:?}", v.config().flavour),
                // Flown by a bridge (OFFBOARD/GUIDED), or its autopilot's own mode.
                phase: if external { "Engaged" } else { "Closed" }.into(),
                mode: Some(format!("{:?}", v.mode())),
                armed: v.armed(),
                under_control: external,
                link_lost: v.rebooting(),
                sample_age_s: Some(0.0),
                pos_ned_m: Some([s.pos_neu_m.x, s.pos_neu_m.y, -s.pos_neu_m.z]),
                heading_deg: (vn.hypot(ve) > 0.5).then(|| ve.atan2(vn).to_degrees().rem_euclid(360.0)),
                ..Default::default()
            }
        })
        .collect();
    FleetView {
        bridge_s: now.as_secs_f64(),
        vehicles,
        ..Default::default()
    }
}

/// The operator's `action` on vehicle `v`, as its pilot.
pub fn operate(now: Duration, v: &mut Vehicle, action: OperatorAction) -> Result<(), Refusal> {
    match action {
        OperatorAction::Hold => v.pilot_switch(now, Mode::Hold),
        OperatorAction::Rtl => v.pilot_switch(now, Mode::Rtl),
        OperatorAction::Engage => {
            return Err(Refusal {
                field: "action",
                reason: "the SITL flies no formation: engage from the bridge (`skein fly`)".into(),
            })
        }
    }
    Ok(())
}
