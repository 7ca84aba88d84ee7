//! libFuzzer target `teensy_binary`: the properties of `robocap_fuzz::teensy_binary` (see that module).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| robocap_fuzz::teensy_binary::check(data));
