//! Reading a `.tlog` back into calibration samples: each frame after its big-endian µs
//! stamp, decoded with the CRC-checked codec (a damaged record is skipped).

use mavlink::dialects::common::MavMessage;
use skein_protocol::codec::{decode_datagram, DecodeStats};

use super::fit::Sample;
use crate::control::Vec3;

/// Every frame of `bytes` (a tlog), in order: (stamp µs, sender sysid, message).
pub fn frames(bytes: &[u8]) -> Vec<(u64, u8, MavMessage)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i + 8 + 12 <= bytes.len() {
        let stamp = u64::from_be_bytes(bytes[i..i + 8].try_into().expect("8 bytes"));
        let at = i + 8;
        let len = match bytes[at] {
            0xFD => 12 + usize::from(bytes[at + 1]) + if bytes[at + 2] & 1 != 0 { 13 } else { 0 },
            0xFE => 8 + usize::from(bytes[at + 1]),
            // Not a record boundary: resynchronise a byte on.
            _ => {
                i += 1;
                continue;
            }
        };
        let end = (at + len).min(bytes.len());
        let mut stats = DecodeStats::default();
        for (h, m) in decode_datagram(&bytes[at..end], &mut stats) {
            out.push((stamp, h.system_id as u8, m));
        }
        i = end;
    }
    out
}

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
