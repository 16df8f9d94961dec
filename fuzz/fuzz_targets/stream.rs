#![no_main]
//! `skein::fuzzing::stream` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Err(e) = skein::fuzzing::stream(data) {
        panic!("{e}");
    }
});
