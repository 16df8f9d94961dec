//! The identification manoeuvre `skein calibrate` flies itself: one of the scenario's SITL
//! vehicles in external control (sans-IO, simulated time), wings level, its altitude held
//! by a slow pitch loop, through throttle steps and then pitch doublets, with everything
//! it sends and is sent written to a tlog as a real flight's would be.
//!
//! Schedule (from the vehicle's start): throttle 0.6 for 15 s, 0.75 for 15 s, 0.45 for
//! 15 s, then 0.6 with ±2° pitch doublets of 4 s for 15 s. The throttle steps give thrust
//! at several settings (and speeds, and so several trimmed angles of attack); the
//! doublets give angle of attack at one speed.

use std::path::Path;
use std::time::Duration;

use mavlink::dialects::common::MavMessage;
use mavlink::MavHeader;
use skein_protocol::codec::encode;
use skein_protocol::setpoint::AttitudeSetpoint;
use skein_sitl::vehicle::{Vehicle, VehicleConfig};

use crate::bridge::tlog::Tlog;
use crate::scenario::Scenario;

/// The manoeuvre's length, s.
pub const DURATION_S: f64 = 60.0;
/// Setpoints per second (the scenario's telemetry rate is not needed: 50 Hz is what
/// PX4's offboard examples stream).
const SETPOINT_HZ: f64 = 50.0;
/// Unix time of the log's start, µs (the tlog's stamps are Unix time).
const LOG_EPOCH_US: u64 = 1_766_000_000_000_000;

/// The throttle and the pitch offset of the schedule at `t_s`.
pub fn schedule(t_s: f64) -> (f64, f64) {
    match t_s {
        t if t < 15.0 => (0.6, 0.0),
        t if t < 30.0 => (0.75, 0.0),
        t if t < 45.0 => (0.45, 0.0),
        t => {
            let phase = ((t - 45.0) / 4.0).floor() as i64;
            (
                0.6,
                if phase % 2 == 0 {
                    2f64.to_radians()
                } else {
                    -2f64.to_radians()
                },
            )
        }
    }
}

/// Flies the manoeuvre with vehicle `k` of `s` (its true airframe, no noise or faults)
/// and writes the tlog to `path`.
pub fn fly(s: &Scenario, k: usize, path: &Path) -> std::io::Result<()> {
    let mut cfg: VehicleConfig = s.sitl_vehicles().swap_remove(k).config().clone();
    cfg.start_external = true;
    cfg.telemetry_phase = Duration::ZERO;
    let (sysid, flavour) = (cfg.system_id, cfg.flavour);
    let mut v = Vehicle::new(cfg);
    let mut log = Tlog::create(path)?;
    let gcs = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let h_ref = v.state().pos_neu_m.z;
    let every = (1000.0 / SETPOINT_HZ).round() as u64;
    let us = |t: Duration| LOG_EPOCH_US + t.as_micros() as u64;
    let mut integral = 0.0;
    for ms in 0..=(DURATION_S * 1000.0) as u64 {
        let now = Duration::from_millis(ms);
        if ms % every == 0 {
            let st = *v.state();
            let (throttle, doublet) = schedule(now.as_secs_f64());
            // Altitude held slowly: proportional on the height error, damped by the climb
            // rate, trimmed by an integral (the trim pitch is what is being identified).
            let error = h_ref - st.pos_neu_m.z;
            integral = (integral + error / SETPOINT_HZ).clamp(-300.0, 300.0);
            let pitch =
                (0.01 * error - 0.03 * st.vel_neu_mps.z + 0.0008 * integral).clamp(-0.2, 0.2) + doublet;
            let yaw = st.vel_neu_mps.y.atan2(st.vel_neu_mps.x);
            // As the bridge sends it to this vehicle's autopilot (ArduPlane's mask keeps
            // the yaw off its rudder).
            let sp = MavMessage::SET_ATTITUDE_TARGET(skein_protocol::setpoint::encode(
                &AttitudeSetpoint {
                    roll_rad: 0.0,
                    pitch_rad: pitch,
                    yaw_rad: yaw,
                    thrust: throttle,
                },
                flavour,
                sysid,
                1,
                ms as u32,
            ));
            v.handle_message(now, &gcs, &sp);
            log.write(us(now), &encode(gcs, &sp))?;
        }
        v.step(now);
        while let Some(t) = v.poll_transmit(now) {
            log.write(us(now), &encode(t.header, &t.message))?;
        }
        while v.poll_event().is_some() {}
    }
    log.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schedule_steps_throttle_then_pitch() {
        assert_eq!(schedule(1.0), (0.6, 0.0));
        assert_eq!(schedule(20.0), (0.75, 0.0));
        assert_eq!(schedule(40.0), (0.45, 0.0));
        let (d, up) = schedule(46.0);
        let (_, down) = schedule(50.0);
        assert_eq!(d, 0.6);
        assert!(up > 0.0 && down < 0.0);
    }
}
