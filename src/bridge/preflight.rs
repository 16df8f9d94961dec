//! The check before flight: are the gains, the control rate, the masses and the inner-loop
//! lag compatible? A sampled controller whose velocity loop gain k3·dt/m̂ is too large, or
//! whose lag eats its phase margin, diverges (PAPER.md, "Sampled data").
//!
//! The limits are conservative edges of that study, with m̂_min the smallest initial mass
//! estimate m̂_i(0) (the gain the flight starts with):
//! - **rate**: k3·dt/m̂_min ≤ 1 (PAPER.md: the paper's k3 = 150 is stable at ≥ 100 Hz, and
//!   diverges at 50 Hz, where this is 1.67);
//! - **lag**: k3·(τ + d)/m̂_min ≤ 1.25, with τ the inner-loop lag and d the link latency
//!   (PAPER.md: k3 = 4 tolerates about 0.4 s and k3 = 8 about 0.28 s at the paper's masses);
//! - **stream**: at least 5 Hz of telemetry, so that setpoints keep PX4's ≥ 2 Hz with margin.

use crate::scenario::Scenario;

pub const RATE_LIMIT: f64 = 1.0;
pub const LAG_LIMIT: f64 = 1.25;
pub const MIN_RATE_HZ: f64 = 5.0;

/// What the check found; empty means fit to fly.
pub fn check(s: &Scenario, latency_s: f64) -> Vec<String> {
    let mut problems = Vec::new();
    let k3 = s.gains().k3;
    let rate = s.sitl.telemetry_rate_hz;
    let dt = 1.0 / rate;
    let m_min = s
        .vehicles
        .iter()
        .map(|v| v.mass_estimate_kg)
        .fold(f64::INFINITY, f64::min);
    if rate < MIN_RATE_HZ {
        problems.push(format!(
            "telemetry at {rate} Hz is below {MIN_RATE_HZ} Hz: setpoints could not keep PX4's ≥ 2 Hz stream"
        ));
    }
    let g = k3 * dt / m_min;
    if g > RATE_LIMIT {
        problems.push(format!(
            "k3·dt/m̂ = {k3}·{dt:.4}/{m_min} = {g:.2} exceeds {RATE_LIMIT}: controller steps at {rate} Hz are too \
             coarse for k3 = {k3} (raise sitl.telemetry_rate_hz to ≥ {:.0} Hz or lower k3 to ≤ {:.2})",
            k3 / (RATE_LIMIT * m_min),
            RATE_LIMIT * m_min / dt
        ));
    }
    let lag = s.sitl.inner_loop_tau_s + latency_s;
    let l = k3 * lag / m_min;
    if l > LAG_LIMIT {
        problems.push(format!(
            "k3·(τ + d)/m̂ = {k3}·{lag:.3}/{m_min} = {l:.2} exceeds {LAG_LIMIT}: {:.0} ms of inner-loop lag and \
             latency is too much for k3 = {k3} (lower k3 to ≤ {:.2})",
            lag * 1e3,
            LAG_LIMIT * m_min / lag
        ));
    }
    problems
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper(rate: f64, tau: f64) -> Scenario {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/configs/paper-backstepping.toml"
        ))
        .unwrap()
        .replace(
            "telemetry_rate_hz = 250.0",
            &format!("telemetry_rate_hz = {rate}\ninner_loop_tau_s = {tau}"),
        );
        crate::scenario::parse(&text, "paper").unwrap()
    }

    #[test]
    fn the_paper_gains_fly_at_250_hz_but_not_at_50() {
        assert!(check(&paper(250.0, 0.0), 0.001).is_empty());
        let p = check(&paper(50.0, 0.0), 0.0);
        assert_eq!(p.len(), 1, "{p:?}");
        assert!(p[0].contains("k3·dt/m̂"), "{}", p[0]);
        // And a tenth of a second of lag is far too much for k3 = 150.
        assert!(check(&paper(250.0, 0.1), 0.0).iter().any(|x| x.contains("lag")));
    }
}
