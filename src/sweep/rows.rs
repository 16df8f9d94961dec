//! One row per run, and `runs.csv`: written with round-trip float text so that a merge,
//! which reads the rows back, recomputes exactly what the sweep that wrote them did.
//!
//! Columns: `run`, `seed`, each varied key, `failed`, `diverged`, `expectations_failed`,
//! the metrics of [`METRICS`] (empty = null: never settled, or μ2 for a fleet that is not
//! the paper's square), `failed_expectations` (their texts, `; `-separated) and
//! `divergence_reason`.

use std::path::Path;

use super::SweepError;
use crate::report::metrics::Metrics;

/// The metric columns, in order.
pub const METRICS: [&str; 12] = [
    "mu1_settle_1m_s",
    "mu1_settle_0p1m_s",
    "mu2_settle_1m_s",
    "mu2_settle_0p1m_s",
    "mu1_final_m",
    "mu2_final_m",
    "max_abs_force_x_n",
    "max_abs_force_y_n",
    "max_abs_force_z_n",
    "saturated_until_s",
    "formation_error_m",
    "min_speed_mps",
];

/// The index of `mu1_settle_1m_s` in [`METRICS`].
pub const MU1_SETTLE_1M: usize = 0;

/// One run's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub run: u64,
    pub seed: u64,
    /// The varied values as TOML literals, in column order.
    pub values: Vec<String>,
    pub diverged: bool,
    pub expectations_failed: usize,
    /// In the order of [`METRICS`].
    pub metrics: [Option<f64>; METRICS.len()],
    pub failed_expectations: String,
    pub divergence_reason: String,
}

impl Row {
    pub fn new(run: u64, seed: u64, values: Vec<String>, m: &Metrics) -> Self {
        let failed: Vec<&str> = m
            .expectations
            .iter()
            .filter(|e| !e.passed)
            .map(|e| e.text.as_str())
            .collect();
        let f = m.max_abs_force_n;
        Self {
            run,
            seed,
            values,
            diverged: m.diverged,
            expectations_failed: failed.len(),
            metrics: [
                m.mu1_settle_1m_s,
                m.mu1_settle_0p1m_s,
                m.mu2_settle_1m_s,
                m.mu2_settle_0p1m_s,
                Some(m.mu1_final_m),
                m.mu2_final_m,
                Some(f[0]),
                Some(f[1]),
                Some(f[2]),
                m.saturated_until_s,
                Some(m.formation_error_m),
                Some(m.min_speed_mps),
            ],
            failed_expectations: failed.join("; "),
            divergence_reason: m.divergence_reason.clone().unwrap_or_default(),
        }
    }

    /// Diverged, or failed an expectation.
    pub fn failed(&self) -> bool {
        self.diverged || self.expectations_failed > 0
    }
}

fn header(columns: &[String]) -> Vec<String> {
    let mut h: Vec<String> = vec!["run".into(), "seed".into()];
    h.extend(columns.iter().cloned());
    h.extend(["failed", "diverged", "expectations_failed"].map(String::from));
    h.extend(METRICS.iter().map(|m| m.to_string()));
    h.extend(["failed_expectations", "divergence_reason"].map(String::from));
    h
}

fn csv_err(path: &Path) -> impl Fn(csv::Error) -> SweepError + '_ {
    move |source| SweepError::Csv {
        path: path.display().to_string(),
        source,
    }
}

/// Writes `rows` (varied keys `columns`) to `path`.
pub fn write_csv(path: &Path, columns: &[String], rows: &[Row]) -> Result<(), SweepError> {
    let err = csv_err(path);
    let mut w = csv::Writer::from_path(path).map_err(&err)?;
    w.write_record(header(columns)).map_err(&err)?;
    let num = |x: &Option<f64>| x.map_or(String::new(), |v| format!("{v}"));
    for r in rows {
        let mut rec: Vec<String> = vec![r.run.to_string(), r.seed.to_string()];
        rec.extend(r.values.iter().cloned());
        rec.push(r.failed().to_string());
        rec.push(r.diverged.to_string());
        rec.push(r.expectations_failed.to_string());
        rec.extend(r.metrics.iter().map(num));
        rec.push(r.failed_expectations.clone());
        rec.push(r.divergence_reason.clone());
        w.write_record(&rec).map_err(&err)?;
    }
    w.flush().map_err(|source| SweepError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// Reads the rows of a `runs.csv` whose varied keys are `columns`.
pub fn read_csv(path: &Path, columns: &[String]) -> Result<Vec<Row>, SweepError> {
    let shown = path.display().to_string();
    let bad = |line: u64, what: String| SweepError::Merge(format!("{shown}: line {line}: {what}"));
    let mut r = csv::Reader::from_path(path).map_err(csv_err(path))?;
    let expected = header(columns);
    let got: Vec<String> = r
        .headers()
        .map_err(csv_err(path))?
        .iter()
        .map(String::from)
        .collect();
    if got != expected {
        return Err(bad(
            1,
            format!(
                "the columns are not this sweep's (expected {}, found {})",
                expected.join(","),
                got.join(",")
            ),
        ));
    }
    let n = columns.len();
    let mut rows = Vec::new();
    for rec in r.records() {
        let rec = rec.map_err(csv_err(path))?;
        let line = rec.position().map_or(0, |p| p.line());
        let int = |k: usize| -> Result<u64, SweepError> {
            rec[k]
                .parse()
                .map_err(|_| bad(line, format!("{} `{}` is not an integer", expected[k], &rec[k])))
        };
        let boolean = |k: usize| -> Result<bool, SweepError> {
            rec[k].parse().map_err(|_| {
                bad(
                    line,
                    format!("{} `{}` is not true or false", expected[k], &rec[k]),
                )
            })
        };
        let base = 2 + n + 3;
        let mut metrics = [None; METRICS.len()];
        for (j, m) in metrics.iter_mut().enumerate() {
            let text = &rec[base + j];
            if !text.is_empty() {
                *m = Some(
                    text.parse()
                        .map_err(|_| bad(line, format!("{} `{text}` is not a number", METRICS[j])))?,
                );
            }
        }
        let row = Row {
            run: int(0)?,
            seed: int(1)?,
            values: (0..n).map(|k| rec[2 + k].to_string()).collect(),
            diverged: boolean(2 + n + 1)?,
            expectations_failed: int(2 + n + 2)? as usize,
            metrics,
            failed_expectations: rec[base + METRICS.len()].to_string(),
            divergence_reason: rec[base + METRICS.len() + 1].to_string(),
        };
        if row.failed() != boolean(2 + n)? {
            return Err(bad(
                line,
                "`failed` disagrees with diverged and expectations_failed".into(),
            ));
        }
        rows.push(row);
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_read_back_bit_for_bit() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("runs.csv");
        let columns = vec![
            "vehicle[1].mass_kg".to_string(),
            "plant.effectiveness".to_string(),
        ];
        let mut metrics = [None; METRICS.len()];
        metrics[0] = Some(12.345_678_901_234_567);
        metrics[4] = Some(f64::NAN);
        metrics[5] = Some(-0.0);
        metrics[6] = Some(1e-300);
        let rows = vec![
            Row {
                run: 0,
                seed: u64::MAX,
                values: vec!["1.9837".into(), "paper".into()],
                diverged: true,
                expectations_failed: 2,
                metrics,
                failed_expectations: "μ1 < 1 m by 20 s; a, \"quoted\" one".into(),
                divergence_reason: "μ1 = 1001.0 m exceeded 1000 m at t = 3.000 s".into(),
            },
            Row {
                run: 1,
                seed: 3,
                values: vec!["2.0".into(), "\"x,y\"".into()],
                diverged: false,
                expectations_failed: 0,
                metrics: [Some(0.5); METRICS.len()],
                failed_expectations: String::new(),
                divergence_reason: String::new(),
            },
        ];
        write_csv(&path, &columns, &rows).unwrap();
        let back = read_csv(&path, &columns).unwrap();
        assert_eq!(back.len(), 2);
        assert!(back[0].metrics[4].unwrap().is_nan());
        assert_eq!(back[0].metrics[5].unwrap().to_bits(), (-0.0f64).to_bits());
        let (mut a, mut b) = (rows[0].clone(), back[0].clone());
        a.metrics[4] = None;
        b.metrics[4] = None;
        assert_eq!(a, b);
        assert_eq!(rows[1], back[1]);
        // Rewriting what was read gives the same bytes.
        let again = dir.path().join("again.csv");
        write_csv(&again, &columns, &back).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), std::fs::read(&again).unwrap());
        // Another sweep's columns are refused.
        assert!(read_csv(&path, &columns[..1]).is_err());
    }
}
