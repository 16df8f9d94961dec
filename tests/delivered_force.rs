//! Issue #31 item 3: the law's anti-windup and its freeze of adaptation act on the force
//! the mapping delivers, not only on the force bound. A 0.3 kg airplane (PX4 SIH's
//! numbers, configs/airframes/px4-sih.toml) flying north at 11 m/s is asked to join a slot
//! 15 m to its east: the side force the law wants is beyond what 35° of bank gives
//! (W·tan 35° = 2.1 N) but inside its 10 N bound, so the box alone never says so. The aircraft gets only what
//! the mapping delivers, whatever the law believes; the law is run once seeing the box only
//! (`see_delivered_force` off, the default) and once seeing the delivery, with m̂ held
//! while ξ decays (`hold_while_xi_decays`).
//!
//! Measured here (15 m offset): seeing the box only, 190 steps clipped by the mapping were
//! "unsaturated" to the law and m̂ ran from 0.300 down to 0.108 kg; seeing the delivery, 0
//! and 0.300–0.301 kg. Not yet better: the overshoot past the slot, 5.3 m blind against
//! 9.9 m seeing (ξ carries the whole deficit, up to 30 N on a 0.3 kg aircraft). The
//! issue's "no windup" is therefore not claimed; the overshoot is printed.

use skein::control::envelope::Envelope;
use skein::control::{
    AdaptationOptions, Backstepping, BacksteppingVariant, CommonConfig, ForceBounds, Gains, Reference,
    StepInput,
};
use skein_sitl::aircraft::{acceleration_neu, Airframe, PointMassState, Vec3, WindAxes};
use skein_sitl::mapping::{AirframeLimits, FlightPath};

const MASS_KG: f64 = 0.3;
const DT_S: f64 = 0.02;
/// The slot's offset to the east, m.
const OFFSET_M: f64 = 15.0;

fn airframe() -> Airframe {
    Airframe {
        rho_kgpm3: 1.1685,
        wing_area_m2: 0.1806,
        cd0: 0.33,
        k_d: 0.046,
        k_n: 1.0,
        min_airspeed_mps: 1.0,
    }
}

fn limits() -> AirframeLimits {
    AirframeLimits {
        max_thrust_n: 6.0,
        max_bank_rad: 35f64.to_radians(),
        min_pitch_rad: -15f64.to_radians(),
        max_pitch_rad: 15f64.to_radians(),
        cl_alpha_per_rad: 4.7,
        cl_max: 1.5,
        cl0: 0.28,
        thrust_curve: None,
        min_lift_n: 0.6,
    }
}

struct Flown {
    /// m̂ over the flight, kg.
    m_hat_kg: Vec<f64>,
    /// |ξ| over the flight, N.
    xi_n: Vec<f64>,
    /// The east error (own − slot) over the flight, m.
    east_error_m: Vec<f64>,
    /// Steps on which the law believed it was unsaturated while the mapping clipped.
    unseen_clips: usize,
}

fn fly(law_sees_delivery: bool) -> Flown {
    let common = CommonConfig {
        gains: Gains {
            k1: 0.18,
            k2: 0.35,
            k3: 0.18,
            lambda: 0.005,
            per_axis: None,
        },
        bounds: ForceBounds {
            lo_n: Vec3::new(0.0, -10.0, -10.0),
            hi_n: Vec3::new(12.0, 10.0, 10.0),
        },
        airframe: airframe(),
        adaptation: AdaptationOptions {
            mass_bounds_kg: Some((0.1, 1.0)),
            hold_while_xi_decays: law_sees_delivery,
            see_delivered_force: law_sees_delivery,
            ..AdaptationOptions::default()
        },
        stall_guard_mps: None,
    };
    let mut law = Backstepping::new(common, BacksteppingVariant::Compensated, MASS_KG, Vec3::zeros());
    let mut state = PointMassState::new(Vec3::new(0.0, 0.0, 100.0), Vec3::new(11.0, 0.0, 0.0));
    let mut axes = WindAxes::default();
    let mut out = Flown {
        m_hat_kg: Vec::new(),
        xi_n: Vec::new(),
        east_error_m: Vec::new(),
        unseen_clips: 0,
    };
    for k in 0..3000 {
        let t_s = k as f64 * DT_S;
        let reference = Reference {
            pos_neu_m: Vec3::new(11.0 * t_s, OFFSET_M, 100.0),
            vel_neu_mps: Vec3::new(11.0, 0.0, 0.0),
            acc_neu_mps2: Vec3::zeros(),
        };
        let path = FlightPath::from_velocity(&state.vel_neu_mps, &axes);
        axes = path.axes;
        let envelope = Envelope {
            path,
            airframe: airframe(),
            limits: limits(),
            thrust_gain: 1.0,
        };
        let input = StepInput {
            dt_s: DT_S,
            own: state,
            reference,
            neighbours: &[],
            envelope: law_sees_delivery.then_some(&envelope),
        };
        let output = law.step(&input);
        // What the aircraft gets is what the mapping delivers, whatever the law believed.
        let (delivered, clipped) = envelope.clip(&output.applied_n, 6.0);
        if clipped && !output.saturated {
            out.unseen_clips += 1;
        }
        let lift_n = delivered.y.hypot(delivered.z);
        let drag = airframe().drag_accel_force(&state.vel_neu_mps, &Vec3::zeros(), &axes, lift_n);
        let accel = acceleration_neu(MASS_KG, &drag, &axes.to_inertial(&delivered));
        state.vel_neu_mps += accel * DT_S;
        state.pos_neu_m += state.vel_neu_mps * DT_S;
        out.m_hat_kg.push(law.mass_estimate_kg());
        out.xi_n.push(law.xi().norm());
        out.east_error_m.push(state.pos_neu_m.y - reference.pos_neu_m.y);
    }
    out
}

fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}

fn min(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::INFINITY, f64::min)
}

#[test]
fn under_sustained_bank_saturation_the_law_sees_the_delivered_force_and_m_hat_stays_put() {
    let blind = fly(false);
    let seeing = fly(true);
    eprintln!(
        "box only: m̂ {:.3}..{:.3} kg, |ξ| ≤ {:.2} N, east error {:.1}..{:.1} m, {} clips unseen; \
         delivery seen: m̂ {:.3}..{:.3} kg, |ξ| ≤ {:.2} N, east error {:.1}..{:.1} m, {} unseen",
        min(&blind.m_hat_kg),
        max(&blind.m_hat_kg),
        max(&blind.xi_n),
        min(&blind.east_error_m),
        max(&blind.east_error_m),
        blind.unseen_clips,
        min(&seeing.m_hat_kg),
        max(&seeing.m_hat_kg),
        max(&seeing.xi_n),
        min(&seeing.east_error_m),
        max(&seeing.east_error_m),
        seeing.unseen_clips,
    );
    // The case is what the issue describes: the mapping clips where the box does not.
    assert!(
        blind.unseen_clips > 100,
        "the case must saturate the bank unseen by the box"
    );
    assert!(min(&blind.m_hat_kg) < 0.5 * MASS_KG, "and m̂ must suffer for it");
    // Seeing the delivery: every clip is saturation, and m̂ stays where it was.
    assert_eq!(seeing.unseen_clips, 0);
    assert!(
        seeing.m_hat_kg.iter().all(|m| (m / MASS_KG - 1.0).abs() < 0.01),
        "m̂ {:.3}..{:.3} kg",
        min(&seeing.m_hat_kg),
        max(&seeing.m_hat_kg)
    );
    // It still joins its slot.
    let last = &seeing.east_error_m[seeing.east_error_m.len() - 250..];
    assert!(
        last.iter().all(|e| e.abs() < 0.5),
        "east error at the end {:?}",
        last.last()
    );
}
