//! Human-readable text: how a run went.

use std::fmt::Write;

use crate::report::metrics::Metrics;

fn opt_s(x: Option<f64>) -> String {
    x.map_or("never".to_string(), |v| format!("{v:.2} s"))
}

/// A short summary of a finished run.
pub fn sim_summary(m: &Metrics, wall_s: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} — {} — {} vehicles, {:.1} s simulated in {:.3} s",
        m.scenario, m.controller, m.vehicles, m.duration_s, wall_s
    );
    let mu2 = |x: Option<f64>| x.map_or("n/a".to_string(), |v| format!("{v:.4} m"));
    // A live run in which no vehicle flew the mission has no μ1: not measured, not NaN.
    if m.mu1_initial_m.is_finite() && m.mu1_final_m.is_finite() {
        let _ = writeln!(
            s,
            "  μ1: {:.2} m → {:.4} m   (< 1 m after {}, < 0.1 m after {})",
            m.mu1_initial_m,
            m.mu1_final_m,
            opt_s(m.mu1_settle_1m_s),
            opt_s(m.mu1_settle_0p1m_s)
        );
    } else {
        let _ = writeln!(s, "  μ1: not measured (no vehicle flew the mission)");
    }
    if m.mu2_final_m.is_some() {
        let _ = writeln!(
            s,
            "  μ2: {}   (< 1 m after {}, < 0.1 m after {})",
            mu2(m.mu2_final_m),
            opt_s(m.mu2_settle_1m_s),
            opt_s(m.mu2_settle_0p1m_s)
        );
    }
    // Undefined when no graph edge is left between vehicles still in the formation.
    let measured = m.mu1_final_m.is_finite();
    let metres = |x: f64| {
        if !measured {
            "not measured".to_string()
        } else if x.is_finite() {
            format!("{x:.4} m")
        } else {
            "none (no edge left between members)".to_string()
        }
    };
    let _ = writeln!(
        s,
        "  formation error: {} final, {} mean",
        metres(m.formation_error_final_m),
        metres(m.formation_error_m)
    );
    let f = m.max_abs_force_n;
    let _ = writeln!(
        s,
        "  max |F|: [{:.1}, {:.1}, {:.1}] N (bound [{:.0}, {:.0}, {:.0}]); saturated until {}",
        f[0],
        f[1],
        f[2],
        m.force_bound_n[0],
        m.force_bound_n[1],
        m.force_bound_n[2],
        opt_s(m.saturated_until_s)
    );
    // `skein fly` has no true speeds: nothing was measured, which is not +∞.
    if m.min_speed_mps.is_finite() {
        let _ = writeln!(s, "  min speed {:.2} m/s", m.min_speed_mps);
    } else {
        let _ = writeln!(s, "  min speed not measured");
    }
    if let Some(sep) = &m.separation {
        s.push_str(&separation(sep));
    }
    if let Some(reason) = &m.divergence_reason {
        let _ = writeln!(s, "  DIVERGED: {reason}");
    }
    s
}

/// The safety filter's lines: the closest approach against D_s, then each vehicle it acted
/// on (how long, how much, how often it fell back).
fn separation(sep: &crate::report::separation::SeparationReport) -> String {
    let mut s = String::new();
    let state = if sep.filter_enabled { "on" } else { "OFF" };
    match (sep.closest_m, sep.closest_pair, sep.closest_t_s) {
        (Some(d), Some([a, b]), Some(t)) => {
            let _ = writeln!(
                s,
                "  separation (filter {state}, D_s = {} m): closest {d:.2} m, vehicles {a} and {b} at {t:.2} s",
                sep.min_separation_m
            );
        }
        _ => {
            let _ = writeln!(
                s,
                "  separation (filter {state}, D_s = {} m): no pair flew",
                sep.min_separation_m
            );
        }
    }
    for v in sep.vehicles.iter().filter(|v| v.active_steps > 0) {
        let _ = writeln!(
            s,
            "    vehicle {}: filter acted {:.2} s ({} of {} steps, {:.2}–{:.2} s), moved F by {:.1} N mean, {:.1} N at most{}",
            v.vehicle,
            v.active_s,
            v.active_steps,
            v.steps,
            v.first_active_s.unwrap_or(f64::NAN),
            v.last_active_s.unwrap_or(f64::NAN),
            v.mean_change_n,
            v.max_change_n,
            if v.infeasible_steps > 0 {
                format!("; no feasible force in {} steps (turned away)", v.infeasible_steps)
            } else {
                String::new()
            }
        );
    }
    s
}

/// The expectations, one per line, with what was measured; the feasibility findings.
pub fn expectations(m: &Metrics) -> String {
    let mut s = String::new();
    for f in &m.infeasible {
        let _ = writeln!(s, "  INFEASIBLE: {f}");
    }
    for e in &m.expectations {
        let verdict = if e.passed { "pass" } else { "FAIL" };
        if e.detail.is_empty() {
            let _ = writeln!(s, "  [{verdict}] {}", e.text);
        } else {
            let _ = writeln!(s, "  [{verdict}] {}: {}", e.text, e.detail);
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::metrics::MetricsRecorder;

    /// A flight with no true speeds (`skein fly`) says so, not "inf m/s".
    #[test]
    fn an_unmeasured_speed_is_not_infinite() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper-backstepping.toml");
        let s = crate::scenario::load(&path).unwrap();
        let mut m = MetricsRecorder::default().finish(s.run_header(1.0, 0), None);
        assert!(m.min_speed_mps.is_infinite());
        let text = sim_summary(&m, 1.0);
        assert!(text.contains("min speed not measured"), "{text}");
        assert!(!text.contains("inf"), "{text}");
        m.min_speed_mps = 12.345;
        assert!(sim_summary(&m, 1.0).contains("min speed 12.35 m/s"));
    }
}
