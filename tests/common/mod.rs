//! Shared test harness: load shipped configs, edit them as TOML tables, run them.
#![allow(dead_code)]

use std::path::PathBuf;

use skein::scenario::{self, Scenario, ScenarioError};
use skein::sim::{self, RunOptions, SimResult};

pub fn config_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("configs")
        .join(format!("{name}.toml"))
}

/// The shipped config `name` as a TOML table.
pub fn config_table(name: &str) -> toml::Table {
    let text = std::fs::read_to_string(config_path(name)).expect("config exists");
    text.parse().expect("shipped config is valid TOML")
}

/// Parses an edited table as a scenario named `file` in errors.
pub fn parse_table(table: &toml::Table, file: &str) -> Result<Scenario, ScenarioError> {
    scenario::parse(&toml::to_string(table).unwrap(), file)
}

/// The shipped config `name` after `edit`.
pub fn edited(name: &str, edit: impl FnOnce(&mut toml::Table)) -> Scenario {
    let mut t = config_table(name);
    edit(&mut t);
    parse_table(&t, name).unwrap_or_else(|e| panic!("edited {name} is invalid: {e}"))
}

pub fn load(name: &str) -> Scenario {
    scenario::load(&config_path(name)).unwrap()
}

pub fn run(s: &Scenario) -> SimResult {
    sim::run(
        s,
        &RunOptions {
            record_trace: false,
            ..Default::default()
        },
    )
}

/// `t[a][b]…` as a mutable table.
pub fn table<'a>(t: &'a mut toml::Table, path: &[&str]) -> &'a mut toml::Table {
    let mut cur = t;
    for key in path {
        cur = cur
            .entry(key.to_string())
            .or_insert_with(|| toml::Value::Table(Default::default()))
            .as_table_mut()
            .unwrap();
    }
    cur
}

pub fn vehicles(t: &mut toml::Table) -> &mut Vec<toml::Value> {
    t.get_mut("vehicle").unwrap().as_array_mut().unwrap()
}
