//! The fuzz targets of `fuzz/` (issue #16 §3), bounded and deterministic, on stable: each
//! driver of `skein::fuzzing` on seeded pseudo-random inputs and on a few written by hand.
//! About a minute in all in release. A failure prints the input's seed and case, so it can
//! be replayed.

use skein::fuzzing;

/// splitmix64: seeded, portable, no dependency.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn bytes(&mut self, max_len: usize) -> Vec<u8> {
        let n = (self.next() as usize) % (max_len + 1);
        (0..n).map(|_| self.next() as u8).collect()
    }
}

/// Runs `driver` on `cases` inputs of up to `max_len` bytes drawn from `seed`.
fn fuzz<T>(seed: u64, cases: usize, max_len: usize, driver: impl Fn(&[u8]) -> Result<T, String>) -> Vec<T> {
    let mut rng = Rng(seed);
    (0..cases)
        .map(|case| {
            let input = rng.bytes(max_len);
            driver(&input).unwrap_or_else(|e| panic!("seed {seed} case {case}: {e}"))
        })
        .collect()
}

/// Valid frames with junk between them: the decoders meet real frames, not only noise.
fn framed_junk(rng: &mut Rng) -> Vec<u8> {
    use mavlink::dialects::common::{MavMessage, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA};
    let mut out = Vec::new();
    for k in 0..(rng.next() % 6) {
        out.extend(rng.bytes(20));
        let header = mavlink::MavHeader {
            system_id: (rng.next() % 5) as u32,
            component_id: 1,
            sequence: k as u8,
        };
        let message = if rng.next().is_multiple_of(2) {
            MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
        } else {
            MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: rng.next() as u32,
                x: f32::from_bits(rng.next() as u32),
                ..Default::default()
            })
        };
        out.extend(skein_protocol::codec::encode(header, &message));
    }
    out
}

#[test]
fn the_datagram_decoder() {
    fuzz(1, 100_000, 600, fuzzing::datagram);
    // Bytes dense in real frames: the decoder meets many, not the few random bytes make.
    let found: u64 = fuzz(4, 20_000, 1_200, fuzzing::datagram_framed).iter().sum();
    eprintln!("datagram decoder: {found} frames in 20000 framed datagrams");
    assert!(found > 20_000, "{found}");
    let mut rng = Rng(11);
    for case in 0..5_000 {
        let input = framed_junk(&mut rng);
        fuzzing::datagram(&input).unwrap_or_else(|e| panic!("framed case {case}: {e}"));
    }
}

#[test]
fn the_stream_decoder() {
    fuzz(2, 30_000, 1_500, fuzzing::stream);
    let found: u64 = fuzz(5, 5_000, 1_500, fuzzing::stream_framed).iter().sum();
    eprintln!("stream decoder: {found} frames in 5000 framed streams");
    assert!(found > 5_000, "{found}");
    let mut rng = Rng(12);
    for case in 0..3_000 {
        let mut input = vec![(rng.next() % 40) as u8 + 1];
        input.extend(framed_junk(&mut rng));
        fuzzing::stream(&input).unwrap_or_else(|e| panic!("framed case {case}: {e}"));
    }
}

/// What the first long run found: a stream whose payloads hold whole frames, decoded
/// differently byte by byte than whole (see `skein::fuzzing::stream`).
#[test]
fn the_stream_the_fuzzer_found_with_frames_inside_frames() {
    let input = include_bytes!("fixtures/fuzz/stream-nested-frames.bin");
    fuzzing::stream(input).unwrap();
}

#[test]
fn the_bridge_core_under_structured_frames() {
    let runs = fuzz(3, 6_000, 3_000, fuzzing::bridge_core);
    let frames: u64 = runs.iter().map(|r| r.frames).sum();
    let setpoints: u64 = runs.iter().map(|r| r.setpoints).sum();
    eprintln!("bridge core: {frames} frames, {setpoints} setpoints checked");
    // Most random payloads name an enum value the dialect lacks and make no frame.
    assert!(frames > 20_000, "{frames}");
}

#[test]
fn the_bridge_core_engages_and_sends_setpoints_under_fuzz() {
    // Hand-written programs that discover and engage a vehicle, so the setpoint checks
    // see real setpoints: HEARTBEATs of a PX4 fixed-wing in AUTO.LOITER, then in
    // OFFBOARD, with samples and arbitrary frames interleaved.
    let mut rng = Rng(4);
    let mut setpoints = 0;
    for case in 0..1_000 {
        let mut program = Vec::new();
        for step in 0..60u32 {
            // Advance 20 ms.
            program.extend([0u8, 20, 0]);
            // A frame burst of one on link 0 for its own vehicle: the message is picked
            // from the interesting list by the byte after the sysid bytes.
            let hb = step % 10 == 0;
            program.extend([48u8, 0, 0, 0]);
            program.push(if hb { 0 } else { 3 }); // HEARTBEAT or LOCAL_POSITION_NED
            program.extend([0, 0]); // component 1, sequence 0
            if hb {
                // HEARTBEAT: custom_mode (OFFBOARD after 1 s), type 1, autopilot 12,
                // base_mode armed|custom, status active, version 3.
                let mode: u32 = if step < 20 { (4 << 16) | (3 << 24) } else { 6 << 16 };
                program.push(9);
                program.extend(mode.to_le_bytes());
                program.extend([1, 12, 0x81, 4, 3]);
            } else {
                program.push(28);
                program.extend((step * 20).to_le_bytes());
                for _ in 0..6 {
                    program.extend(((rng.next() % 2000) as f32 / 10.0).to_le_bytes());
                }
            }
            program.push(0); // peer 0
            if rng.next().is_multiple_of(4) {
                program.extend(rng.bytes(24));
            }
        }
        let run = fuzzing::bridge_core(&program).unwrap_or_else(|e| panic!("case {case}: {e}"));
        setpoints += run.setpoints;
    }
    eprintln!("hand-written programs: {setpoints} setpoints checked");
}

#[test]
fn the_sitl_vehicle_under_structured_frames() {
    let runs = fuzz(5, 10_000, 3_000, fuzzing::sitl_vehicle);
    let frames: u64 = runs.iter().map(|r| r.frames).sum();
    eprintln!("SITL vehicle: {frames} frames");
    assert!(frames > 50_000, "{frames}");
}

#[test]
fn the_scenario_parser_on_mutated_configs() {
    let accepted = fuzz(6, 5_000, 64, fuzzing::scenario);
    let n = accepted.iter().filter(|a| **a).count();
    eprintln!(
        "scenario: {n} of {} mutated configs accepted, all within budget",
        accepted.len()
    );
    // Text that is not TOML, and TOML that is not a scenario.
    for text in [
        "#\u{0}\u{ff}",
        "#[scenario]\nduration_s = 1e12",
        "# just a comment",
    ] {
        fuzzing::scenario(text.as_bytes()).unwrap();
    }
}
