//! The paper's profiles (Section IV) and a few useful variants, as expression texts.

/// Actuator-effectiveness presets: (name, [δ⁽¹⁾, δ⁽²⁾, δ⁽³⁾], what it is).
pub const EFFECTIVENESS: &[(&str, [&str; 3], &str)] = &[
    ("none", ["1", "1", "1"], "healthy actuators, Γ = I"),
    (
        "paper",
        [
            "if(t <= 10, 1, 1 - 0.1*(i+1)*exp(-(t-10)))",
            "if(t <= 15, 1, 1 - 0.1*exp(-0.5*i*(t-15)))",
            "if(t <= 20, 1, 1 - 0.05*(i+2)*exp(-0.2*i*(t-20)))",
        ],
        "as printed in Section IV: a sudden partial loss that heals within seconds",
    ),
    (
        "paper-lasting",
        [
            "if(t <= 10, 1, 1 - 0.1*(i+1)*(1 - exp(-(t-10))))",
            "if(t <= 15, 1, 1 - 0.1*(1 - exp(-0.5*i*(t-15))))",
            "if(t <= 20, 1, 1 - 0.05*(i+2)*(1 - exp(-0.2*i*(t-20))))",
        ],
        "the printed magnitudes as a loss that builds up and lasts (erratum E9)",
    ),
];

/// Disturbance presets d_i(t), N.
pub const DISTURBANCE: &[(&str, [&str; 3], &str)] = &[
    ("none", ["0", "0", "0"], "no disturbance"),
    (
        "paper",
        [
            "(i+1)*cos(0.1*t) + 2*i*sin(0.2*t)",
            "2*i*cos(0.2*t) + 3*i",
            "(i-3)*sin(0.1*t) - 2*i",
        ],
        "as printed in Section IV",
    ),
];

/// Gust presets V_w(t), NEU m/s.
pub const GUST: &[(&str, [&str; 3], &str)] = &[("none", ["0", "0", "0"], "still air")];

/// Looks up `name` in `table`.
pub fn find(table: &[(&str, [&str; 3], &str)], name: &str) -> Option<[String; 3]> {
    table
        .iter()
        .find(|(n, _, _)| *n == name)
        .map(|(_, exprs, _)| exprs.map(str::to_string))
}

/// The names in `table`, for error messages.
pub fn names(table: &[(&'static str, [&'static str; 3], &'static str)]) -> Vec<&'static str> {
    table.iter().map(|(n, _, _)| *n).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::VectorProfile;

    #[test]
    fn every_preset_compiles() {
        for table in [EFFECTIVENESS, DISTURBANCE, GUST] {
            for (name, _, _) in table {
                VectorProfile::parse(&find(table, name).unwrap()).unwrap();
            }
        }
    }

    #[test]
    fn paper_faults_match_the_printed_formulas() {
        let p = VectorProfile::parse(&find(EFFECTIVENESS, "paper").unwrap()).unwrap();
        for i in 1..=4usize {
            let b = p.bind_vehicle(i);
            let fi = i as f64;
            for t in [0.0, 9.99, 10.5, 16.0, 25.0, 60.0] {
                let g = b.eval(t);
                let d1 = if t <= 10.0 {
                    1.0
                } else {
                    1.0 - 0.1 * (fi + 1.0) * (-(t - 10.0)).exp()
                };
                let d2 = if t <= 15.0 {
                    1.0
                } else {
                    1.0 - 0.1 * (-0.5 * fi * (t - 15.0)).exp()
                };
                let d3 = if t <= 20.0 {
                    1.0
                } else {
                    1.0 - 0.05 * (fi + 2.0) * (-0.2 * fi * (t - 20.0)).exp()
                };
                assert!((g.x - d1).abs() < 1e-12 && (g.y - d2).abs() < 1e-12 && (g.z - d3).abs() < 1e-12);
                // Γ satisfies 0 < τ ≤ δ ≤ 1.
                assert!(g.min() > 0.0 && g.max() <= 1.0);
            }
        }
    }
}
