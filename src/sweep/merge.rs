//! `skein sweep --merge`: joins shard outputs into the output of the whole sweep. Shards
//! must come from the same sweep (header equal but for the shard) and together hold every
//! run exactly once; the summary is then recomputed from the rows.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::plan::Header;
use super::rows::{self, Row};
use super::SweepError;
use skein_sitl::seed::run_seed;

#[derive(Deserialize)]
struct Written {
    sweep: Header,
}

fn read_header(dir: &Path) -> Result<Header, SweepError> {
    let path = dir.join("summary.json");
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(&path).map_err(|source| SweepError::Io {
        path: shown.clone(),
        source,
    })?;
    let w: Written = serde_json::from_str(&text)
        .map_err(|e| SweepError::Merge(format!("{shown}: not a sweep summary: {e}")))?;
    Ok(w.sweep)
}

/// Which header field differs, for the message.
fn difference(a: &Header, b: &Header) -> Option<String> {
    let pairs = [
        (
            "scenario file contents (scenario_fnv1a64)",
            a.scenario_fnv1a64 != b.scenario_fnv1a64,
        ),
        ("scenario", a.scenario != b.scenario),
        ("runs", a.runs != b.runs),
        ("base seed", a.base_seed != b.base_seed),
        ("duration", a.duration_s != b.duration_s),
        ("vary", a.vary != b.vary),
        ("columns", a.columns != b.columns),
        ("skein version", a.skein_version != b.skein_version),
        ("scenario file", a.scenario_file != b.scenario_file),
    ];
    pairs
        .iter()
        .find(|(_, differs)| *differs)
        .map(|(what, _)| what.to_string())
}

/// The merged header and rows (sorted by run) of the shard outputs in `dirs`.
pub fn merge(dirs: &[PathBuf]) -> Result<(Header, Vec<Row>), SweepError> {
    let first = dirs
        .first()
        .ok_or_else(|| SweepError::Usage("--merge needs at least one directory".into()))?;
    let mut header = read_header(first)?;
    header.shard = None;
    let mut by_run: BTreeMap<u64, (Row, &Path)> = BTreeMap::new();
    for dir in dirs {
        let h = read_header(dir)?;
        let mut unsharded = h.clone();
        unsharded.shard = None;
        if let Some(what) = difference(&header, &unsharded) {
            return Err(SweepError::Merge(format!(
                "{} and {} come from different sweeps: their {what} differ",
                first.display(),
                dir.display()
            )));
        }
        for row in rows::read_csv(&dir.join("runs.csv"), &h.columns)? {
            let at = dir.join("runs.csv").display().to_string();
            if row.run >= h.runs {
                return Err(SweepError::Merge(format!(
                    "{at}: run {} is beyond the sweep's {} runs",
                    row.run, h.runs
                )));
            }
            if let Some(s) = h.shard.filter(|s| !s.contains(row.run)) {
                return Err(SweepError::Merge(format!(
                    "{at}: run {} does not belong to shard {}/{}",
                    row.run, s.index, s.count
                )));
            }
            if row.seed != run_seed(h.base_seed, row.run) {
                return Err(SweepError::Merge(format!(
                    "{at}: run {} has seed {}, not the sweep's {}",
                    row.run,
                    row.seed,
                    run_seed(h.base_seed, row.run)
                )));
            }
            if let Some((_, other)) = by_run.get(&row.run) {
                return Err(SweepError::Merge(format!(
                    "run {} is in both {} and {}: merge each shard once",
                    row.run,
                    other.display(),
                    dir.display()
                )));
            }
            by_run.insert(row.run, (row, dir));
        }
    }
    let missing: Vec<u64> = (0..header.runs).filter(|r| !by_run.contains_key(r)).collect();
    if !missing.is_empty() {
        let shown: Vec<String> = missing.iter().take(10).map(u64::to_string).collect();
        return Err(SweepError::Merge(format!(
            "{} of {} runs are in none of the directories (runs {}{}): is a shard missing or unfinished?",
            missing.len(),
            header.runs,
            shown.join(", "),
            if missing.len() > 10 { ", …" } else { "" }
        )));
    }
    Ok((header, by_run.into_values().map(|(row, _)| row).collect()))
}
