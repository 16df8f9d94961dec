#![no_main]
//! `skein::fuzzing::scenario` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Err(e) = skein::fuzzing::scenario(data) {
        panic!("{e}");
    }
});
