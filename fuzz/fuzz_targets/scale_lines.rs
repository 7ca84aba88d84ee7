//! libFuzzer target `scale_lines`: the properties of `robocap_fuzz::scale_lines` (see that module).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| robocap_fuzz::scale_lines::check(data));
