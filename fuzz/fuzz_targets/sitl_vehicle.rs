#![no_main]
//! `skein::fuzzing::sitl_vehicle` under libFuzzer; prints the frames delivered so far at
//! every 2^20 of them.

use std::sync::atomic::{AtomicU64, Ordering};

static FRAMES: AtomicU64 = AtomicU64::new(0);

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    match skein::fuzzing::sitl_vehicle(data) {
        Ok(run) => {
            let before = FRAMES.fetch_add(run.frames, Ordering::Relaxed);
            if (before >> 20) != ((before + run.frames) >> 20) {
                eprintln!("sitl_vehicle: {} frames", before + run.frames);
            }
        }
        Err(e) => panic!("{e}"),
    }
});
