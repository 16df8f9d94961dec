//! Human-readable text: what a scenario would run (`skein check`) and how a run went.

use std::fmt::Write;

use crate::report::metrics::Metrics;
use crate::scenario::{LawConfig, Scenario};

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
    let _ = writeln!(
        s,
        "  μ1: {:.2} m → {:.4} m   (< 1 m after {}, < 0.1 m after {})",
        m.mu1_initial_m,
        m.mu1_final_m,
        opt_s(m.mu1_settle_1m_s),
        opt_s(m.mu1_settle_0p1m_s)
    );
    if m.mu2_final_m.is_some() {
        let _ = writeln!(
            s,
            "  μ2: {}   (< 1 m after {}, < 0.1 m after {})",
            mu2(m.mu2_final_m),
            opt_s(m.mu2_settle_1m_s),
            opt_s(m.mu2_settle_0p1m_s)
        );
    }
    let _ = writeln!(
        s,
        "  formation error: {:.4} m final, {:.4} m mean",
        m.formation_error_final_m, m.formation_error_m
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
    if let Some(reason) = &m.divergence_reason {
        let _ = writeln!(s, "  DIVERGED: {reason}");
    }
    s
}

/// What `skein check` prints.
pub fn describe(sc: &Scenario) -> String {
    let mut s = String::new();
    let c = &sc.controller;
    let g = c.common.gains;
    let _ = writeln!(s, "scenario {} ({})", sc.name, sc.source);
    if !sc.description.is_empty() {
        let _ = writeln!(s, "  {}", sc.description);
    }
    let _ = writeln!(
        s,
        "  {:.1} s, plant {} Hz, control {} Hz, trace {} Hz, seed {}",
        sc.duration_s, sc.plant_rate_hz, sc.control_rate_hz, sc.trace_rate_hz, sc.seed
    );
    let _ = writeln!(s, "  trajectory: {:?}", sc.trajectory);
    let _ = writeln!(
        s,
        "  controller: {}; k1 = {}, k2 = {}, k3 = {}, λ = {}",
        c.kind_name(),
        g.k1,
        g.k2,
        g.k3,
        g.lambda
    );
    match &c.law {
        LawConfig::Backstepping { xi0_n, .. } => {
            let _ = writeln!(s, "    ξ(0) = [{}, {}, {}]", xi0_n.x, xi0_n.y, xi0_n.z);
        }
        LawConfig::FaultTolerant { options, theta0_n } => {
            let _ = writeln!(
                s,
                "    γ = [{}, {}, {}], κ = {}, sign {:?}, θ̂(0) = [{}, {}, {}]",
                options.gamma.x,
                options.gamma.y,
                options.gamma.z,
                options.kappa,
                options.sign,
                theta0_n.x,
                theta0_n.y,
                theta0_n.z
            );
        }
    }
    let a = c.common.adaptation;
    let _ = writeln!(
        s,
        "    m̂ projection {:?}, freeze while saturated {}, leakage σ {}, dead zone {} m/s, stall guard {:?}",
        a.mass_bounds_kg,
        a.freeze_while_saturated,
        a.leakage_sigma,
        a.dead_zone_mps,
        c.common.stall_guard_mps
    );
    let b = c.common.bounds;
    let _ = writeln!(
        s,
        "  limits: F ∈ [{}, {}] × [{}, {}] × [{}, {}] N",
        b.lo_n.x, b.hi_n.x, b.lo_n.y, b.hi_n.y, b.lo_n.z, b.hi_n.z
    );
    let edges: Vec<String> = sc
        .graph
        .edges()
        .map(|(i, j, w)| format!("{}–{} ({w})", i + 1, j + 1))
        .collect();
    let _ = writeln!(
        s,
        "  graph: {} edges: {}; information exchange {}",
        edges.len(),
        edges.join(", "),
        if c.information_exchange {
            "on"
        } else {
            "off (c_ij = 0)"
        }
    );
    let p = &sc.plant;
    let _ = writeln!(
        s,
        "  plant: fault placement {:?}; noise σ = {} m, {} m/s",
        p.placement, p.pos_sigma_m, p.vel_sigma_mps
    );
    let _ = writeln!(s, "    effectiveness δ(t, i) = {:?}", p.effectiveness.texts());
    let _ = writeln!(s, "    disturbance d(t, i) = {:?} N", p.disturbance_n.texts());
    let _ = writeln!(s, "    gust V_w(t, i) = {:?} m/s", p.gust_neu_mps.texts());
    for (k, v) in sc.vehicles.iter().enumerate() {
        let (pp, vv, o) = (v.initial.pos_neu_m, v.initial.vel_neu_mps, sc.offsets_m[k]);
        let _ = writeln!(s, "  vehicle {}: m = {} kg, m̂(0) = {} kg, p(0) = [{:.1}, {:.1}, {:.1}], v(0) = [{:.2}, {:.2}, {:.2}], offset [{:.2}, {:.2}, {:.2}]", k + 1, v.mass_kg, v.mass_estimate_kg, pp.x, pp.y, pp.z, vv.x, vv.y, vv.z, o.x, o.y, o.z);
    }
    let dt = 1.0 / sc.control_rate_hz;
    let m_min = sc
        .vehicles
        .iter()
        .map(|v| v.mass_estimate_kg)
        .fold(f64::INFINITY, f64::min);
    let _ = writeln!(
        s,
        "  discrete gain k3·dt/m̂ = {:.3} (Euler stability needs < 2)",
        g.k3 * dt / m_min
    );
    if !sc.events.is_empty() {
        let _ = writeln!(s, "  events:");
        for e in &sc.events {
            let end = e.end_s.map(|t| format!(" → {t:.2} s")).unwrap_or_default();
            let _ = writeln!(s, "    {:>8.2} s{end}  {} ({})", e.at_s, e.label(), e.kind);
        }
    }
    if !sc.expects.is_empty() {
        let _ = writeln!(s, "  expectations: {}", sc.expects.len());
    }
    if sc.infeasible.is_empty() {
        let _ = writeln!(s, "  feasibility: every vehicle can fly its slot throughout");
    } else {
        for f in &sc.infeasible {
            let _ = writeln!(s, "  INFEASIBLE: {f}");
        }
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
