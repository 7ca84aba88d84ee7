//! libFuzzer target `xarm_report`: the properties of `robocap_fuzz::xarm_report` (see that module).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| robocap_fuzz::xarm_report::check(data));
