//! libFuzzer target `teensy_grid`: the properties of `robocap_fuzz::teensy_grid` (see that module).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| robocap_fuzz::teensy_grid::check(data));
