//! Can each vehicle fly its slot with the actuators it has? A pre-flight analysis over the
//! mission, faults included, reported (in `skein check`, the summary and metrics.json) but
//! never hidden or "fixed": a mission may be infeasible on purpose.
//!
//! Along the reference p_i^d(t), the point-mass model (Eq. 1–3) needs the wind-axes force
//! whose along-track part is the thrust T = m (p̈ − ε)·v̂ + D(V, L) and whose normal part
//! is the lift L ([`FlightEnvelope::needs`](crate::control::trajectory::FlightEnvelope),
//! shared with the trajectory check at validation), with ε = [0, 0, −g] and v̂ = ṗ/‖ṗ‖.
//! The thrust available is the bound T_max scaled by the actuator effectiveness: δ_T in
//! actuator axes (βΓF), or v̂ᵀΓv̂ when Γ acts on the NEU force as printed (ΓβF, Eq. 25 —
//! the first column of β is v̂). Lift is limited by the bound on L sin φ and L cos φ and
//! by C_L,max.

use skein_sitl::aircraft::FaultPlacement;

use super::Scenario;

/// Analysis step, s.
pub(super) const STEP_S: f64 = 0.1;
/// Shortfalls below this are rounding, not findings, N.
const SLACK_N: f64 = 0.5;

/// The first shortfall of one vehicle.
struct Shortfall {
    from_s: f64,
    until_s: f64,
    text: String,
}

/// One finding per vehicle that cannot fly its slot at some point of the mission.
pub(super) fn findings(s: &Scenario) -> Vec<String> {
    let bounds = s.bounds();
    let t_max = bounds.hi_n.x;
    let lift_bound = bounds
        .hi_n
        .y
        .min(-bounds.lo_n.y)
        .hypot(bounds.hi_n.z.min(-bounds.lo_n.z));
    let a = &s.plant.airframe;
    let envelope = s.flight_envelope();
    let steps = (s.duration_s / STEP_S).round() as usize;
    let mut out = Vec::new();
    for (k, v) in s.vehicles.iter().enumerate() {
        let effectiveness = s.plant.effectiveness.bind_vehicle(k + 1);
        let mut found: Option<Shortfall> = None;
        for step in 0..=steps {
            let t = step as f64 * STEP_S;
            let r = s.plan.reference(k, t);
            let speed = r.vel_neu_mps.norm();
            if speed < 1e-3 {
                continue;
            }
            let along = r.vel_neu_mps / speed;
            // Eq. (3) inverted along the reference: the same needs the trajectory check uses.
            let needs = envelope.needs(&r, v.mass_kg);
            let (thrust_n, lift_n) = (needs.force_wind_n.x, needs.lift_n.abs());
            let g = effectiveness.eval(t);
            let fraction = match s.plant.placement {
                FaultPlacement::Actuator => g.x,
                FaultPlacement::Paper => along.component_mul(&along).dot(&g),
            };
            let available_n = t_max * fraction;
            let q_s = 0.5 * a.rho_kgpm3 * speed * speed * a.wing_area_m2;
            let lift_max = lift_bound.min(q_s * s.attitude_limits.cl_max);
            let problem = if thrust_n > available_n + SLACK_N {
                Some(format!(
                    "needs {thrust_n:.0} N of thrust at {speed:.1} m/s, but {} leaves {available_n:.0} N of {t_max:.0} N",
                    if fraction < 1.0 {
                        format!("its thrust effectiveness {fraction:.2}")
                    } else {
                        "the thrust bound".to_string()
                    }
                ))
            } else if lift_n > lift_max + SLACK_N {
                Some(format!(
                    "needs {lift_n:.0} N of lift at {speed:.1} m/s, but at most {lift_max:.0} N is available"
                ))
            } else {
                None
            };
            match (&mut found, problem) {
                (None, Some(text)) => {
                    found = Some(Shortfall {
                        from_s: t,
                        until_s: t,
                        text,
                    })
                }
                (Some(f), Some(_)) => f.until_s = t,
                _ => {}
            }
        }
        if let Some(f) = found {
            let until = if f.until_s + STEP_S > s.duration_s {
                "to the end".to_string()
            } else {
                format!("until t = {:.1} s", f.until_s)
            };
            out.push(format!(
                "vehicle {} cannot fly its slot from t = {:.1} s {until}: it {}",
                k + 1,
                f.from_s,
                f.text
            ));
        }
    }
    out
}
