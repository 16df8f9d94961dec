//! Reading a `.tlog` back into calibration samples ([`frames`] reads the log).

use mavlink::dialects::common::MavMessage;

use crate::bridge::tlog::frames;

use super::fit::Sample;
use crate::control::Vec3;

/// The calibration samples of vehicle `sysid`: one per LOCAL_POSITION_NED, with its
/// latest ATTITUDE and the latest throttle commanded to it (SET_ATTITUDE_TARGET), or the
/// throttle it reports (VFR_HUD, whole percent) when no setpoint is in the log.
pub fn samples(bytes: &[u8], sysid: u8) -> Vec<Sample> {
    let frames = frames(bytes);
    let commanded = frames
        .iter()
        .any(|(_, _, m)| matches!(m, MavMessage::SET_ATTITUDE_TARGET(sp) if sp.target_system == sysid));
    let mut euler = None;
    let mut throttle = None;
    let mut out = Vec::new();
    for (_, from, m) in &frames {
        match m {
            MavMessage::SET_ATTITUDE_TARGET(sp) if sp.target_system == sysid => {
                throttle = Some(f64::from(sp.thrust));
            }
            MavMessage::VFR_HUD(h) if *from == sysid && !commanded => {
                throttle = Some(f64::from(h.throttle) / 100.0)
            }
            MavMessage::ATTITUDE(a) if *from == sysid => {
                euler = Some((f64::from(a.roll), f64::from(a.pitch), f64::from(a.yaw)));
            }
            MavMessage::LOCAL_POSITION_NED(l) if *from == sysid => {
                if let (Some(e), Some(d)) = (euler, throttle) {
                    out.push(Sample {
                        t_s: f64::from(l.time_boot_ms) * 1e-3,
                        vel_neu_mps: Vec3::new(f64::from(l.vx), f64::from(l.vy), -f64::from(l.vz)),
                        euler_rad: e,
                        throttle: d,
                    });
                }
            }
            _ => {}
        }
    }
    out
}
