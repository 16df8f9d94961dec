//! The ingress fuzz drivers (issue #16 §3), shared by the cargo-fuzz targets in `fuzz/`
//! and their bounded versions in `tests/fuzz_bounded.rs`.
//!
//! Each driver takes arbitrary bytes and returns `Err` with the invariant it saw broken
//! (a panic is the other failure). The structured drivers read the bytes as a program of
//! operations: advance the clock, or deliver well-formed, CRC-valid MAVLink 2 frames built
//! from an arbitrary message id, system, component and payload (MAVLink 2 zero-fills a
//! short payload, so any bytes parse into field values: NaN, infinities, absurd enums,
//! times running backwards).

use std::time::Duration;

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};
use skein_protocol::codec::{
    crc_valid_frame_len, decode_datagram_raw, encode, DecodeStats, RawFrame, StreamDecoder,
};
use skein_protocol::setpoint::{euler_from_quaternion, AttitudeSetpoint};
use skein_sitl::mapping::AirframeLimits;

use crate::bridge::core::{Core, CoreConfig, Frame};
use crate::link::Event;
use crate::scenario::Scenario;

/// Reads the fuzzer's bytes as small numbers; exhausted bytes read as zero.
struct Input<'a> {
    data: &'a [u8],
    at: usize,
}

impl<'a> Input<'a> {
    fn new(data: &'a [u8]) -> Self {
        Self { data, at: 0 }
    }

    fn done(&self) -> bool {
        self.at >= self.data.len()
    }

    fn u8(&mut self) -> u8 {
        let b = self.data.get(self.at).copied().unwrap_or(0);
        self.at += 1;
        b
    }

    fn u16(&mut self) -> u16 {
        u16::from_le_bytes([self.u8(), self.u8()])
    }

    fn bytes(&mut self, n: usize) -> &'a [u8] {
        let start = self.at.min(self.data.len());
        let end = (start + n).min(self.data.len());
        self.at = start + n;
        &self.data[start..end]
    }
}

/// Messages the bridge and the SITL act on, drawn more often than the rest.
const INTERESTING: &[u32] = &[0, 2, 30, 32, 33, 77, 82, 111, 148, 245, 11, 76, 75, 31, 24, 109];

/// An arbitrary, CRC-valid frame: its header, message and bytes. `None` when the payload
/// names an enum value the dialect lacks (the codec refuses those too).
fn frame(input: &mut Input<'_>, sysid: u8) -> Option<(MavHeader, MavMessage, Vec<u8>)> {
    let pick = input.u8();
    let id = if pick < 160 {
        INTERESTING[usize::from(pick) % INTERESTING.len()]
    } else {
        let all = MavMessage::all_ids();
        all[usize::from(input.u16()) % all.len()]
    };
    let header = MavHeader {
        system_id: u32::from(sysid),
        component_id: if input.u8() < 200 { 1 } else { input.u8() },
        sequence: input.u8(),
    };
    let len = usize::from(input.u8());
    let payload = input.bytes(len);
    let message = MavMessage::parse(MavlinkVersion::V2, id, payload).ok()?;
    let bytes = encode(header, &message);
    Some((header, message, bytes))
}

/// Bytes dense in real frames, for the decoders: the input read as a program of junk runs,
/// whole CRC-valid frames ([`frame`]), and frames with one byte changed (most then fail
/// their CRC). Random bytes alone rarely pass a CRC, so a decoder fed only those would
/// meet few frames.
pub fn framed_bytes(bytes: &[u8]) -> Vec<u8> {
    let mut input = Input::new(bytes);
    let mut out = Vec::new();
    // Below the stream driver's 16 KiB cap with a whole frame to spare.
    while !input.done() && out.len() < 15 * 1024 {
        match input.u8() {
            0..=63 => {
                let n = usize::from(input.u8() % 32);
                out.extend_from_slice(input.bytes(n));
            }
            op => {
                let sysid = input.u8();
                if let Some((_, _, mut f)) = frame(&mut input, sysid) {
                    if op >= 224 {
                        let at = usize::from(input.u8()) % f.len();
                        f[at] ^= input.u8().max(1);
                    }
                    out.extend_from_slice(&f);
                }
            }
        }
    }
    out
}

/// [`datagram`] on [`framed_bytes`] of the input.
pub fn datagram_framed(bytes: &[u8]) -> Result<u64, String> {
    datagram(&framed_bytes(bytes))
}

/// [`stream`] on the input's first byte (the chunk size) and [`framed_bytes`] of the rest.
pub fn stream_framed(bytes: &[u8]) -> Result<u64, String> {
    let Some((&chunk, rest)) = bytes.split_first() else {
        return Ok(0);
    };
    let mut input = vec![chunk];
    input.extend(framed_bytes(rest));
    stream(&input)
}

/// The datagram decoder: any bytes; every frame found is a whole CRC-valid frame whose
/// bytes lie in the datagram, and there are no more of them than the bytes allow. Returns
/// the frames found, for the long run's count.
pub fn datagram(bytes: &[u8]) -> Result<u64, String> {
    let mut stats = DecodeStats::default();
    let frames = decode_datagram_raw(bytes, &mut stats);
    if frames.len() * 12 > bytes.len() {
        return Err(format!("{} frames from {} bytes", frames.len(), bytes.len()));
    }
    for (_, _, raw) in &frames {
        let b = raw.as_bytes();
        if b.first() != Some(&0xFD) || !bytes.windows(b.len()).any(|w| w == b) {
            return Err("a frame's bytes are not in the datagram".into());
        }
    }
    Ok(frames.len() as u64)
}

/// Every CRC-valid frame in `bytes`, wherever it starts, whether its payload parses or
/// not (a decoder skips it whole either way): (start, length). Frames may overlap (a
/// payload can hold a whole frame).
fn frame_spans(bytes: &[u8]) -> Vec<(usize, usize)> {
    (0..bytes.len())
        .filter(|&p| bytes[p] == 0xFD)
        .filter_map(|p| crc_valid_frame_len(&bytes[p..]).map(|n| (p, n)))
        .collect()
}

/// The stream decoder (TCP, serial): the first byte sets a chunk size. Fed in those
/// chunks or whole, it finds only real frames of the stream, and, in order, every frame
/// that parses and overlaps no other CRC-valid frame.
///
/// (Which of two overlapping frames it takes may depend on how the bytes arrive: with a
/// frame still incomplete, the decoder jumps to a complete valid frame found later in its
/// buffer rather than wait, so that a junk magic byte announcing a long frame cannot hold
/// up the real ones. The fuzzer found such a stream: byte by byte, the frames nested in a
/// payload; whole, the frame around them. Either is a frame the sender could have sent
/// alone.)
///
/// Returns the frames the decoder found (fed whole), for the long run's count.
pub fn stream(bytes: &[u8]) -> Result<u64, String> {
    let Some((&chunk, rest)) = bytes.split_first() else {
        return Ok(0);
    };
    if rest.len() > 16 * 1024 {
        return Ok(0); // past the decoder's cap the two feeds may drop different bytes
    }
    let spans = frame_spans(rest);
    // The frames a decoder must find: those that parse and overlap no other.
    let lone: Vec<&[u8]> = spans
        .iter()
        .filter(|&&(p, n)| {
            spans
                .iter()
                .all(|&(q, m)| (q, m) == (p, n) || q >= p + n || q + m <= p)
        })
        .map(|&(p, n)| &rest[p..p + n])
        .filter(|f| !decode_datagram_raw(f, &mut DecodeStats::default()).is_empty())
        .collect();
    let real = |f: &[u8]| spans.iter().any(|&(p, n)| &rest[p..p + n] == f);
    let chunk = usize::from(chunk).max(1);
    let mut frames = 0;
    for size in [chunk, rest.len().max(1)] {
        let mut d = StreamDecoder::default();
        let mut got: Vec<Vec<u8>> = Vec::new();
        for c in rest.chunks(size) {
            got.extend(
                d.push_raw(c, &mut DecodeStats::default())
                    .into_iter()
                    .map(|(_, _, r)| r.as_bytes().to_vec()),
            );
        }
        if let Some(f) = got.iter().find(|f| !real(f)) {
            return Err(format!("chunks of {size}: a frame not in the stream: {f:?}"));
        }
        let mut found = got.iter().map(Vec::as_slice);
        if let Some(missed) = lone.iter().find(|l| !found.any(|f| f == **l)) {
            return Err(format!("chunks of {size}: missed the frame {missed:?}"));
        }
        frames = got.len() as u64;
    }
    Ok(frames)
}

/// What the bridge-core driver saw, for the fuzz statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CoreRun {
    pub frames: u64,
    pub setpoints: u64,
}

/// The paper's fault-tolerant scenario, parsed once.
fn paper() -> &'static Scenario {
    static PAPER: std::sync::OnceLock<Scenario> = std::sync::OnceLock::new();
    PAPER.get_or_init(|| {
        crate::scenario::parse(
            include_str!("../configs/paper-fault-tolerant.toml"),
            "paper-fault-tolerant.toml",
        )
        .expect("the shipped paper config parses")
    })
}

/// How far an angle decoded from the wire's f32 quaternion may lie from the f64 one
/// sent: f32 carries about 7 digits, so well under a microradian.
pub const WIRE_TOLERANCE_RAD: f64 = 1e-6;

/// A setpoint as it goes out is finite and within the airframe's limits.
fn check_setpoint(message: &MavMessage, lim: &AirframeLimits) -> Result<bool, String> {
    let MavMessage::SET_ATTITUDE_TARGET(sp) = message else {
        return Ok(false);
    };
    let q = sp.q.map(f64::from);
    let norm = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    if !(norm - 1.0).abs().lt(&1e-3) {
        return Err(format!("setpoint quaternion of norm {norm}: {sp:?}"));
    }
    let Some((roll_rad, pitch_rad, yaw_rad)) = euler_from_quaternion(q) else {
        return Err(format!("setpoint quaternion with no attitude: {sp:?}"));
    };
    let s = AttitudeSetpoint {
        roll_rad,
        pitch_rad,
        yaw_rad,
        thrust: f64::from(sp.thrust),
    };
    // The wire's quaternion is f32: a pitch at its limit comes back up to a few 1e-8 rad
    // beyond it (the fuzzer found −85.000003° against −85°). The limits hold to the
    // wire's precision, WIRE_TOLERANCE_RAD.
    let widened = AirframeLimits {
        min_pitch_rad: lim.min_pitch_rad - WIRE_TOLERANCE_RAD,
        max_pitch_rad: lim.max_pitch_rad + WIRE_TOLERANCE_RAD,
        ..*lim
    };
    if !crate::mission::expect::setpoint_in_limits(&s, &widened) {
        return Err(format!("setpoint out of limits: {s:?}"));
    }
    Ok(true)
}

/// The bridge core (four sessions on four links, the paper's fleet) fed a program of
/// frames and clock steps. Invariants at every step: no panic, every setpoint finite and
/// within limits, and a vehicle released without re-engagement is never asked to engage
/// again. Ends with a shutdown that must close within its bound.
pub fn bridge_core(bytes: &[u8]) -> Result<CoreRun, String> {
    let s = paper();
    let (cfg, _) = CoreConfig::for_scenario(s, None);
    let links = cfg.links;
    let sysids: Vec<(usize, u8)> = cfg.slots.iter().map(|sl| (sl.link, sl.system_id)).collect();
    let lim = s.airframe_limits();
    let mut core = Core::new(s, cfg);
    let mut input = Input::new(bytes);
    let mut now = Duration::ZERO;
    let mut released = vec![false; sysids.len()];
    let mut run = CoreRun::default();
    let mut batch = Vec::new();
    let mut ops = 0;
    while !input.done() && ops < 4096 {
        ops += 1;
        let op = input.u8();
        if op < 48 {
            now += Duration::from_millis(u64::from(input.u16() % 5000));
        } else {
            // A burst of 1–4 frames on one link, mostly for its own vehicles.
            let link = usize::from(input.u8()) % links;
            for _ in 0..=(op % 4) {
                let sysid = if input.u8() < 192 {
                    let own: Vec<u8> = sysids
                        .iter()
                        .filter(|(l, _)| *l == link)
                        .map(|(_, s)| *s)
                        .collect();
                    own.get(usize::from(input.u8()) % own.len().max(1))
                        .copied()
                        .unwrap_or(1)
                } else {
                    input.u8()
                };
                if let Some((header, message, bytes)) = frame(&mut input, sysid) {
                    let raw = RawFrame::new(&bytes).ok_or("an encoded frame too long")?;
                    batch.push(Frame {
                        link,
                        peer: u64::from(input.u8() % 3),
                        header,
                        message,
                        raw,
                        authenticated: true,
                    });
                    run.frames += 1;
                }
            }
            core.handle_frames(now, &mut batch);
        }
        step(&mut core, now, &lim, &mut released, &mut run)?;
    }
    core.begin_shutdown(now);
    let bound = now + core.shutdown_timeout() + crate::bridge::core::SHUTDOWN_GRACE + Duration::from_secs(1);
    while !core.is_done(now) {
        now = core
            .poll_timeout()
            .unwrap_or(bound)
            .clamp(now + Duration::from_millis(1), bound);
        step(&mut core, now, &lim, &mut released, &mut run)?;
        if now >= bound && !core.is_done(now) {
            return Err(format!("shutdown still open at {now:?}"));
        }
    }
    Ok(run)
}

/// Runs what is due, then drains and checks everything the core emits.
fn step(
    core: &mut Core,
    now: Duration,
    lim: &AirframeLimits,
    released: &mut [bool],
    run: &mut CoreRun,
) -> Result<(), String> {
    if core.poll_timeout().is_some_and(|t| t <= now) {
        core.handle_timeout(now);
    }
    while let Some(o) = core.poll_transmit() {
        if check_setpoint(&o.message, lim)? {
            run.setpoints += 1;
        }
    }
    while core.poll_relay().is_some() {}
    while let Some((k, e)) = core.poll_event() {
        match e {
            Event::Released {
                will_reengage: false, ..
            } => released[k] = true,
            Event::EngageRequested { .. } if released[k] => {
                return Err(format!("slot {} was asked to engage after its release", k + 1));
            }
            _ => {}
        }
    }
    drop(core.take_records());
    Ok(())
}

/// What the SITL-vehicle driver saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct VehicleRun {
    /// Frames delivered to the vehicle.
    pub frames: u64,
    /// Messages it sent.
    pub sent: u64,
}

/// The SITL vehicle fed a program of frames and clock steps: no panic, its true state
/// stays finite, and everything it sends encodes.
pub fn sitl_vehicle(bytes: &[u8]) -> Result<VehicleRun, String> {
    use skein_sitl::aircraft::{PointMassState, Vec3};
    use skein_sitl::vehicle::{Vehicle, VehicleConfig};
    let mut cfg = VehicleConfig::px4(
        1,
        1.8,
        PointMassState::new(Vec3::new(0.0, 0.0, 100.0), Vec3::new(0.0, 20.0, 0.0)),
    );
    // The plant at 50 Hz, not 1 kHz: messages are what is fuzzed, and the physics at the
    // default rate made nine tenths of the fuzzer's time.
    cfg.plant_dt = Duration::from_millis(20);
    let mut v = Vehicle::new(cfg);
    let mut input = Input::new(bytes);
    let mut now = Duration::ZERO;
    let mut run = VehicleRun::default();
    let mut ops = 0;
    while !input.done() && ops < 4096 {
        ops += 1;
        if input.u8() < 64 {
            // At most 0.2 s a step and two minutes a program: the plant steps at 1 kHz,
            // and time is not what is fuzzed here.
            let dt = Duration::from_millis(u64::from(input.u16() % 200));
            now = (now + dt).min(Duration::from_secs(120));
            v.step(now);
        } else {
            let sysid = input.u8();
            if let Some((h, m, bytes)) = frame(&mut input, sysid) {
                v.handle_frame(now, &h, &m, &bytes);
                run.frames += 1;
            }
        }
        while let Some(t) = v.poll_transmit(now) {
            let frame = encode(t.header, &t.message);
            if frame.len() < 12 {
                return Err(format!(
                    "{:?} encoded to {} bytes",
                    t.message.message_id(),
                    frame.len()
                ));
            }
            run.sent += 1;
        }
        while v.poll_event().is_some() {}
        let s = v.state();
        if !(s.pos_neu_m.iter().all(|x| x.is_finite()) && s.vel_neu_mps.iter().all(|x| x.is_finite())) {
            return Err(format!("the vehicle's state is not finite: {s:?}"));
        }
    }
    Ok(run)
}

/// The scenario parser, on a shipped config mutated by the bytes (or on the bytes as
/// text when they start with `#`): no panic, and a scenario it accepts implies bounded
/// work.
pub fn scenario(bytes: &[u8]) -> Result<bool, String> {
    if bytes.first() == Some(&b'#') {
        let text = String::from_utf8_lossy(bytes);
        return crate::scenario::parse(&text, "fuzz.toml")
            .map(|s| bounded(&s))
            .unwrap_or(Ok(false));
    }
    let mut t: toml::Table = include_str!("../configs/small-uav.toml")
        .parse()
        .map_err(|e| format!("the shipped config: {e}"))?;
    let mut input = Input::new(bytes);
    while !input.done() {
        mutate(&mut t, &mut input, 0);
    }
    let text = toml::to_string(&t).map_err(|e| format!("serialising: {e}"))?;
    match crate::scenario::parse(&text, "fuzz.toml") {
        Ok(s) => bounded(&s),
        Err(_) => Ok(false),
    }
}

/// An accepted scenario's run is within the work budgets.
fn bounded(s: &Scenario) -> Result<bool, String> {
    match s.work_problem(s.duration_s) {
        None => Ok(true),
        Some((field, reason)) => Err(format!("accepted, but {field}: {reason}")),
    }
}

/// One edit somewhere in `t`: a key chosen by the bytes, its value replaced, or a table
/// descended into.
fn mutate(t: &mut toml::Table, input: &mut Input<'_>, depth: usize) {
    if t.is_empty() {
        return;
    }
    let keys: Vec<String> = t.keys().cloned().collect();
    let key = &keys[usize::from(input.u8()) % keys.len()];
    let value = t.get_mut(key).expect("listed");
    match value {
        toml::Value::Table(inner) if depth < 4 && input.u8() < 200 => mutate(inner, input, depth + 1),
        toml::Value::Array(items) if !items.is_empty() && input.u8() < 128 => {
            let i = usize::from(input.u8()) % items.len();
            match &mut items[i] {
                toml::Value::Table(inner) if depth < 4 => mutate(inner, input, depth + 1),
                item => *item = arbitrary_value(input),
            }
        }
        v => *v = arbitrary_value(input),
    }
}

fn arbitrary_value(input: &mut Input<'_>) -> toml::Value {
    const NUMBERS: &[f64] = &[
        0.0,
        -1.0,
        1e-300,
        1e12,
        1e308,
        -1e308,
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        86_400.0,
        86_400.1,
        100_000.0,
        1e5 + 1.0,
        0.5,
        3600.0,
        3600.5,
        255.0,
        256.0,
    ];
    match input.u8() % 6 {
        0 => toml::Value::Float(NUMBERS[usize::from(input.u8()) % NUMBERS.len()]),
        1 => toml::Value::Float(f64::from_bits(
            u64::from(input.u16()) << 48 | u64::from(input.u16()),
        )),
        2 => toml::Value::Integer(i64::from(input.u16() as i16) * i64::from(input.u8())),
        3 => toml::Value::Boolean(input.u8().is_multiple_of(2)),
        4 => {
            let n = usize::from(input.u8() % 16);
            toml::Value::String(String::from_utf8_lossy(input.bytes(n)).into())
        }
        _ => toml::Value::Array(
            (0..input.u8() % 4)
                .map(|_| toml::Value::Float(f64::from(input.u16())))
                .collect(),
        ),
    }
}
