//! The SITL over real UDP sockets on loopback, with bounded waits.

use std::time::Duration;

use mavlink::dialects::common::{MavCmd, MavMessage, MavResult, COMMAND_LONG_DATA};
use mavlink::MavHeader;
use skein_protocol::codec::{decode_datagram, encode, DecodeStats};
use skein_protocol::connection::Connection;
use skein_sitl::aircraft::{PointMassState, Vec3};
use skein_sitl::net::{run, SitlOptions};
use skein_sitl::vehicle::{Vehicle, VehicleConfig};
use tokio::net::UdpSocket;
use tokio::time::timeout;

async fn next_message(
    socket: &UdpSocket,
    want: impl Fn(&MavMessage) -> bool,
) -> (std::net::SocketAddr, MavHeader, MavMessage) {
    let mut buf = vec![0u8; 4096];
    timeout(Duration::from_secs(3), async {
        loop {
            let (n, from) = socket.recv_from(&mut buf).await.unwrap();
            for (h, m) in decode_datagram(&buf[..n], &mut DecodeStats::default()) {
                if want(&m) {
                    return (from, h, m);
                }
            }
        }
    })
    .await
    .expect("message within 3 s")
}

/// Real time, 20 s at most, no GCS link, seed 1, no probe.
fn options(impairments: Vec<skein_sitl::net::impair::Impairment>) -> SitlOptions {
    SitlOptions {
        speedup: 1.0,
        duration: Some(Duration::from_secs(20)),
        gcs: None,
        impairments,
        seed: 1,
        probe: None,
    }
}

/// One SITL vehicle (sysid `sysid`, cruising east at 500 m) running on `link` in the
/// background until [`Sitl::stop`].
struct Sitl {
    stop: tokio::sync::oneshot::Sender<()>,
    task: tokio::task::JoinHandle<std::io::Result<(Vec<Vehicle>, DecodeStats)>>,
}

impl Sitl {
    fn start(link: &str, sysid: u8, impairments: Vec<skein_sitl::net::impair::Impairment>) -> Self {
        let initial = PointMassState::new(Vec3::new(0.0, 0.0, 500.0), Vec3::new(0.0, 60.0, 0.0));
        let links = [Connection::parse(link).unwrap()];
        let options = options(impairments);
        let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            let vehicle = Vehicle::new(VehicleConfig::px4(sysid, 1.8, initial));
            run(vec![vehicle], &links, &options, async {
                let _ = stop_rx.await;
            })
            .await
        });
        Self { stop, task }
    }

    async fn stop(self) -> (Vec<Vehicle>, DecodeStats) {
        self.stop.send(()).unwrap();
        timeout(Duration::from_secs(3), self.task)
            .await
            .unwrap()
            .unwrap()
            .unwrap()
    }
}

/// COMPONENT_ARM_DISARM (arm) for `sysid`.
fn arm(sysid: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 1.0,
        param2: f32::NAN,
        param3: f32::NAN,
        param4: f32::NAN,
        param5: f32::NAN,
        param6: f32::NAN,
        param7: f32::NAN,
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        target_system: sysid,
        target_component: 1,
        confirmation: 0,
    })
}

#[tokio::test(flavor = "current_thread")]
async fn heartbeat_command_ack_and_garbage_over_udp() {
    let gcs = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let port = gcs.local_addr().unwrap().port();
    let sitl = Sitl::start(&format!("udpout:127.0.0.1:{port}"), 3, Vec::new());

    let (sitl_addr, header, hb) = next_message(&gcs, |m| matches!(m, MavMessage::HEARTBEAT(_))).await;
    assert_eq!(header.system_id, 3);
    let MavMessage::HEARTBEAT(hb) = hb else {
        unreachable!()
    };
    assert_eq!(hb.custom_mode, (4 << 16) | (3 << 24), "starts in AUTO.LOITER");

    // Junk in one datagram must not hide the command in the next.
    gcs.send_to(b"\xfd\x09\x00\x00garbage\xfe\xff", sitl_addr)
        .await
        .unwrap();
    let arm = arm(3);
    let me = MavHeader {
        system_id: 245,
        component_id: 190,
        sequence: 0,
    };
    gcs.send_to(&encode(me, &arm), sitl_addr).await.unwrap();
    let (_, _, ack) = next_message(&gcs, |m| matches!(m, MavMessage::COMMAND_ACK(_))).await;
    let MavMessage::COMMAND_ACK(ack) = ack else {
        unreachable!()
    };
    assert_eq!(
        (ack.command, ack.result),
        (
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            MavResult::MAV_RESULT_ACCEPTED
        )
    );
    assert_eq!((ack.target_system, ack.target_component), (245, 190));

    let (_, _, pos) = next_message(&gcs, |m| matches!(m, MavMessage::GLOBAL_POSITION_INT(_))).await;
    let MavMessage::GLOBAL_POSITION_INT(pos) = pos else {
        unreachable!()
    };
    // Home is the local origin on the ground: 500 m up.
    assert!(
        (pos.relative_alt - 500_000).abs() < 5_000,
        "relative altitude {} mm",
        pos.relative_alt
    );
    assert!(pos.vy > 5000, "flying east at about 60 m/s: vy = {} cm/s", pos.vy);

    let (vehicles, stats) = sitl.stop().await;
    assert!(vehicles[0].armed());
    assert!(stats.frames >= 1);
}

#[tokio::test(flavor = "current_thread")]
async fn impaired_link_cuts_and_delays_in_both_directions() {
    use skein_sitl::net::impair::Impairment;
    let gcs = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let port = gcs.local_addr().unwrap().port();
    let impairment = Impairment {
        latency_ms: 150.0,
        cuts_s: vec![[0.0, 0.8]],
        ..Default::default()
    };
    let start = std::time::Instant::now();
    let sitl = Sitl::start(&format!("udpout:127.0.0.1:{port}"), 3, vec![impairment]);
    let (sitl_addr, _, _) = next_message(&gcs, |m| matches!(m, MavMessage::HEARTBEAT(_))).await;
    let first = start.elapsed();
    assert!(
        first >= Duration::from_millis(800),
        "nothing gets through the cut: first heartbeat at {first:?}"
    );
    let ping = arm(3);
    let sent = std::time::Instant::now();
    gcs.send_to(
        &encode(
            MavHeader {
                system_id: 245,
                component_id: 190,
                sequence: 0,
            },
            &ping,
        ),
        sitl_addr,
    )
    .await
    .unwrap();
    next_message(&gcs, |m| matches!(m, MavMessage::COMMAND_ACK(_))).await;
    let rtt = sent.elapsed();
    assert!(
        rtt >= Duration::from_millis(290),
        "150 ms each way: round trip {rtt:?}"
    );
    sitl.stop().await;
}

/// `tcpin:` with two clients at once, and frames split across reads.
#[tokio::test(flavor = "current_thread")]
async fn tcpin_serves_several_clients() {
    use skein_protocol::codec::StreamDecoder;
    use std::io::{Read, Write};
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let sitl = Sitl::start(&format!("tcpin:127.0.0.1:{port}"), 5, Vec::new());
    // Blocking clients on their own threads, with read timeouts.
    let client = move |send_arm: bool| {
        std::thread::spawn(move || {
            let mut s = loop {
                match std::net::TcpStream::connect(("127.0.0.1", port)) {
                    Ok(s) => break s,
                    Err(_) => std::thread::sleep(Duration::from_millis(20)),
                }
            };
            s.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
            if send_arm {
                let arm = arm(5);
                let frame = encode(
                    MavHeader {
                        system_id: 245,
                        component_id: 190,
                        sequence: 0,
                    },
                    &arm,
                );
                // Split the frame across two writes.
                s.write_all(&frame[..5]).unwrap();
                std::thread::sleep(Duration::from_millis(30));
                s.write_all(&frame[5..]).unwrap();
            }
            let (mut decoder, mut stats, mut buf) =
                (StreamDecoder::default(), DecodeStats::default(), [0u8; 4096]);
            let (mut heartbeat, mut ack) = (false, false);
            let deadline = std::time::Instant::now() + Duration::from_secs(4);
            while std::time::Instant::now() < deadline && !(heartbeat && (ack || !send_arm)) {
                if let Ok(n) = s.read(&mut buf) {
                    for (h, m) in decoder.push(&buf[..n], &mut stats) {
                        heartbeat |= matches!(m, MavMessage::HEARTBEAT(_)) && h.system_id == 5;
                        ack |= matches!(m, MavMessage::COMMAND_ACK(_));
                    }
                }
            }
            (heartbeat, ack)
        })
    };
    let (a, b) = (client(true), client(false));
    let (a, b) = (
        tokio::task::spawn_blocking(move || a.join().unwrap())
            .await
            .unwrap(),
        tokio::task::spawn_blocking(move || b.join().unwrap())
            .await
            .unwrap(),
    );
    assert_eq!(a, (true, true), "client A hears heartbeats and its ack");
    assert!(b.0, "client B hears heartbeats too");
    sitl.stop().await;
}

/// A fleet split across SITL instances: every vehicle streams on its own link and answers
/// a command sent to it, the vehicles come back in their order, and shutdown stops every
/// instance.
#[tokio::test(flavor = "current_thread")]
async fn a_fleet_split_across_instances_flies_every_vehicle() {
    let mut gcs = Vec::new();
    let mut links = Vec::new();
    let mut vehicles = Vec::new();
    for sysid in 1..=3u8 {
        let socket = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        links.push(Connection::parse(&format!("udpout:{}", socket.local_addr().unwrap())).unwrap());
        gcs.push(socket);
        let initial = PointMassState::new(
            Vec3::new(0.0, 100.0 * f64::from(sysid), 500.0),
            Vec3::new(0.0, 60.0, 0.0),
        );
        vehicles.push(Vehicle::new(VehicleConfig::px4(sysid, 1.8, initial)));
    }
    let options = options(Vec::new());
    let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        skein_sitl::net::run_instances(vehicles, &links, &options, 2, async {
            let _ = stop_rx.await;
        })
        .await
    });
    let me = MavHeader {
        system_id: 245,
        component_id: 190,
        sequence: 0,
    };
    for (k, socket) in gcs.iter().enumerate() {
        let sysid = k as u8 + 1;
        let (from, header, _) = next_message(socket, |m| matches!(m, MavMessage::HEARTBEAT(_))).await;
        assert_eq!(
            header.system_id,
            u32::from(sysid),
            "link {k} carries its own vehicle"
        );
        socket.send_to(&encode(me, &arm(sysid)), from).await.unwrap();
        let (_, header, _) = next_message(socket, |m| matches!(m, MavMessage::COMMAND_ACK(_))).await;
        assert_eq!(header.system_id, u32::from(sysid));
    }
    stop.send(()).unwrap();
    let (vehicles, stats) = timeout(Duration::from_secs(3), task)
        .await
        .expect("every instance stops on shutdown")
        .unwrap()
        .unwrap();
    let sysids: Vec<u8> = vehicles.iter().map(|v| v.config().system_id).collect();
    assert_eq!(sysids, vec![1, 2, 3]);
    assert!(stats.frames >= 3, "each instance counted what it received");
}

/// One instance that cannot open its link stops the whole run at once with that error,
/// instead of leaving the other instances flying until their duration.
#[tokio::test(flavor = "current_thread")]
async fn a_failing_instance_stops_the_run_with_its_error() {
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let sink = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let links = vec![
        Connection::parse(&format!("udpout:{}", sink.local_addr().unwrap())).unwrap(),
        Connection::parse(&format!("udpin:{}", taken.local_addr().unwrap())).unwrap(),
    ];
    let initial = PointMassState::new(Vec3::new(0.0, 0.0, 500.0), Vec3::new(0.0, 60.0, 0.0));
    let vehicles = (1..=2u8)
        .map(|sysid| Vehicle::new(VehicleConfig::px4(sysid, 1.8, initial)))
        .collect();
    let options = SitlOptions {
        speedup: 1.0,
        duration: Some(Duration::from_secs(60)),
        gcs: None,
        impairments: Vec::new(),
        seed: 1,
        probe: None,
    };
    let result = timeout(
        Duration::from_secs(3),
        skein_sitl::net::run_instances(vehicles, &links, &options, 2, std::future::pending()),
    )
    .await
    .expect("the run ends as soon as an instance fails");
    let err = result.expect_err("the port is taken");
    assert_eq!(err.kind(), std::io::ErrorKind::AddrInUse);
}

/// Vehicles that name one address share one socket (a fleet behind a router): the ground
/// station hears every one of them from that one address, a command reaches only the
/// vehicle it targets, and a broadcast reaches them all.
#[tokio::test(flavor = "current_thread")]
async fn a_fleet_on_one_address_shares_a_socket_and_routes_by_target() {
    let gcs = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let port = gcs.local_addr().unwrap().port();
    let link = Connection::parse(&format!("udpout:127.0.0.1:{port}")).unwrap();
    let initial = PointMassState::new(Vec3::new(0.0, 0.0, 500.0), Vec3::new(0.0, 60.0, 0.0));
    let vehicles: Vec<Vehicle> = (1..=3)
        .map(|sysid| Vehicle::new(VehicleConfig::px4(sysid, 1.8, initial)))
        .collect();
    let options = options(Vec::new());
    let (stop, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let links = vec![link; 3];
    let task = tokio::spawn(async move {
        run(vehicles, &links, &options, async {
            let _ = stop_rx.await;
        })
        .await
    });
    // Every vehicle's HEARTBEAT, all from one address.
    let mut sources = std::collections::BTreeMap::new();
    timeout(Duration::from_secs(5), async {
        while sources.len() < 3 {
            let (from, h, _) = next_message(&gcs, |m| matches!(m, MavMessage::HEARTBEAT(_))).await;
            sources.insert(h.system_id, from);
        }
    })
    .await
    .expect("three vehicles heard");
    let from: std::collections::BTreeSet<_> = sources.values().copied().collect();
    assert_eq!(from.len(), 1, "one socket for the fleet: {sources:?}");
    let fleet = *from.iter().next().unwrap();
    let me = MavHeader {
        system_id: 245,
        component_id: 190,
        sequence: 0,
    };
    // A command for vehicle 2: one acknowledgement, from it, and none from the others.
    gcs.send_to(&encode(me, &arm(2)), fleet).await.unwrap();
    let (_, h, _) = next_message(&gcs, |m| matches!(m, MavMessage::COMMAND_ACK(_))).await;
    assert_eq!(h.system_id, 2, "the ack comes from the vehicle addressed");
    let mut buf = vec![0u8; 4096];
    let quiet = timeout(Duration::from_millis(500), async {
        loop {
            let (n, _) = gcs.recv_from(&mut buf).await.unwrap();
            let frames = decode_datagram(&buf[..n], &mut DecodeStats::default());
            if let Some((h, _)) = frames
                .iter()
                .find(|(_, m)| matches!(m, MavMessage::COMMAND_ACK(_)))
            {
                return h.system_id;
            }
        }
    })
    .await;
    assert!(quiet.is_err(), "a second ack, from {quiet:?}");
    // A broadcast (target 0) REQUEST_MESSAGE for AUTOPILOT_VERSION: every vehicle answers.
    let request = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 148.0, // AUTOPILOT_VERSION
        command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
        target_system: 0,
        target_component: 0,
        ..COMMAND_LONG_DATA::default()
    });
    gcs.send_to(&encode(me, &request), fleet).await.unwrap();
    let mut answered = std::collections::BTreeSet::new();
    timeout(Duration::from_secs(5), async {
        while answered.len() < 3 {
            let (_, h, _) = next_message(&gcs, |m| matches!(m, MavMessage::AUTOPILOT_VERSION(_))).await;
            answered.insert(h.system_id);
        }
    })
    .await
    .expect("every vehicle answers a broadcast");
    stop.send(()).unwrap();
    let (vehicles, _) = timeout(Duration::from_secs(3), task)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert_eq!(vehicles.len(), 3);
}
