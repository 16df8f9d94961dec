//! The Lyapunov functions the laws are built on, for tests and diagnostics.
//!
//! V1 (Eq. 16) = ½Σ e_i1ᵀe_i1 + ¼ΣΣ c_ij |e_i1 − e_j1|²,
//! V2 (Eq. 22) = ½Σ m_i zᵢᵀzᵢ + V1 + Σ m̃_i²/(2λ_i), with z the compensated error s for (20)
//! and z2 for (26). Evaluating it needs the true masses, so only a simulator can.

use super::{Graph, Vec3};

/// V1 of Eq. (16).
pub fn v1(graph: &Graph, e1_m: &[Vec3]) -> f64 {
    let own: f64 = e1_m.iter().map(|e| 0.5 * e.norm_squared()).sum();
    // ¼ΣΣ over ordered pairs = ½Σ over undirected edges.
    let pairs: f64 = graph
        .edges()
        .map(|(i, j, w)| 0.5 * w * (e1_m[i] - e1_m[j]).norm_squared())
        .sum();
    own + pairs
}

/// One vehicle's term of V2 beyond V1: ½ m zᵀz + m̃²/(2λ).
pub fn v2_vehicle_term(mass_kg: f64, mass_estimate_kg: f64, lambda: f64, z: &Vec3) -> f64 {
    let m_tilde = mass_kg - mass_estimate_kg;
    0.5 * mass_kg * z.norm_squared() + m_tilde * m_tilde / (2.0 * lambda)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn v1_pair_term_equals_quarter_double_sum() {
        let g = Graph::ring(5, 0.7);
        let e: Vec<Vec3> = (0..5)
            .map(|k| Vec3::new(k as f64, 1.0 - k as f64, 0.5 * k as f64))
            .collect();
        let mut double = 0.0;
        for i in 0..5 {
            for j in 0..5 {
                double += 0.25 * g.weight(i, j) * (e[i] - e[j]).norm_squared();
            }
        }
        let own: f64 = e.iter().map(|x| 0.5 * x.norm_squared()).sum();
        assert!((v1(&g, &e) - own - double).abs() < 1e-12);
    }
}
