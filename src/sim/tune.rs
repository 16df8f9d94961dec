//! `skein tune` (issue #15): gains and graph weights for an airframe's authority, chosen
//! by rehearsal.
//!
//! The law's speed-loop gains (k2, k3 and the mass-adaptation λ) and every graph weight
//! are scaled down together on a grid, and k1 with them on a second grid; each candidate
//! is flown headless on the scenario's own plant (the airframe plant too) and judged by
//! the rehearsal ([`super::rehearsal`]). The proposal is the candidate that passes the
//! rehearsal and brings μ1 below 1 m soonest; a tie goes to the larger gains. Scaling
//! down only: the question is what the airframe can follow, and the scenario's own values
//! are the upper end.
//!
//! For controller (20) a second pass gives the thrust axis its own authority: the best
//! [`AXIS_PASS_TOP`] candidates of the first are flown again with k2 and k3 on the thrust
//! axis scaled by each of [`THRUST_AXIS_SCALES`] (an aircraft has far less acceleration
//! along its path than across it), proposed as `k2_axes` and `k3_axes`.
//!
//! On the airframe plant every candidate that passes is also flown with the engine
//! [`ENGINE_LAG_MARGIN`] times slower than calibrated, and those that pass that rehearsal
//! too rank first; when none does, the best is still proposed, with a warning. A real
//! engine is seldom the one first-order lag the calibration fits (see
//! [`ENGINE_LAG_MARGIN`]).

pub use super::rehearsal::ENGINE_LAG_MARGIN;
use super::rehearsal::{rehearse, with_slower_engine, Rehearsal, SlowEngine};
use crate::control::factory::LawConfig;
use crate::control::{AxisGains, Gains, Graph, Vec3};
use crate::scenario::Scenario;

/// Scales of (k2, k3, λ), of the graph weights, and of k1.
pub const GAIN_SCALES: [f64; 5] = [1.0, 0.5, 0.25, 0.125, 0.0625];
pub const WEIGHT_SCALES: [f64; 5] = [1.0, 0.5, 0.2, 0.1, 0.05];
pub const K1_SCALES: [f64; 2] = [1.0, 0.6];
/// The thrust axis's k2 and k3 against the other two, in the second pass.
pub const THRUST_AXIS_SCALES: [f64; 2] = [0.5, 0.25];
/// How many of the first pass's best the second pass refines.
pub const AXIS_PASS_TOP: usize = 5;

/// One candidate and how it flew.
#[derive(Debug, Clone)]
pub struct Candidate {
    pub gain_scale: f64,
    pub weight_scale: f64,
    pub k1_scale: f64,
    /// The thrust axis's k2 and k3 against the others (1: the scalars).
    pub thrust_axis_scale: f64,
    pub gains: Gains,
    pub graph: Graph,
    pub rehearsal: Rehearsal,
    /// With the engine [`ENGINE_LAG_MARGIN`] times slower (`None`: no airframe plant, or
    /// not flown because the flight as calibrated failed).
    pub slow_engine: Option<SlowEngine>,
}

impl Candidate {
    /// It passes the rehearsal, with the engine as calibrated.
    pub fn passes(&self) -> bool {
        self.rehearsal.settles()
    }

    /// It also passes with the engine [`ENGINE_LAG_MARGIN`] times slower (or there is no
    /// engine lag to vary).
    pub fn robust(&self) -> bool {
        self.slow_engine
            .as_ref()
            .is_none_or(|slow| slow.rehearsal.settles())
    }

    /// Why it passes or not, in a phrase.
    pub fn verdict(&self) -> String {
        if !self.passes() {
            let why = self.rehearsal.problems.first();
            return format!("refused: {}", why.map_or("μ1 never below 1 m", |p| p.as_str()));
        }
        match &self.slow_engine {
            None => "passes the rehearsal".into(),
            Some(slow) if slow.rehearsal.settles() => {
                format!("passes the rehearsal, and with the engine {ENGINE_LAG_MARGIN}× slower")
            }
            Some(slow) => format!(
                "passes the rehearsal, but not with the engine {ENGINE_LAG_MARGIN}× slower (μ1 ends at {:.2} m)",
                slow.rehearsal.mu1_final_m
            ),
        }
    }

    /// The config lines to paste into the scenario.
    pub fn config_lines(&self) -> String {
        let g = self.gains;
        let mut s = format!(
            "[controller]\nk1 = {}\nk2 = {}\nk3 = {}\nlambda = {}\n",
            round(g.k1),
            round(g.k2),
            round(g.k3),
            round(g.lambda)
        );
        if let Some(a) = &g.per_axis {
            let axes = |v: &crate::control::Vec3| format!("[{}, {}, {}]", round(v.x), round(v.y), round(v.z));
            s.push_str(&format!(
                "k2_axes = {}     # thrust, lateral, vertical\nk3_axes = {}\n",
                axes(&a.k2_wind),
                axes(&a.k3_wind)
            ));
        }
        s.push_str("\n[graph]\n");
        let n = self.graph.len();
        if n <= 16 {
            s.push_str("weights = [\n");
            for i in 0..n {
                let row: Vec<String> = (0..n)
                    .map(|j| format!("{}", round(self.graph.weight(i, j))))
                    .collect();
                s.push_str(&format!("  [{}],\n", row.join(", ")));
            }
            s.push_str("]\n");
        } else {
            s.push_str(&format!("# every graph weight × {}\n", self.weight_scale));
        }
        s
    }
}

/// Four significant figures, for config lines.
fn round(x: f64) -> f64 {
    if x == 0.0 {
        return 0.0;
    }
    let p = 10f64.powi(3 - x.abs().log10().floor() as i32);
    (x * p).round() / p
}

/// Every candidate, flown; the best first (see the module doc).
pub fn tune(s: &Scenario) -> Vec<Candidate> {
    let base = s.gains();
    let mut out = Vec::new();
    for &k1_scale in &K1_SCALES {
        for &gain_scale in &GAIN_SCALES {
            for &weight_scale in &WEIGHT_SCALES {
                let gains = Gains {
                    k1: base.k1 * k1_scale,
                    k2: base.k2 * gain_scale,
                    k3: base.k3 * gain_scale,
                    lambda: base.lambda * gain_scale,
                    per_axis: base.per_axis.map(|a| AxisGains {
                        k2_wind: a.k2_wind * gain_scale,
                        k3_wind: a.k3_wind * gain_scale,
                    }),
                };
                out.push(fly(s, gains, (gain_scale, weight_scale, k1_scale, 1.0)));
            }
        }
    }
    if matches!(s.controller.law, LawConfig::Backstepping { .. }) {
        // The seeds are the best as calibrated: the thrust-axis cut is what can make a
        // candidate that cycles with a slower engine robust.
        out.sort_by(nominal_order);
        let refined: Vec<Candidate> = out
            .iter()
            .take(AXIS_PASS_TOP)
            .flat_map(|c| {
                THRUST_AXIS_SCALES.iter().map(move |&t| {
                    let g = c.gains;
                    let along = |k: f64, v: Option<Vec3>| {
                        let v = v.unwrap_or(Vec3::repeat(k));
                        Vec3::new(v.x * t, v.y, v.z)
                    };
                    let per_axis = AxisGains {
                        k2_wind: along(g.k2, g.per_axis.map(|a| a.k2_wind)),
                        k3_wind: along(g.k3, g.per_axis.map(|a| a.k3_wind)),
                    };
                    let gains = Gains {
                        per_axis: Some(per_axis),
                        ..g
                    };
                    (gains, (c.gain_scale, c.weight_scale, c.k1_scale, t))
                })
            })
            .collect::<Vec<_>>()
            .into_iter()
            .map(|(gains, scales)| fly(s, gains, scales))
            .collect();
        out.extend(refined);
    }
    rank(&mut out);
    out
}

/// Flies `s` with `gains` and every graph weight × `weight_scale`.
fn fly(
    s: &Scenario,
    gains: Gains,
    (gain_scale, weight_scale, k1_scale, thrust_axis_scale): (f64, f64, f64, f64),
) -> Candidate {
    let mut c = s.clone();
    c.controller.common.gains = gains;
    let n = s.graph.len();
    let rows: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..n).map(|j| s.graph.weight(i, j) * weight_scale).collect())
        .collect();
    c.graph = Graph::from_matrix(&rows, n).expect("scaled weights stay symmetric and non-negative");
    let mut candidate = Candidate {
        gain_scale,
        weight_scale,
        k1_scale,
        thrust_axis_scale,
        gains,
        graph: c.graph.clone(),
        rehearsal: rehearse(&c),
        slow_engine: None,
    };
    if candidate.passes() {
        candidate.slow_engine = with_slower_engine(&c);
    }
    candidate
}

/// Passing first, robust to a slower engine first among those, then as
/// [`nominal_order`].
fn rank(out: &mut [Candidate]) {
    out.sort_by(|a, b| {
        b.passes()
            .cmp(&a.passes())
            .then(b.robust().cmp(&a.robust()))
            .then_with(|| nominal_order(a, b))
    });
}

/// Passing first, then the soonest μ1 < 1 m, the smallest final μ1, the larger gains.
fn nominal_order(a: &Candidate, b: &Candidate) -> std::cmp::Ordering {
    b.passes()
        .cmp(&a.passes())
        .then(
            a.rehearsal
                .mu1_settle_1m_s
                .unwrap_or(f64::INFINITY)
                .total_cmp(&b.rehearsal.mu1_settle_1m_s.unwrap_or(f64::INFINITY)),
        )
        .then(a.rehearsal.mu1_final_m.total_cmp(&b.rehearsal.mu1_final_m))
        .then(b.gain_scale.total_cmp(&a.gain_scale))
        .then(b.thrust_axis_scale.total_cmp(&a.thrust_axis_scale))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against what JSBSim's Cessna 172P showed (light-aircraft.toml's gains held its
    /// throttle in a limit cycle; the gains tune proposed for it flew it). On the c172p's
    /// two-stage engine (`jsbsim-c172.toml`'s plant) the rehearsal refuses the first as a
    /// limit cycle and passes the second, also with the engine slower. On the one-lag
    /// light aircraft the first pass as calibrated, and the margin catches them.
    #[test]
    fn the_rehearsal_and_the_margin_refuse_what_cycled_on_a_real_engine() {
        let load = |f: &str| {
            let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(f);
            crate::scenario::load(&path).unwrap()
        };
        let c172 = load("configs/airframes/jsbsim-c172.toml");
        let tuned = fly(&c172, c172.gains(), (1.0, 1.0, 1.0, 1.0));
        assert!(
            tuned.passes() && tuned.robust(),
            "{:?} {:?}",
            tuned.rehearsal.problems,
            tuned.slow_engine
        );
        let light_aircraft_gains = Gains {
            k1: 0.3,
            ..c172.gains()
        };
        let cycled = fly(&c172, light_aircraft_gains, (1.0, 20.0, 1.0, 1.0));
        let problems = cycled.rehearsal.problems.join("\n");
        assert!(
            problems.contains("a limit cycle on the thrust axis"),
            "{problems}"
        );
        let light = load("configs/airframes/light-aircraft.toml");
        let one_lag = fly(&light, light.gains(), (1.0, 1.0, 1.0, 1.0));
        assert!(one_lag.passes(), "{:?}", one_lag.rehearsal.problems);
        let slow = one_lag
            .slow_engine
            .as_ref()
            .expect("flown with the slower engine");
        let mu1_m = slow.rehearsal.mu1_final_m;
        assert!(!slow.rehearsal.settles() && mu1_m > 1.0, "μ1 {mu1_m} m");
        assert!(one_lag.verdict().contains("but not with the engine 1.5× slower"));
    }
}
