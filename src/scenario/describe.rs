//! What `skein check` prints: the scenario as it will run, after validation.

use std::fmt::Write;

use super::{LawConfig, Scenario};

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
        "    m̂ projection {:?}, freeze while saturated {} (held while ξ decays {}, on the delivered force {}), leakage σ {}, dead zone {} m/s, stall guard {:?}",
        a.mass_bounds_kg,
        a.freeze_while_saturated,
        a.hold_while_xi_decays,
        a.see_delivered_force,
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
