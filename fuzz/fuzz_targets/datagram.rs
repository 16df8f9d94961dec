#![no_main]
//! `skein::fuzzing::datagram` under libFuzzer.

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Err(e) = skein::fuzzing::datagram(data) {
        panic!("{e}");
    }
});
