//! The sweep's summary, computed from the rows alone (so a merge of shards recomputes the
//! unsharded summary exactly): each metric's distribution, how many runs failed, and the
//! worst runs with a command that repeats each one.

use std::fmt::Write;

use serde::Serialize;

use super::plan::Header;
use super::rows::{Row, METRICS, MU1_SETTLE_1M};

/// Worst cases listed per kind.
const WORST: usize = 5;

/// A metric across runs; the order statistics are over the finite values.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Distribution {
    pub metric: &'static str,
    /// Finite values.
    pub count: usize,
    /// No value: never settled (settle times), or μ2 outside the paper's square.
    pub nulls: usize,
    /// NaN or infinite values (from diverged runs).
    pub non_finite: usize,
    pub min: Option<f64>,
    pub p5: Option<f64>,
    pub median: Option<f64>,
    pub p95: Option<f64>,
    pub max: Option<f64>,
}

/// One run worth a look, and how to fly it again.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Case {
    pub run: u64,
    pub seed: u64,
    pub why: String,
    /// Its varied values, `KEY=VALUE`.
    pub set: Vec<String>,
    /// A `skein sim` command line that repeats the run.
    pub command: String,
}

/// `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub sweep: Header,
    /// Runs in this output (all of them, or a shard's).
    pub runs_done: usize,
    /// Runs that diverged or failed an expectation.
    pub failed: usize,
    pub diverged: usize,
    /// Runs with at least one failed expectation.
    pub expectations_failed: usize,
    pub metrics: Vec<Distribution>,
    /// The first failed runs, by index.
    pub failures: Vec<Case>,
    /// Of the runs that did not fail, those whose μ1 fell below 1 m last (never first).
    pub slowest_mu1_settle_1m: Vec<Case>,
}

/// The q-quantile of sorted `v`, interpolating linearly between order statistics.
fn quantile(v: &[f64], q: f64) -> f64 {
    let pos = q * (v.len() - 1) as f64;
    let i = pos.floor() as usize;
    match v.get(i + 1) {
        Some(next) => v[i] + (pos - i as f64) * (next - v[i]),
        None => v[i],
    }
}

fn distribution(metric: &'static str, values: impl Iterator<Item = Option<f64>>) -> Distribution {
    let (mut finite, mut nulls, mut non_finite) = (Vec::new(), 0, 0);
    for v in values {
        match v {
            None => nulls += 1,
            Some(x) if x.is_finite() => finite.push(x),
            Some(_) => non_finite += 1,
        }
    }
    finite.sort_by(f64::total_cmp);
    let at = |q: f64| (!finite.is_empty()).then(|| quantile(&finite, q));
    Distribution {
        metric,
        count: finite.len(),
        nulls,
        non_finite,
        min: finite.first().copied(),
        p5: at(0.05),
        median: at(0.5),
        p95: at(0.95),
        max: finite.last().copied(),
    }
}

/// Quotes `arg` for a POSIX shell when it needs it (`vehicle[1].mass_kg=…` globs).
fn shell_quote(arg: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "_-./=:+,@%".contains(c);
    if !arg.is_empty() && arg.chars().all(plain) {
        arg.to_string()
    } else {
        format!("'{}'", arg.replace('\'', r"'\''"))
    }
}

/// The `skein sim` command that flies run `row` of sweep `h` again.
pub fn reproduce(h: &Header, row: &Row) -> String {
    let mut args = vec![
        "skein".to_string(),
        "sim".into(),
        h.scenario_file.clone(),
        "--seed".into(),
        row.seed.to_string(),
    ];
    if let Some(d) = h.duration_s {
        args.extend(["--duration".to_string(), format!("{d}")]);
    }
    for (k, v) in h.columns.iter().zip(&row.values) {
        args.extend(["--set".to_string(), format!("{k}={v}")]);
    }
    args.iter().map(|a| shell_quote(a)).collect::<Vec<_>>().join(" ")
}

fn case(h: &Header, row: &Row, why: String) -> Case {
    Case {
        run: row.run,
        seed: row.seed,
        why,
        set: h
            .columns
            .iter()
            .zip(&row.values)
            .map(|(k, v)| format!("{k}={v}"))
            .collect(),
        command: reproduce(h, row),
    }
}

impl Summary {
    /// The summary of `rows` (sorted by run) of sweep `header`.
    pub fn from_rows(header: &Header, rows: &[Row]) -> Self {
        let metrics = METRICS
            .iter()
            .enumerate()
            .map(|(j, name)| distribution(name, rows.iter().map(|r| r.metrics[j])))
            .collect();
        let failed: Vec<&Row> = rows.iter().filter(|r| r.failed()).collect();
        let failures = failed
            .iter()
            .take(WORST)
            .map(|r| {
                let mut why = Vec::new();
                if r.diverged {
                    why.push(format!("diverged: {}", r.divergence_reason));
                }
                if r.expectations_failed > 0 {
                    why.push(format!("failed: {}", r.failed_expectations));
                }
                case(header, r, why.join("; "))
            })
            .collect();
        // Never settled ranks worst; ties go to the lower run index.
        let mut passing: Vec<&Row> = rows.iter().filter(|r| !r.failed()).collect();
        let key = |r: &Row| r.metrics[MU1_SETTLE_1M].unwrap_or(f64::INFINITY);
        passing.sort_by(|a, b| key(b).total_cmp(&key(a)).then(a.run.cmp(&b.run)));
        let slowest = passing
            .iter()
            .take(WORST)
            .map(|r| {
                let why = match r.metrics[MU1_SETTLE_1M] {
                    Some(t) => format!("μ1 below 1 m from {t} s on"),
                    None => "μ1 never stays below 1 m".to_string(),
                };
                case(header, r, why)
            })
            .collect();
        Self {
            sweep: header.clone(),
            runs_done: rows.len(),
            failed: failed.len(),
            diverged: rows.iter().filter(|r| r.diverged).count(),
            expectations_failed: rows.iter().filter(|r| r.expectations_failed > 0).count(),
            metrics,
            failures,
            slowest_mu1_settle_1m: slowest,
        }
    }

    /// What `skein sweep` prints.
    pub fn text(&self) -> String {
        let h = &self.sweep;
        let mut s = String::new();
        let shard = h
            .shard
            .map_or(String::new(), |sh| format!(", shard {}/{}", sh.index, sh.count));
        let _ = writeln!(
            s,
            "sweep of {} ({}): {} of {} runs{shard}, base seed {}{}",
            h.scenario,
            h.scenario_file,
            self.runs_done,
            h.runs,
            h.base_seed,
            h.duration_s.map_or(String::new(), |d| format!(", {d} s each"))
        );
        for v in &h.vary {
            let _ = writeln!(s, "  vary {v}");
        }
        let _ = writeln!(
            s,
            "  failed: {} (diverged {}, expectations failed {})",
            self.failed, self.diverged, self.expectations_failed
        );
        let _ = writeln!(
            s,
            "\n  {:<20} {:>10} {:>10} {:>10} {:>10} {:>10} {:>6}",
            "metric", "min", "p5", "median", "p95", "max", "nulls"
        );
        for d in &self.metrics {
            let nulls = if d.non_finite > 0 {
                format!("{} (+{} non-finite)", d.nulls, d.non_finite)
            } else {
                d.nulls.to_string()
            };
            let _ = writeln!(
                s,
                "  {:<20} {:>10} {:>10} {:>10} {:>10} {:>10} {:>6}",
                d.metric,
                short(d.min),
                short(d.p5),
                short(d.median),
                short(d.p95),
                short(d.max),
                nulls
            );
        }
        let mut list = |title: String, cases: &[Case]| {
            if cases.is_empty() {
                return;
            }
            let _ = writeln!(s, "\n  {title}");
            for c in cases {
                let _ = writeln!(s, "    run {} (seed {}): {}", c.run, c.seed, c.why);
                let _ = writeln!(s, "      {}", c.command);
            }
        };
        let more = self.failed.saturating_sub(self.failures.len());
        list(
            if more > 0 {
                format!(
                    "failed runs (first {}, {more} more in runs.csv):",
                    self.failures.len()
                )
            } else {
                "failed runs:".into()
            },
            &self.failures,
        );
        list(
            "slowest to settle (μ1 < 1 m), of the runs that did not fail:".into(),
            &self.slowest_mu1_settle_1m,
        );
        s
    }
}

/// A value for the table: four significant figures, or `-` for none.
fn short(x: Option<f64>) -> String {
    match x {
        None => "-".into(),
        Some(0.0) => "0".into(),
        Some(v) if v.abs() >= 1e5 || v.abs() < 1e-3 => format!("{v:.3e}"),
        Some(v) => {
            let digits = 3 - v.abs().log10().floor() as i32;
            format!("{v:.*}", digits.max(0) as usize)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        let v: Vec<f64> = (1..=11).map(f64::from).collect();
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 0.5), 6.0);
        assert_eq!(quantile(&v, 1.0), 11.0);
        assert!((quantile(&v, 0.05) - 1.5).abs() < 1e-12);
        assert_eq!(quantile(&[4.0], 0.95), 4.0);
        let d = distribution("x", [Some(3.0), None, Some(f64::NAN), Some(1.0)].into_iter());
        assert_eq!((d.count, d.nulls, d.non_finite), (2, 1, 1));
        assert_eq!((d.min, d.median, d.max), (Some(1.0), Some(2.0), Some(3.0)));
        let none = distribution("x", [None, None].into_iter());
        assert_eq!((none.count, none.min, none.median), (0, None, None));
    }

    #[test]
    fn shell_quoting_keeps_plain_words_and_quotes_globs() {
        assert_eq!(shell_quote("configs/paper.toml"), "configs/paper.toml");
        assert_eq!(shell_quote("controller.k1=0.2"), "controller.k1=0.2");
        assert_eq!(shell_quote("vehicle[1].mass_kg=2.0"), "'vehicle[1].mass_kg=2.0'");
        assert_eq!(shell_quote("a b's"), r"'a b'\''s'");
        assert_eq!(short(Some(12.3456)), "12.35");
        assert_eq!(short(Some(0.012345)), "0.01235");
        assert_eq!(short(Some(300.0)), "300.0");
    }
}
