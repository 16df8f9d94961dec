//! `skein keys new FILE` and `skein keys setup SCENARIO`: making a signing key and
//! provisioning the fleet with it (MAVLink's SETUP_SIGNING), and `--key-file`.

use std::net::{SocketAddr, UdpSocket};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use mavlink::dialects::common::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA, SETUP_SIGNING_DATA,
};
use mavlink::MavHeader;
use skein::keyfile::signing_time_now;
use skein::scenario::{self, Scenario};
use skein_protocol::codec::{decode_datagram_raw, encode, DecodeStats};
use skein_protocol::connection::Connection;
use skein_protocol::signing::{SecretKey, Verdict, Verifier};

use crate::cli::KeysCommand;
use crate::commands::say;

pub fn run(command: &KeysCommand) -> Result<ExitCode> {
    match command {
        KeysCommand::New { file } => {
            skein::keyfile::create(file).map_err(anyhow::Error::msg)?;
            say(&format!(
                "wrote a new signing key to {} (mode 0600); name it in [security] key_file\n",
                file.display()
            ));
            Ok(ExitCode::SUCCESS)
        }
        KeysCommand::Setup {
            scenario,
            key_file,
            timeout,
        } => {
            let mut s = scenario::load(scenario)?;
            if let Some(path) = key_file {
                s.use_key_file(path).map_err(anyhow::Error::msg)?;
            }
            if let Some(k) = (0..s.vehicles.len()).find(|&k| s.vehicle_key(k).is_none()) {
                bail!(
                    "{}: vehicle[{}] has no key: set security.key_file (or its key_file), or pass --key-file",
                    s.source,
                    k + 1
                );
            }
            setup(&s, Duration::from_secs_f64(*timeout))
        }
    }
}

/// Ours: the bridge's ids, so that the vehicle answers the station that will fly it.
fn our_header(s: &Scenario) -> MavHeader {
    MavHeader {
        system_id: u32::from(s.bridge.system_id),
        component_id: s.bridge.component_id,
        sequence: 0,
    }
}

fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// What one vehicle's HEARTBEAT said, and where it came from.
struct Heard {
    from: SocketAddr,
    component_id: u8,
    armed: bool,
    signed_with_key: bool,
}

/// The next autopilot HEARTBEAT of `sysid` on `socket` within `timeout`, judged by
/// `verifier` (kept across calls, so that a replayed signed HEARTBEAT cannot pass for a
/// new one).
fn heartbeat_of(socket: &UdpSocket, sysid: u8, verifier: &mut Verifier, timeout: Duration) -> Option<Heard> {
    let deadline = Instant::now() + timeout;
    let mut buf = [0u8; 2048];
    while let Some(left) = deadline
        .checked_duration_since(Instant::now())
        .filter(|d| !d.is_zero())
    {
        let _ = socket.set_read_timeout(Some(left.min(Duration::from_millis(200))));
        let Ok((n, from)) = socket.recv_from(&mut buf) else {
            continue;
        };
        for (h, m, raw) in decode_datagram_raw(&buf[..n], &mut DecodeStats::default()) {
            if let MavMessage::HEARTBEAT(hb) = m {
                if h.system_id == u32::from(sysid) && hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID {
                    return Some(Heard {
                        from,
                        component_id: h.component_id,
                        armed: hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
                        signed_with_key: verifier.check(raw.as_bytes(), signing_time_now())
                            == Verdict::Signed,
                    });
                }
            }
        }
    }
    None
}

/// Provisions every vehicle with its own key ([`Scenario::vehicle_key`]); exit 1 unless
/// each one ends up signing with it.
fn setup(s: &Scenario, timeout: Duration) -> Result<ExitCode> {
    let mut all_ok = true;
    let mut sockets: Vec<(Connection, UdpSocket)> = Vec::new();
    for (k, v) in s.vehicles.iter().enumerate() {
        let slot = k + 1;
        let socket = match sockets.iter().position(|(c, _)| *c == v.connection) {
            Some(i) => &sockets[i].1,
            None => {
                let socket = match &v.connection {
                    Connection::UdpIn(addr) => {
                        UdpSocket::bind(addr).with_context(|| format!("binding {}", v.connection))?
                    }
                    Connection::UdpOut(addr) => {
                        let local = if addr.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" };
                        let socket = UdpSocket::bind(local)?;
                        // Our HEARTBEAT tells the vehicle where we are.
                        socket.send_to(&encode(our_header(s), &gcs_heartbeat()), addr)?;
                        socket
                    }
                    other => {
                        say(&format!(
                            "vehicle {slot} (sysid {}): {other} is not UDP; keys setup speaks UDP only\n",
                            v.system_id
                        ));
                        all_ok = false;
                        continue;
                    }
                };
                sockets.push((v.connection.clone(), socket));
                &sockets.last().expect("just pushed").1
            }
        };
        let name = format!("vehicle {slot} (sysid {})", v.system_id);
        let key: &SecretKey = s.vehicle_key(k).expect("checked: every vehicle has a key");
        let mut verifier = Verifier::new(key.clone(), &[]);
        let Some(heard) = heartbeat_of(socket, v.system_id, &mut verifier, timeout) else {
            say(&format!(
                "{name}: no HEARTBEAT within {:.1} s; not provisioned\n",
                timeout.as_secs_f64()
            ));
            all_ok = false;
            continue;
        };
        if heard.signed_with_key {
            say(&format!("{name}: already signs with this key\n"));
            continue;
        }
        if heard.armed {
            say(&format!(
                "{name}: armed; not provisioned (disarm it on the ground first)\n"
            ));
            all_ok = false;
            continue;
        }
        let setup = MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
            target_system: v.system_id,
            target_component: heard.component_id,
            secret_key: *key.as_bytes(),
            initial_timestamp: signing_time_now(),
        });
        socket.send_to(&encode(our_header(s), &setup), heard.from)?;
        let sent = Instant::now();
        // Its HEARTBEATs come at 1 Hz: wait for one signed with the key.
        let confirmed = std::iter::from_fn(|| heartbeat_of(socket, v.system_id, &mut verifier, timeout))
            .take_while(|_| sent.elapsed() < timeout + Duration::from_secs(1))
            .any(|h| h.signed_with_key);
        if confirmed {
            say(&format!(
                "{name}: sent SETUP_SIGNING to {}; it now signs with the key ({:.1} s)\n",
                heard.from,
                sent.elapsed().as_secs_f64()
            ));
        } else {
            say(&format!(
                "{name}: sent SETUP_SIGNING to {}, but it did not start signing\n",
                heard.from
            ));
            all_ok = false;
        }
    }
    Ok(if all_ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
