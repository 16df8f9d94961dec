#![no_main]
//! `skein::fuzzing::datagram` under libFuzzer: the first byte chooses raw bytes (even) or
//! bytes dense in real frames (odd, `skein::fuzzing::datagram_framed`). Prints the
//! datagrams and the frames found so far at every 2^20 frames.

use std::sync::atomic::{AtomicU64, Ordering};

static FRAMES: AtomicU64 = AtomicU64::new(0);
static DATAGRAMS: AtomicU64 = AtomicU64::new(0);

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let found = if mode & 1 == 1 {
        skein::fuzzing::datagram_framed(rest)
    } else {
        skein::fuzzing::datagram(rest)
    };
    match found {
        Ok(frames) => {
            let datagrams = DATAGRAMS.fetch_add(1, Ordering::Relaxed) + 1;
            let before = FRAMES.fetch_add(frames, Ordering::Relaxed);
            if (before >> 20) != ((before + frames) >> 20) {
                eprintln!("datagram: {} frames in {datagrams} datagrams", before + frames);
            }
        }
        Err(e) => panic!("{e}"),
    }
});
