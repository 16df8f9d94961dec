//! `skein replay`: a flight's `.tlog` played back. Without `--console` it plays straight
//! to the end and prints a summary; with it, it serves the same console as a live flight,
//! paced at `--speed`, with play, pause and seek (`POST /api/v1/replay/...`), until Ctrl-C.

use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use skein::bridge::view::{FleetView, ReplayView};
use skein::console::{ReplayControl, Request};
use skein::replay::{MissionTime, Player, Recording};

use crate::cli::ReplayArgs;
use crate::commands::{open_console, say};
use crate::flight::{interrupted, runtime};

/// How often a playing replay publishes a view (host time): the live console's rate.
const TICK: Duration = Duration::from_millis(100);

pub fn run(args: &ReplayArgs) -> Result<ExitCode> {
    let bytes = std::fs::read(&args.tlog).with_context(|| format!("reading {}", args.tlog.display()))?;
    let (order, edges) = match &args.scenario {
        Some(path) => {
            let s = skein::scenario::load(path)?;
            let order: Vec<u8> = s.vehicles.iter().map(|v| v.system_id).collect();
            let edges = s.graph.edges().map(|(a, b, _)| (a, b)).collect();
            (order, edges)
        }
        None => (Vec::new(), Vec::new()),
    };
    let frames = skein::bridge::tlog::frames(&bytes);
    let recording =
        Recording::new(frames, &order, edges).map_err(|e| anyhow::anyhow!("{}: {e}", args.tlog.display()))?;
    let mission = mission_time(&args.tlog);
    let mut player = Player::new(recording, mission);
    match args.console.addr {
        None => player.seek(f64::INFINITY),
        Some(addr) => runtime()?.block_on(serve(&mut player, addr, &args.console, args.speed))?,
    }
    say(&summary(&player));
    Ok(ExitCode::SUCCESS)
}

/// The run's mission clock, from the `metrics.json` beside the tlog (as `skein run|fly
/// --out` leaves them), if there is one with a mission start.
fn mission_time(tlog: &std::path::Path) -> Option<MissionTime> {
    let path = tlog.with_file_name("metrics.json");
    let m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    Some(MissionTime {
        start_boot_s: m["mission_start_s"].as_f64()?,
        end_s: m["final_t_s"].as_f64().or(m["duration_s"].as_f64())?,
    })
}

/// What the log showed by the player's time.
fn summary(player: &Player) -> String {
    let r = player.recording();
    let view = player.view();
    let mut out = format!(
        "replay: {} frames, {:.1} s of log, {} vehicles, played to {:.1} s\n",
        r.len(),
        r.duration_s(),
        r.sysids.len(),
        player.t_s()
    );
    let fmt = |p: Option<[f64; 3]>| {
        p.map_or("–".to_string(), |p| {
            format!("N {:.2} E {:.2} D {:.2}", p[0], p[1], p[2])
        })
    };
    if let (Some(t), Some(m)) = (player.mission_s(), player.mission()) {
        out.push_str(&format!(
            "  mission time {t:.2} s; the run ended at {:.2} s\n",
            m.end_s
        ));
    }
    for ((v, last), end) in view
        .vehicles
        .iter()
        .zip(player.at_last_setpoint_ned_m())
        .zip(player.at_mission_end_ned_m())
    {
        if let Some(end) = end {
            out.push_str(&format!(
                "  slot {} at the mission's end: {}\n",
                v.slot,
                fmt(Some(end))
            ));
        }
        out.push_str(&format!(
            "  slot {} sysid {}: {} {}, at {}; at its last setpoint {} ({} samples, {} setpoints)\n",
            v.slot,
            v.sysid,
            v.mode.as_deref().unwrap_or("no mode"),
            if v.armed { "armed" } else { "disarmed" },
            fmt(v.pos_ned_m),
            fmt(last),
            v.samples,
            v.setpoints_sent
        ));
    }
    out
}

async fn serve(
    player: &mut Player,
    addr: std::net::SocketAddr,
    console: &crate::cli::ConsoleArgs,
    speed: f64,
) -> Result<()> {
    let ends = open_console(addr, console).await?;
    let (views, mut commands) = (ends.views, ends.commands);
    let duration_s = player.recording().duration_s();
    let mut playing = true;
    let mut tick = tokio::time::interval(TICK);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let publish = |player: &Player, playing: bool| {
        let mut view: FleetView = player.view();
        view.replay = Some(ReplayView {
            t_s: player.t_s(),
            duration_s,
            playing,
            speed,
        });
        views.send_replace(Arc::new(view));
    };
    let stop = interrupted();
    tokio::pin!(stop);
    loop {
        tokio::select! {
            _ = &mut stop => break,
            _ = tick.tick() => {
                if playing {
                    player.seek(player.t_s() + TICK.as_secs_f64() * speed);
                    playing = !player.at_end();
                }
                publish(player, playing);
            }
            command = commands.recv() => {
                let Some(c) = command else { break };
                let answer = match c.request {
                    Request::Replay(ReplayControl::Play) => {
                        if player.at_end() {
                            player.seek(0.0);
                        }
                        playing = true;
                        Ok(())
                    }
                    Request::Replay(ReplayControl::Pause) => {
                        playing = false;
                        Ok(())
                    }
                    Request::Replay(ReplayControl::Seek(t_s)) => {
                        player.seek(t_s);
                        Ok(())
                    }
                    Request::Operate { .. } | Request::Dismiss { .. } => Err(skein::bridge::view::Refusal {
                        field: "replay",
                        reason: "a replay shows a recorded flight; it cannot command a vehicle".into(),
                    }),
                };
                let _ = c.reply.send(answer);
                publish(player, playing);
            }
        }
    }
    Ok(())
}
