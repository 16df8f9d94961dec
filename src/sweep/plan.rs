//! A validated sweep: the scenario as TOML, the varied leaves, which runs this process
//! flies, and the header that identifies the sweep in its outputs (and lets shards be
//! merged only with shards of the same sweep).

use std::path::Path;

use serde::{Deserialize, Serialize};
use toml::Value;

use super::vary::{self, Variation, Varied};
use super::SweepError;
use crate::scenario::{self, Scenario};
use skein_sitl::seed::{fnv1a64, run_seed};

/// The most runs one sweep plans (each run's drawn values are kept until it is flown).
pub const MAX_RUNS: u64 = 1_000_000;

/// `--shard I/N`: this process flies the runs r with r mod N = I − 1 (strided, so every
/// shard gets a like share of early and late runs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// 1-based.
    pub index: u64,
    pub count: u64,
}

impl Shard {
    pub fn parse(text: &str) -> Result<Self, SweepError> {
        let bad = || SweepError::Usage(format!("--shard {text}: expected I/N with 1 ≤ I ≤ N, e.g. 2/8"));
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            i.trim().parse::<u64>().map_err(|_| bad())?,
            n.trim().parse::<u64>().map_err(|_| bad())?,
        );
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }

    pub fn contains(&self, run: u64) -> bool {
        run % self.count == self.index - 1
    }
}

/// What identifies a sweep; written at the top of `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub skein_version: String,
    /// The scenario's name.
    pub scenario: String,
    /// The scenario file as given on the command line (the reproduce commands use it).
    pub scenario_file: String,
    /// FNV-1a of the file's bytes, hex: shards of another file version do not merge.
    pub scenario_fnv1a64: String,
    pub base_seed: u64,
    pub runs: u64,
    /// `--duration`, if given.
    pub duration_s: Option<f64>,
    /// The `--vary` arguments, as given.
    pub vary: Vec<String>,
    /// The varied values' keys (every `[*]` expanded), the columns of runs.csv.
    pub columns: Vec<String>,
    /// `None` for a whole sweep (and a merged one).
    pub shard: Option<Shard>,
}

/// A sweep ready to fly.
#[derive(Debug, Clone)]
pub struct Plan {
    pub header: Header,
    /// The scenario file parsed as TOML; each run applies its values to a copy.
    document: Value,
    varied: Vec<Varied>,
}

/// What a run is given: its index, seed, values and scenario.
#[derive(Debug, Clone)]
pub struct Prepared {
    pub run: u64,
    pub seed: u64,
    /// The varied values as TOML literals, in column order.
    pub values: Vec<String>,
    pub scenario: Scenario,
}

/// What [`Plan::new`] is given, from the command line.
#[derive(Debug, Clone, Default)]
pub struct PlanArgs<'a> {
    pub vary: &'a [String],
    pub runs: u64,
    pub seed: Option<u64>,
    pub duration_s: Option<f64>,
    pub shard: Option<Shard>,
}

impl Plan {
    /// Validates the scenario at `path` and the variations against it.
    pub fn load(path: &Path, args: &PlanArgs<'_>) -> Result<Self, SweepError> {
        let file = path.display().to_string();
        let (text, merged) = resolved_text(path)?;
        Self::new(&text, &file, merged, args)
    }

    /// As [`Self::load`], for scenario `text` named `file` (`merged`: by `extends`).
    fn new(text: &str, file: &str, merged: bool, args: &PlanArgs<'_>) -> Result<Self, SweepError> {
        if args.runs == 0 {
            return Err(SweepError::Usage("--runs must be at least 1".into()));
        }
        if let Some(d) = args.duration_s {
            if !(d.is_finite() && d > 0.0) {
                return Err(SweepError::Usage(format!(
                    "--duration must be a positive number of seconds, got {d}"
                )));
            }
        }
        if args.runs > MAX_RUNS {
            return Err(SweepError::Usage(format!(
                "--runs {} is over {MAX_RUNS}: split the sweep into shards of separate sweeps",
                args.runs
            )));
        }
        // The file as written must be valid on its own.
        let base = parse_text(text, file, merged)?;
        if let Some((_, reason)) = args.duration_s.and_then(|d| base.work_problem(d)) {
            return Err(SweepError::Usage(format!("--duration: {reason}")));
        }
        let document = Value::Table(
            text.parse::<toml::Table>()
                .map_err(|e| SweepError::Usage(format!("{file}: {}", e.message())))?,
        );
        let variations = args
            .vary
            .iter()
            .map(|v| Variation::parse("--vary", v))
            .collect::<Result<Vec<_>, _>>()?;
        let varied = vary::resolve_all(&document, &variations)?;
        if let Some(v) = varied.iter().find(|v| v.leaf.path == "scenario.seed") {
            return Err(SweepError::Vary(vary::VaryError {
                flag: "--vary",
                arg: v.arg.clone(),
                reason: "every run has its own seed already (derived from --seed); vary other keys".into(),
            }));
        }
        let header = Header {
            skein_version: env!("CARGO_PKG_VERSION").to_string(),
            scenario: base.name.clone(),
            scenario_file: file.to_string(),
            scenario_fnv1a64: format!("{:016x}", fnv1a64(text.as_bytes())),
            base_seed: args.seed.unwrap_or(base.seed),
            runs: args.runs,
            duration_s: args.duration_s,
            vary: args.vary.to_vec(),
            columns: varied.iter().map(|v| v.leaf.path.clone()).collect(),
            shard: args.shard,
        };
        Ok(Self {
            header,
            document,
            varied,
        })
    }

    /// The runs this process flies, in order.
    pub fn runs(&self) -> Vec<u64> {
        (0..self.header.runs)
            .filter(|&r| self.header.shard.is_none_or(|s| s.contains(r)))
            .collect()
    }

    /// Run `run`'s seed, values and validated scenario.
    pub fn prepare(&self, run: u64) -> Result<Prepared, SweepError> {
        let seed = run_seed(self.header.base_seed, run);
        let mut doc = self.document.clone();
        let mut values = Vec::with_capacity(self.varied.len());
        for v in &self.varied {
            let value = v.sample(seed);
            values.push(vary::literal(&value));
            vary::apply(&mut doc, &v.leaf, value);
        }
        let scenario = parse_edited(&doc, &self.header.scenario_file).map_err(|source| SweepError::Run {
            run,
            seed,
            values: self
                .header
                .columns
                .iter()
                .zip(&values)
                .map(|(k, v)| format!("{k}={v}"))
                .collect::<Vec<_>>()
                .join(" "),
            source,
        })?;
        Ok(Prepared {
            run,
            seed,
            values,
            scenario,
        })
    }
}

/// `skein sim --set`: the scenario at `path` with `sets` (`KEY=VALUE`) applied, validated.
pub fn load_with_sets(path: &Path, sets: &[String]) -> Result<Scenario, SweepError> {
    let file = path.display().to_string();
    if sets.is_empty() {
        return Ok(scenario::load(path)?);
    }
    let (text, merged) = resolved_text(path)?;
    parse_text(&text, &file, merged)?;
    let mut doc = Value::Table(
        text.parse::<toml::Table>()
            .map_err(|e| SweepError::Usage(format!("{file}: {}", e.message())))?,
    );
    let variations = sets
        .iter()
        .map(|s| Variation::parse("--set", s))
        .collect::<Result<Vec<_>, _>>()?;
    for v in vary::resolve_all(&doc, &variations)? {
        let value = v.sample(0);
        vary::apply(&mut doc, &v.leaf, value);
    }
    Ok(parse_edited(&doc, &file)?)
}

/// Validates an edited document (generated text: errors carry no line numbers).
fn parse_edited(doc: &Value, file: &str) -> Result<Scenario, scenario::ScenarioError> {
    let text = toml::to_string(doc).expect("a TOML document serializes");
    scenario::parse_merged(&text, file)
}

/// The scenario at `path` as text, with any `extends` chain merged in (keys vary in the
/// merged document, so a mission that extends a config varies like the config), and
/// whether it was merged (its line numbers are then not the file's).
fn resolved_text(path: &Path) -> Result<(String, bool), SweepError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| SweepError::Io {
        path: file.clone(),
        source,
    })?;
    if !text.contains("extends") {
        return Ok((text, false));
    }
    let (table, levels) = scenario::load_table(path, 0)?;
    Ok(if levels == 0 {
        (text, false)
    } else {
        (toml::to_string(&table).expect("a TOML table serializes"), true)
    })
}

/// Validates `text` as written (`merged`: generated by an `extends` merge).
fn parse_text(text: &str, file: &str, merged: bool) -> Result<Scenario, scenario::ScenarioError> {
    if merged {
        scenario::parse_merged(text, file)
    } else {
        scenario::parse(text, file)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_runs() {
        let shards: Vec<Shard> = (1..=3)
            .map(|i| Shard::parse(&format!("{i}/3")).unwrap())
            .collect();
        for r in 0..30 {
            assert_eq!(shards.iter().filter(|s| s.contains(r)).count(), 1);
        }
        assert!(shards[0].contains(0) && shards[1].contains(1) && shards[2].contains(5));
        for bad in ["0/3", "4/3", "3", "a/b", "1/0", "-1/2"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
    }
}
