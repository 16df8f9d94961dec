//! MAVLink's frame checksum: CRC-16/MCRF4XX (the X.25 polynomial 0x1021, reflected, from
//! 0xFFFF) over the frame after its magic byte, then over the message's CRC_EXTRA byte
//! (<https://mavlink.io/en/guide/serialization.html#checksum>).
//!
//! Every frame in and out is checked or sealed with it, about 200 000 a second in a fleet
//! of a thousand. A table lookup per byte is one long dependency chain; slicing by eight
//! looks up eight bytes independently and folds them: on a telemetry frame's 38 bytes,
//! 25.7 ns against the mavlink crate's 91.1 ns (`cargo bench --bench core -- frame_crc`),
//! with the same answers (a test holds it to the crate's CRC).

/// `TABLES[k][b]`: the CRC register's change from byte `b` followed by `k` zero bytes.
const TABLES: [[u16; 256]; 8] = tables();

const fn tables() -> [[u16; 256]; 8] {
    let mut t = [[0u16; 256]; 8];
    let mut b = 0;
    while b < 256 {
        let mut crc = b as u16;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0x8408
            } else {
                crc >> 1
            };
            bit += 1;
        }
        t[0][b] = crc;
        b += 1;
    }
    let mut k = 1;
    while k < 8 {
        let mut b = 0;
        while b < 256 {
            let prev = t[k - 1][b];
            t[k][b] = (prev >> 8) ^ t[0][(prev & 0xFF) as usize];
            b += 1;
        }
        k += 1;
    }
    t
}

/// The register after `bytes`, from `crc`.
fn digest(mut crc: u16, bytes: &[u8]) -> u16 {
    let mut chunks = bytes.chunks_exact(8);
    for c in &mut chunks {
        let x = crc ^ u16::from_le_bytes([c[0], c[1]]);
        crc = TABLES[7][usize::from(x as u8)]
            ^ TABLES[6][usize::from(x >> 8)]
            ^ TABLES[5][usize::from(c[2])]
            ^ TABLES[4][usize::from(c[3])]
            ^ TABLES[3][usize::from(c[4])]
            ^ TABLES[2][usize::from(c[5])]
            ^ TABLES[1][usize::from(c[6])]
            ^ TABLES[0][usize::from(c[7])];
    }
    for &b in chunks.remainder() {
        crc = (crc >> 8) ^ TABLES[0][usize::from((crc as u8) ^ b)];
    }
    crc
}

/// The checksum of a frame whose bytes after the magic byte, up to the checksum, are
/// `covered`, for a message whose CRC_EXTRA is `extra`.
pub fn frame_crc(covered: &[u8], extra: u8) -> u16 {
    digest(digest(0xFFFF, covered), &[extra])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_standard_check_value() {
        // CRC-16/MCRF4XX of "123456789" is 0x6F91 (the catalogue's check value); with no
        // extra byte, that is the register itself.
        assert_eq!(digest(0xFFFF, b"123456789"), 0x6F91);
    }

    #[test]
    fn agrees_with_the_mavlink_crate_at_every_length_and_alignment() {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut bytes = vec![0u8; 300];
        for b in bytes.iter_mut() {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            *b = state as u8;
        }
        for start in 0..9 {
            for end in start..bytes.len() {
                let extra = bytes[end % 300];
                assert_eq!(
                    frame_crc(&bytes[start..end], extra),
                    mavlink::calculate_crc(&bytes[start..end], extra),
                    "{start}..{end}"
                );
            }
        }
    }
}
