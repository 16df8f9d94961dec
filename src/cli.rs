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
    /// Monte Carlo: many seeded runs with varied values, across cores; shardable.
    Sweep(SweepArgs),
    /// Validate a scenario, print what it would run, and fly it headless first: exit 1 if
    /// the rehearsal diverges, stays saturated or breaks the envelope.
    Check {
        /// Scenario TOML file.
        scenario: PathBuf,
    },
    /// Fit the mapping's calibration (C_L0, C_Lα, thrust slope, engine lag) from a tlog,
    /// or fly an identification manoeuvre against the scenario's SITL vehicle and fit
    /// that; prints the config lines to paste.
    Calibrate(CalibrateArgs),
    /// Propose gains and graph weights for the airframe's authority: scaled-down
    /// candidates flown headless, the fastest that passes the rehearsal printed as config
    /// lines (exit 1 if none passes).
    Tune {
        /// Scenario TOML file.
        scenario: PathBuf,
    },
    /// MAVLink 2 signing keys: create one, or provision the scenario's vehicles with it.
    #[command(subcommand)]
    Keys(KeysCommand),
    /// Play a recorded flight's .tlog back: through the console (play, pause, seek) with
    /// --console, or straight to its end and a summary without.
    Replay(ReplayArgs),
}

/// The operator's console, as `run`, `fly`, `sitl` and `replay` serve it.
#[derive(Debug, Args)]
pub struct ConsoleArgs {
    /// Serve the operator's console (a web page and a JSON API) on ADDR, by default
    /// 127.0.0.1:8470.
    #[arg(long = "console", id = "console", value_name = "ADDR", num_args = 0..=1,
          default_missing_value = skein::console::DEFAULT_ADDR)]
    pub addr: Option<std::net::SocketAddr>,
    /// Allow the console on an address other than 127.0.0.1 or [::1]: it then needs the
    /// token it prints, on every call.
    #[arg(long = "console-remote", requires = "console")]
    pub remote: bool,
    /// A host name the console also answers to (through DNS or /etc/hosts), beside its
    /// address and, on loopback, `localhost`; a request naming any other host is refused
    /// (DNS rebinding). Repeatable.
    #[arg(long = "console-name", value_name = "NAME", requires = "console")]
    pub names: Vec<String>,
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The flight's .tlog (`skein run|fly --out DIR` writes DIR/flight.tlog).
    pub tlog: PathBuf,
    /// The scenario it flew: its vehicles' order and its graph (default: vehicles by
    /// system id, no graph).
    #[arg(long)]
    pub scenario: Option<PathBuf>,
    /// Log seconds per second of playback.
    #[arg(long, default_value_t = 1.0, value_parser = positive)]
    pub speed: f64,
    #[command(flatten)]
    pub console: ConsoleArgs,
}

#[derive(Debug, Subcommand)]
pub enum KeysCommand {
    /// Write a new random 32-byte key, as 64 hex digits, to FILE (mode 0600; never
    /// overwrites).
    New { file: PathBuf },
    /// Send SETUP_SIGNING with the scenario's key to each vehicle over its (UDP)
    /// connection, refusing armed vehicles, and confirm that each then signs.
    Setup {
        /// Scenario TOML file.
        scenario: PathBuf,
        /// The key to provision (default: the scenario's `security.key_file`).
        #[arg(long)]
        key_file: Option<PathBuf>,
        /// How long to wait for each vehicle's HEARTBEAT, s.
        #[arg(long, default_value_t = 5.0, value_parser = positive)]
        timeout: f64,
    },
}

#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// Scenario TOML file (the vehicle's mass and drag polar; its SITL vehicle flies the
    /// manoeuvre).
    pub scenario: PathBuf,
    /// Fit this tlog instead of flying the manoeuvre.
    #[arg(long)]
    pub tlog: Option<PathBuf>,
    /// The vehicle (slot, from 1).
    #[arg(long, default_value_t = 1)]
    pub vehicle: usize,
    /// Where the manoeuvre's tlog goes (default: identification.tlog in the current
    /// directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct SimArgs {
    /// Scenario TOML file.
    pub scenario: PathBuf,
    /// Write metrics.json, trace.csv and figures here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Override the scenario's duration, s.
    #[arg(long, value_parser = positive)]
    pub duration: Option<f64>,
    /// Override the scenario's noise seed.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Also run this scenario and plot μ1 and μ2 of both together (e.g. with and without
    /// information exchange, as the paper's Figs. 10–11).
    #[arg(long, value_name = "SCENARIO")]
    pub compare: Option<PathBuf>,
    /// Set a value of the scenario before validation (repeatable; not applied to
    /// --compare): `controller.k1=0.3`, `vehicle[2].mass_kg=1.9` (1-based), `vehicle[*]…`
    /// for all. The key must be written in the scenario.
    #[arg(long, value_name = "KEY=VALUE")]
    pub set: Vec<String>,
}

// ---- skein sweep ----------------------------------------------------------------------

/// `skein sweep SCENARIO --runs N …`, or `skein sweep --merge DIR… --out DIR`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// Scenario TOML file.
    #[arg(required_unless_present = "merge")]
    pub scenario: Option<PathBuf>,
    /// Number of runs; run r's seed is derived from the base seed and r.
    #[arg(long, required_unless_present = "merge")]
    pub runs: Option<u64>,
    /// Vary a value per run (repeatable): `KEY=LO..HI` (uniform), `KEY=N(MEAN,SIGMA)`
    /// (normal), `KEY=A|B|C` (one of). Keys as `--set`: `vehicle[*].mass_kg=1.5..2.5`.
    #[arg(long, value_name = "KEY=DRAW")]
    pub vary: Vec<String>,
    /// Base seed (default: the scenario's seed).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override every run's duration, s.
    #[arg(long, value_parser = positive)]
    pub duration: Option<f64>,
    /// Fly only runs r with r mod N = I − 1 (1-based I), for `--merge` later.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Write runs.csv and summary.json here (required with --merge).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Join the outputs of shards of one sweep into --out.
    #[arg(long, num_args = 1.., value_name = "DIR",
          conflicts_with_all = ["scenario", "runs", "vary", "seed", "duration", "shard", "jobs"])]
    pub merge: Vec<PathBuf>,
    /// Worker threads (default: one per core, or RAYON_NUM_THREADS).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Exit 0 as long as at most this many runs failed (diverged or failed an
    /// expectation); more exit 1.
    #[arg(long, default_value_t = 0)]
    pub max_failures: u64,
}
// ---- end skein sweep ------------------------------------------------------------------

#[derive(Debug, Args)]
pub struct SitlArgs {
    /// Scenario TOML file.
    pub scenario: PathBuf,
    /// Simulated seconds per real second.
    #[arg(long, default_value_t = 1.0, value_parser = positive)]
    pub speedup: f64,
    /// Stop after this many simulated seconds (default: run until Ctrl-C).
    #[arg(long, value_parser = positive)]
    pub duration: Option<f64>,
    /// Fly the fleet as this many SITL instances, each a thread with its own sockets and a
    /// share of the vehicles (default: one per 500 vehicles, at most one per core).
    #[arg(long)]
    pub instances: Option<usize>,
    /// The signing key file, instead of the scenario's `security.key_file`.
    #[arg(long)]
    pub key_file: Option<PathBuf>,
    #[command(flatten)]
    pub console: ConsoleArgs,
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
    #[arg(long, value_parser = positive)]
    pub duration: Option<f64>,
    /// Fly even if the pre-flight check finds the gains and rates incompatible.
    #[arg(long)]
    pub force: bool,
    /// Take back vehicles that left OFFBOARD/GUIDED without Skein asking (pilot override or
    /// failsafe). Off by default: a released vehicle stays released.
    #[arg(long)]
    pub reengage: bool,
    /// The signing key file, instead of the scenario's `security.key_file`: the bridge
    /// signs every frame and admits only signed ones.
    #[arg(long)]
    pub key_file: Option<PathBuf>,
    #[command(flatten)]
    pub console: ConsoleArgs,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    #[command(flatten)]
    pub flight: FlightArgs,
    /// Simulated seconds per real second, for the SITL and the bridge's timers alike.
    #[arg(long, default_value_t = 1.0, value_parser = positive)]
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
    #[arg(long, default_value_t = 1.0, value_parser = positive)]
    pub speedup: f64,
    /// What each vehicle does if Skein stops: `hold` (or `loiter`, the same for a
    /// fixed-wing) sets PX4's COM_OBL_RC_ACT to Hold (5) before engaging, and reads it back.
    /// It stays set after the flight. ArduPlane has no such parameter: it already circles
    /// where it entered GUIDED.
    #[arg(long, value_parser = ["hold", "loiter"])]
    pub failsafe: Option<String>,
    /// Confirm `--failsafe` without asking.
    #[arg(long)]
    pub yes: bool,
}

/// A positive, finite number: the value parser of every speed-up and duration flag, so a
/// bad one is a usage error naming the flag.
fn positive(text: &str) -> Result<f64, String> {
    let x: f64 = text.parse().map_err(|_| format!("`{text}` is not a number"))?;
    if x.is_finite() && x > 0.0 {
        Ok(x)
    } else {
        Err(format!("`{text}` is not a positive number"))
    }
}
