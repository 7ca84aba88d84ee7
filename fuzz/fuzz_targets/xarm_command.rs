//! libFuzzer target `xarm_command`: the properties of `robocap_fuzz::xarm_command` (see that module).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| robocap_fuzz::xarm_command::check(data));
