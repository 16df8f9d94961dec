//! The per-vehicle controller trace: at the trace rate, per vehicle, e1, e2, z (s or z2), ξ,
//! m̂, θ̂, D̂, the designed f and the applied F, plus the true position for top views.

use std::io::Write;
use std::path::Path;

use crate::control::{ControlOutput, Estimates, Vec3};

/// Per-vehicle column names, in order.
pub const VEHICLE_COLUMNS: [&str; 26] = [
    "e1_x_m",
    "e1_y_m",
    "e1_z_m",
    "e2_x_mps",
    "e2_y_mps",
    "e2_z_mps",
    "z_x_mps",
    "z_y_mps",
    "z_z_mps",
    "xi_x_n",
    "xi_y_n",
    "xi_z_n",
    "m_hat_kg",
    "theta_x_n",
    "theta_y_n",
    "theta_z_n",
    "d_hat_n",
    "f_t_n",
    "f_ls_n",
    "f_lc_n",
    "force_t_n",
    "force_ls_n",
    "force_lc_n",
    "pos_x_m",
    "pos_y_m",
    "pos_z_m",
];

/// Column offsets within a vehicle's block.
pub mod col {
    pub const E1: usize = 0;
    pub const E2: usize = 3;
    pub const Z: usize = 6;
    pub const XI: usize = 9;
    pub const M_HAT: usize = 12;
    pub const THETA: usize = 13;
    pub const D_HAT: usize = 16;
    pub const DESIGNED: usize = 17;
    pub const APPLIED: usize = 20;
    pub const POS: usize = 23;
}

/// Rows of f64: time, then `VEHICLE_COLUMNS` for each vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    vehicles: usize,
    pub times_s: Vec<f64>,
    values: Vec<f64>,
}

impl Trace {
    pub fn new(vehicles: usize) -> Self {
        Self {
            vehicles,
            times_s: Vec::new(),
            values: Vec::new(),
        }
    }

    pub fn vehicles(&self) -> usize {
        self.vehicles
    }

    /// One row: per vehicle, its controller output, estimates and position.
    pub fn push_rows(&mut self, t_s: f64, rows: impl Iterator<Item = (ControlOutput, Estimates, Vec3)>) {
        self.times_s.push(t_s);
        for (o, e, p) in rows {
            self.values.extend_from_slice(&[
                o.errors.e1_m.x,
                o.errors.e1_m.y,
                o.errors.e1_m.z,
                o.errors.e2_mps.x,
                o.errors.e2_mps.y,
                o.errors.e2_mps.z,
                o.z_mps.x,
                o.z_mps.y,
                o.z_mps.z,
                e.xi_n.x,
                e.xi_n.y,
                e.xi_n.z,
                e.mass_kg,
                e.theta_n.x,
                e.theta_n.y,
                e.theta_n.z,
                e.d_hat_n,
                o.designed_n.x,
                o.designed_n.y,
                o.designed_n.z,
                o.applied_n.x,
                o.applied_n.y,
                o.applied_n.z,
                p.x,
                p.y,
                p.z,
            ]);
        }
    }

    pub fn rows(&self) -> usize {
        self.times_s.len()
    }

    /// Value of column `col` (see [`col`]) for vehicle `k` at row `row`.
    pub fn get(&self, row: usize, k: usize, col: usize) -> f64 {
        self.values[(row * self.vehicles + k) * VEHICLE_COLUMNS.len() + col]
    }

    /// (t, value) pairs of one vehicle's column.
    pub fn series(&self, k: usize, col: usize) -> Vec<(f64, f64)> {
        (0..self.rows())
            .map(|r| (self.times_s[r], self.get(r, k, col)))
            .collect()
    }

    /// Writes `trace.csv`: `t_s`, then `v{k}_{column}` for k = 1..N.
    pub fn write_csv(&self, path: &Path) -> std::io::Result<()> {
        let file = std::fs::File::create(path)?;
        let mut w = csv::Writer::from_writer(std::io::BufWriter::new(file));
        let mut header = vec!["t_s".to_string()];
        for k in 1..=self.vehicles {
            header.extend(VEHICLE_COLUMNS.iter().map(|c| format!("v{k}_{c}")));
        }
        w.write_record(&header)?;
        let width = self.vehicles * VEHICLE_COLUMNS.len();
        let mut record = Vec::with_capacity(width + 1);
        for (r, t) in self.times_s.iter().enumerate() {
            record.clear();
            record.push(format!("{t:.4}"));
            record.extend(
                self.values[r * width..(r + 1) * width]
                    .iter()
                    .map(|x| format!("{x:.6e}")),
            );
            w.write_record(&record)?;
        }
        w.into_inner().map_err(|e| e.into_error())?.flush()
    }
}
