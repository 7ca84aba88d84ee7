//! libFuzzer target `owe_calibration`: the properties of `robocap_fuzz::owe_calibration` (see that module).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| robocap_fuzz::owe_calibration::check(data));
