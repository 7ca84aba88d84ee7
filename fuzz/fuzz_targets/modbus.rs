//! libFuzzer target `modbus`: the properties of `robocap_fuzz::modbus` (see that module).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| robocap_fuzz::modbus::check(data));
