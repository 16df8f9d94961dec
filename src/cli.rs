//! The command line: clap derive for every subcommand.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "skein",
    version,
    about = "MAVLink formation bridge for fixed-wing UAVs"
)]
pub struct Cli {
    /// More log output (-v, -vv); RUST_LOG overrides.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    pub verbose: u8,
    /// Only warnings and errors.
    #[arg(short, long, global = true)]
    pub quiet: bool,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run the closed loop headless, as fast as possible.
    Sim(SimArgs),
    /// Run only the emulated vehicles (PX4 or ArduPlane flavour) on their MAVLink links.
    Sitl(SitlArgs),
    /// SITL and bridge in one process over loopback MAVLink; checks the expectations.
    Run(RunArgs),
    /// Only the bridge: fly the formation on the scenario's connections (SITL or real
    /// autopilots).
    Fly(FlyArgs),
    /// Validate a scenario and print what it would run.
    Check {
        /// Scenario TOML file.
        scenario: PathBuf,
    },
}

#[derive(Debug, Args)]
pub struct SimArgs {
    /// Scenario TOML file.
    pub scenario: PathBuf,
    /// Write metrics.json, trace.csv and figures here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Override the scenario's duration, s.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Override the scenario's noise seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Also run this scenario and plot μ1 and μ2 of both together (e.g. with and without
    /// information exchange, as the paper's Figs. 10–11).
    #[arg(long, value_name = "SCENARIO")]
    pub compare: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct SitlArgs {
    /// Scenario TOML file.
    pub scenario: PathBuf,
    /// Simulated seconds per real second.
    #[arg(long, default_value_t = 1.0)]
    pub speedup: f64,
    /// Stop after this many simulated seconds (default: run until Ctrl-C).
    #[arg(long)]
    pub duration: Option<f64>,
}

/// What `run` and `fly` share.
#[derive(Debug, Args)]
pub struct FlightArgs {
    /// Scenario TOML file.
    pub scenario: PathBuf,
    /// Write metrics.json, trace.csv, figures and flight.tlog here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Mission time to fly before shutting down, s (default: the scenario's duration).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Fly even if the pre-flight check finds the gains and rates incompatible.
    #[arg(long)]
    pub force: bool,
    /// Take back vehicles that left OFFBOARD/GUIDED without Skein asking (pilot override or
    /// failsafe). Off by default: a released vehicle stays released.
    #[arg(long)]
    pub reengage: bool,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub flight: FlightArgs,
    /// Simulated seconds per real second, for the SITL and the bridge's timers alike.
    #[arg(long, default_value_t = 1.0)]
    pub speedup: f64,
}

#[derive(Debug, Args)]
pub struct FlyArgs {
    #[command(flatten)]
    pub flight: FlightArgs,
    /// Command only this slot (1-based), hearing its neighbours relayed by their own
    /// bridges: the distributed deployment, one process per companion computer.
    #[arg(long)]
    pub only: Option<usize>,
    /// Bridge seconds per real second: match a SITL run with `--speedup`.
    #[arg(long, default_value_t = 1.0)]
    pub speedup: f64,
}
