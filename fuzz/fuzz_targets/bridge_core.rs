#![no_main]
//! `skein::fuzzing::bridge_core` under libFuzzer; prints the frames delivered so far at
//! every 2^20 of them.

use std::sync::atomic::{AtomicU64, Ordering};

static FRAMES: AtomicU64 = AtomicU64::new(0);
static SETPOINTS: AtomicU64 = AtomicU64::new(0);

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    match skein::fuzzing::bridge_core(data) {
        Ok(run) => {
            let before = FRAMES.fetch_add(run.frames, Ordering::Relaxed);
            let sp = SETPOINTS.fetch_add(run.setpoints, Ordering::Relaxed) + run.setpoints;
            if (before >> 20) != ((before + run.frames) >> 20) {
                eprintln!("bridge_core: {} frames, {sp} setpoints checked", before + run.frames);
            }
        }
        Err(e) => panic!("{e}"),
    }
});
