//! libFuzzer target `teensy_text`: the properties of `robocap_fuzz::teensy_text` (see that module).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| robocap_fuzz::teensy_text::check(data));
