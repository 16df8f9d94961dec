//! `skein`: parse the CLI, install tracing, run, map errors to exit codes
//! (0 ok, 1 expectations failed, 2 usage, config or I/O error).

use std::process::ExitCode;

use anyhow::Result;
use clap::Parser;

mod cli;
mod commands;
mod flight;
mod keys;
mod progress;
mod replay_command;
mod sweep_command;

fn main() -> ExitCode {
    let cli = match cli::Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            let code = if e.use_stderr() { 2 } else { 0 };
            let _ = e.print();
            return ExitCode::from(code);
        }
    };
    install_tracing(cli.verbose, cli.quiet);
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn install_tracing(verbose: u8, quiet: bool) {
    let level = match (quiet, verbose) {
        (true, _) => "warn",
        (false, 0) => "info",
        (false, 1) => "debug",
        (false, _) => "trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}

fn run(cli: cli::Cli) -> Result<ExitCode> {
    match cli.command {
        cli::Command::Sim(args) => commands::sim(&args, cli.quiet),
        cli::Command::Sitl(args) => commands::sitl(&args),
        cli::Command::Run(args) => flight::run(&args),
        cli::Command::Fly(args) => flight::fly(&args),
        cli::Command::Sweep(args) => sweep_command::sweep(&args, cli.quiet),
        cli::Command::Calibrate(args) => commands::calibrate(&args),
        cli::Command::Tune { scenario } => commands::tune(&scenario),
        cli::Command::Keys(k) => keys::run(&k),
        cli::Command::Replay(args) => replay_command::run(&args),
        cli::Command::Check { scenario } => {
            let s = skein::scenario::load(&scenario)?;
            commands::say(&skein::scenario::describe::describe(&s));
            let mut r = skein::sim::rehearsal::rehearse(&s);
            if r.problems.is_empty() {
                let note = skein::sim::rehearsal::engine_margin_note(&s, &r);
                r.notes.extend(note);
            }
            for n in &r.notes {
                commands::say(&format!("rehearsal note: {n}\n"));
            }
            if r.problems.is_empty() {
                commands::say(&format!(
                    "rehearsal: {:.1} s flown headless, fit to fly\n",
                    r.flown_s
                ));
                Ok(ExitCode::SUCCESS)
            } else if !s.guard.refuse {
                for p in &r.problems {
                    commands::say(&format!("rehearsal warning (guard.rehearsal = \"warn\"): {p}\n"));
                }
                Ok(ExitCode::SUCCESS)
            } else {
                eprintln!(
                    "{}: the headless rehearsal refuses this scenario:\n  {}",
                    s.source,
                    r.problems.join("\n  ")
                );
                Ok(ExitCode::from(1))
            }
        }
    }
}
