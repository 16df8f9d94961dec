//! What a vehicle does if Skein stops, from its own parameters (issue #31 item 8). Pure:
//! the session reads the parameters, the fleet core judges the fleet.
//!
//! As read in the autopilots' source:
//! - **PX4** (main 02e73e3b). Setpoints older than COM_OF_LOSS_T (FLOAT, 1 s) lose
//!   offboard (`commander/HealthAndArmingChecks/checks/offboardCheck.cpp` L46–47), and the
//!   mode fallback acts at once (`failsafe.cpp` L641, `cannotBeDeferred`: COM_FAIL_ACT_T's
//!   delay does not apply). The action is COM_OBL_RC_ACT (INT32: 0 Position, 1 Altitude,
//!   2 Stabilized, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm; `failsafe.cpp`
//!   L280–327); for 0–2 with no RC, NAV_RCL_ACT (INT32: 1 Hold, 2 Return, 3 Land,
//!   5 Terminate, 6 Disarm; `failsafe.cpp` L663–705). A fixed-wing Hold circles its present
//!   position at NAV_LOITER_RAD (`navigator/loiter.cpp` L110–117); Return climbs to at
//!   least home + RTL_RETURN_ALT and circles home (`rtl_direct.cpp`, `rtl.cpp` L639).
//!   By the failsafe framework's `WhenConditionClears` (`framework.h` L198), PX4 should
//!   return to OFFBOARD by itself when setpoints resume; not tested here.
//! - **ArduPlane** (4.5.7). GUIDED's forced roll and pitch lapse after a hard-coded 3 s
//!   (`mode_guided.cpp` L40–41, L78–88); the plane stays in GUIDED and circles its guided
//!   waypoint, the point where it entered GUIDED, at WP_LOITER_RAD. There is no
//!   parameter for it. A GCS failsafe (FS_GCS_ENABL, FS_LONG_TIMEOUT, FS_LONG_ACTN) counts
//!   only heartbeats from SYSID_MYGCS (`GCS_Common.cpp` L3931), so it concerns Skein only
//!   if SYSID_MYGCS is Skein's system id.

use std::collections::BTreeMap;

use skein_protocol::mode::Flavour;

/// The parameters each autopilot's loss behaviour depends on.
pub fn loss_params(flavour: Flavour) -> &'static [&'static str] {
    match flavour {
        Flavour::Px4 => &[
            "COM_OF_LOSS_T",
            "COM_OBL_RC_ACT",
            "NAV_RCL_ACT",
            "NAV_LOITER_RAD",
            "RTL_RETURN_ALT",
        ],
        Flavour::ArduPlane => &[
            "WP_LOITER_RAD",
            "FS_GCS_ENABL",
            "FS_LONG_ACTN",
            "FS_LONG_TIMEOUT",
            "SYSID_MYGCS",
        ],
    }
}

/// PX4's INT32 parameters among them: PARAM_VALUE and PARAM_SET carry their bits in the
/// float field (`mavlink_parameters.cpp` L134–146, `parameters.cpp` L423–426). ArduPilot
/// sends every value as a number.
pub fn px4_int32(name: &str) -> bool {
    matches!(name, "COM_OBL_RC_ACT" | "NAV_RCL_ACT")
}

/// PX4's COM_OBL_RC_ACT for Hold.
pub const PX4_HOLD: i32 = 5;

/// What the vehicle will do once Skein's setpoints stop.
#[derive(Debug, Clone, PartialEq)]
pub enum LossAction {
    /// Circles where it is.
    Hold {
        radius_m: f64,
    },
    /// Flies home and circles it.
    Return {
        radius_m: f64,
        return_alt_m: Option<f64>,
    },
    /// Circles the point where it entered external control (ArduPlane's GUIDED).
    LoiterAtEntry {
        radius_m: f64,
    },
    Land,
    /// Stops flying: flight termination or disarm.
    Terminate,
    /// Position or altitude control on the pilot's sticks (PX4 with an RC).
    Pilot,
}

/// The vehicle's loss behaviour, and the parameters that decide it.
#[derive(Debug, Clone, PartialEq)]
pub struct LossPlan {
    /// How long after the last setpoint, s.
    pub after_s: f64,
    pub action: LossAction,
    /// The same with an RC link, if it differs (PX4's COM_OBL_RC_ACT 0–2).
    pub with_rc: Option<LossAction>,
    /// The parameters, as read, that say so.
    pub because: String,
}

fn get(params: &BTreeMap<String, f32>, name: &str) -> Result<f64, String> {
    params
        .get(name)
        .map(|v| f64::from(*v))
        .filter(|v| v.is_finite())
        .ok_or_else(|| format!("{name} not read"))
}

/// The plan the parameters give, or which one is missing. `bridge_sysid`: Skein's own
/// MAVLink system id (ArduPlane's GCS failsafe counts only SYSID_MYGCS's heartbeats).
pub fn loss_plan(
    flavour: Flavour,
    params: &BTreeMap<String, f32>,
    bridge_sysid: u8,
) -> Result<LossPlan, String> {
    match flavour {
        Flavour::Px4 => {
            let after_s = get(params, "COM_OF_LOSS_T")?;
            let obl = get(params, "COM_OBL_RC_ACT")? as i64;
            let rcl = get(params, "NAV_RCL_ACT")? as i64;
            let radius_m = get(params, "NAV_LOITER_RAD")?.abs();
            let return_alt_m = get(params, "RTL_RETURN_ALT").ok();
            let rcl_action = match rcl {
                1 => Some(LossAction::Hold { radius_m }),
                2 => Some(LossAction::Return {
                    radius_m,
                    return_alt_m,
                }),
                3 => Some(LossAction::Land),
                5 | 6 => Some(LossAction::Terminate),
                _ => None,
            };
            let (action, with_rc, because) = match obl {
                0..=2 => (
                    rcl_action.ok_or_else(|| format!("NAV_RCL_ACT {rcl}: no failsafe action (PX4 does nothing)"))?,
                    Some(LossAction::Pilot),
                    format!(
                        "COM_OF_LOSS_T {after_s} s; COM_OBL_RC_ACT {obl} ({}) needs an RC, so with none PX4 takes NAV_RCL_ACT {rcl}",
                        ["Position", "Altitude", "Stabilized"][obl as usize]
                    ),
                ),
                3..=7 => (
                    px4_obl(obl, radius_m, return_alt_m).expect("3..=7"),
                    None,
                    format!("COM_OF_LOSS_T {after_s} s; COM_OBL_RC_ACT {obl}"),
                ),
                _ => return Err(format!("COM_OBL_RC_ACT {obl} is no PX4 action")),
            };
            Ok(LossPlan {
                after_s,
                action,
                with_rc,
                because,
            })
        }
        Flavour::ArduPlane => {
            let radius_m = get(params, "WP_LOITER_RAD")?.abs();
            let gcs = get(params, "FS_GCS_ENABL")? as i64;
            let mygcs = get(params, "SYSID_MYGCS")? as i64;
            let mut because =
                format!("GUIDED's forced attitude lapses after 3 s (hard-coded); WP_LOITER_RAD {radius_m} m");
            let mut action = LossAction::LoiterAtEntry { radius_m };
            let mut after_s = 3.0;
            if gcs != 0 && mygcs == i64::from(bridge_sysid) {
                let long_s = get(params, "FS_LONG_TIMEOUT")?;
                let long = get(params, "FS_LONG_ACTN")? as i64;
                because.push_str(&format!(
                    "; FS_GCS_ENABL {gcs} with SYSID_MYGCS {mygcs} (Skein): FS_LONG_ACTN {long} after {long_s} s"
                ));
                if long == 1 {
                    action = LossAction::Return {
                        radius_m,
                        return_alt_m: None,
                    };
                    after_s = long_s;
                }
            }
            Ok(LossPlan {
                after_s,
                action,
                with_rc: None,
                because,
            })
        }
    }
}

/// COM_OBL_RC_ACT 3..=7, which act whatever the RC.
fn px4_obl(obl: i64, radius_m: f64, return_alt_m: Option<f64>) -> Option<LossAction> {
    match obl {
        3 => Some(LossAction::Return {
            radius_m,
            return_alt_m,
        }),
        4 => Some(LossAction::Land),
        5 => Some(LossAction::Hold { radius_m }),
        6 | 7 => Some(LossAction::Terminate),
        _ => None,
    }
}

impl std::fmt::Display for LossAction {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Hold { radius_m } => write!(f, "hold: circles where it is ({radius_m:.0} m)"),
            Self::Return {
                radius_m,
                return_alt_m: Some(alt),
            } => write!(
                f,
                "return: climbs to home + {alt:.0} m at least and circles home ({radius_m:.0} m)"
            ),
            Self::Return { radius_m, .. } => write!(f, "return: flies home and circles it ({radius_m:.0} m)"),
            Self::LoiterAtEntry { radius_m } => {
                write!(
                    f,
                    "stays in GUIDED and circles where it entered GUIDED ({radius_m:.0} m)"
                )
            }
            Self::Land => f.write_str("land where it is"),
            Self::Terminate => f.write_str("TERMINATE or disarm: falls"),
            Self::Pilot => f.write_str("position control on its pilot's sticks"),
        }
    }
}

impl std::fmt::Display for LossPlan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "if Skein stops: after {:.1} s, {}", self.after_s, self.action)?;
        if let Some(rc) = &self.with_rc {
            write!(f, " (with an RC link: {rc})")?;
        }
        write!(f, " [{}]", self.because)
    }
}

/// Where a vehicle's plan takes it, NEU m in the mission frame: its home for a return
/// (taken as its origin: PX4 SITL sets both at boot), the point where it entered external
/// control for ArduPlane's loiter; `None` for an action that circles where it happens to
/// be, or that is not known yet.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LossPoints {
    pub home_neu_m: Option<[f64; 3]>,
    pub entry_neu_m: Option<[f64; 3]>,
}

/// Two circles closer than this in height are at one altitude, m.
const ONE_ALTITUDE_M: f64 = 20.0;

/// Vehicles whose plans send them to one point: their circles (homes for those that
/// return, GUIDED entry points for ArduPlanes) overlap, closer than the sum of their loiter
/// radii. Returns the groups of slots, each of two or more.
pub fn converging(plans: &[(usize, &LossPlan, LossPoints)]) -> Vec<Vec<usize>> {
    let circling: Vec<(usize, f64, [f64; 3], bool)> = plans
        .iter()
        .filter_map(|(k, p, at)| match (&p.action, at) {
            // Returns climb to one return altitude, whatever their homes' heights.
            (
                LossAction::Return { radius_m, .. },
                LossPoints {
                    home_neu_m: Some(h), ..
                },
            ) => Some((*k, *radius_m, *h, false)),
            (
                LossAction::LoiterAtEntry { radius_m },
                LossPoints {
                    entry_neu_m: Some(e), ..
                },
            ) => Some((*k, *radius_m, *e, true)),
            _ => None,
        })
        .collect();
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (i, (k, r, h, entry)) in circling.iter().enumerate() {
        if groups.iter().any(|g| g.contains(k)) {
            continue;
        }
        let mut group = vec![*k];
        for (k2, r2, h2, entry2) in &circling[i + 1..] {
            let d = (h[0] - h2[0]).hypot(h[1] - h2[1]);
            let level = !(*entry && *entry2) || (h[2] - h2[2]).abs() < ONE_ALTITUDE_M;
            if d < r + r2 && level {
                group.push(*k2);
            }
        }
        if group.len() > 1 {
            groups.push(group);
        }
    }
    groups
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(pairs: &[(&str, f32)]) -> BTreeMap<String, f32> {
        pairs.iter().map(|(n, v)| ((*n).to_string(), *v)).collect()
    }

    const PX4_DEFAULTS: [(&str, f32); 5] = [
        ("COM_OF_LOSS_T", 1.0),
        ("COM_OBL_RC_ACT", 0.0),
        ("NAV_RCL_ACT", 2.0),
        ("NAV_LOITER_RAD", 80.0),
        ("RTL_RETURN_ALT", 100.0),
    ];

    /// PX4's defaults with no RC: RTL after 1 s, what the real SIH fleet did.
    #[test]
    fn px4_defaults_return_home_without_an_rc() {
        let p = loss_plan(Flavour::Px4, &params(&PX4_DEFAULTS), 250).unwrap();
        assert_eq!(p.after_s, 1.0);
        assert!(matches!(p.action, LossAction::Return { .. }), "{p}");
        assert_eq!(p.with_rc, Some(LossAction::Pilot));
        assert!(p.to_string().contains("NAV_RCL_ACT 2"), "{p}");
    }

    #[test]
    fn px4_hold_circles_where_it_is_whatever_the_rc() {
        let mut q = params(&PX4_DEFAULTS);
        q.insert("COM_OBL_RC_ACT".into(), 5.0);
        let p = loss_plan(Flavour::Px4, &q, 250).unwrap();
        assert_eq!(p.action, LossAction::Hold { radius_m: 80.0 });
        assert_eq!(p.with_rc, None);
        q.insert("COM_OBL_RC_ACT".into(), 6.0);
        assert_eq!(
            loss_plan(Flavour::Px4, &q, 250).unwrap().action,
            LossAction::Terminate
        );
        q.remove("NAV_RCL_ACT");
        assert!(loss_plan(Flavour::Px4, &q, 250)
            .unwrap_err()
            .contains("NAV_RCL_ACT"));
    }

    #[test]
    fn ardu_plane_circles_its_guided_entry_unless_its_gcs_failsafe_is_skeins() {
        let mut q = params(&[
            ("WP_LOITER_RAD", 60.0),
            ("FS_GCS_ENABL", 0.0),
            ("FS_LONG_ACTN", 1.0),
            ("FS_LONG_TIMEOUT", 5.0),
            ("SYSID_MYGCS", 255.0),
        ]);
        let p = loss_plan(Flavour::ArduPlane, &q, 250).unwrap();
        assert_eq!(p.action, LossAction::LoiterAtEntry { radius_m: 60.0 });
        assert_eq!(p.after_s, 3.0);
        q.insert("FS_GCS_ENABL".into(), 1.0);
        // Another GCS's failsafe: not Skein's concern.
        assert_eq!(loss_plan(Flavour::ArduPlane, &q, 250).unwrap().action, p.action);
        q.insert("SYSID_MYGCS".into(), 250.0);
        let p = loss_plan(Flavour::ArduPlane, &q, 250).unwrap();
        assert!(
            matches!(p.action, LossAction::Return { .. }) && p.after_s == 5.0,
            "{p}"
        );
    }

    #[test]
    fn returns_to_one_home_are_flagged_and_to_homes_apart_are_not() {
        let ret = loss_plan(Flavour::Px4, &params(&PX4_DEFAULTS), 250).unwrap();
        let mut q = params(&PX4_DEFAULTS);
        q.insert("COM_OBL_RC_ACT".into(), 5.0);
        let hold = loss_plan(Flavour::Px4, &q, 250).unwrap();
        let home = |n: f64| LossPoints {
            home_neu_m: Some([n, 0.0, 0.0]),
            entry_neu_m: Some([n, 0.0, 80.0]),
        };
        let plans = [
            (0, &ret, home(0.0)),
            (1, &ret, home(30.0)),
            (2, &ret, home(1000.0)),
            (3, &hold, home(0.0)),
        ];
        assert_eq!(converging(&plans), vec![vec![0, 1]]);
    }

    /// ArduPlanes that entered GUIDED 40 m apart at one height would circle the same
    /// ground (60 m radii) if Skein stops; 150 m apart, or 50 m apart in height, they would not.
    #[test]
    fn ardu_planes_circling_their_entry_points_together_are_flagged() {
        let q = params(&[
            ("WP_LOITER_RAD", 60.0),
            ("FS_GCS_ENABL", 0.0),
            ("FS_LONG_ACTN", 0.0),
            ("FS_LONG_TIMEOUT", 5.0),
            ("SYSID_MYGCS", 255.0),
        ]);
        let p = loss_plan(Flavour::ArduPlane, &q, 250).unwrap();
        let entry = |n: f64, up: f64| LossPoints {
            home_neu_m: None,
            entry_neu_m: Some([n, 0.0, up]),
        };
        let plans = [
            (0, &p, entry(0.0, 80.0)),
            (1, &p, entry(40.0, 82.0)),
            (2, &p, entry(190.0, 80.0)),
            (3, &p, entry(20.0, 130.0)),
        ];
        assert_eq!(converging(&plans), vec![vec![0, 1]]);
        assert!(converging(&plans[2..]).is_empty());
    }
}
