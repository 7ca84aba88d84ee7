//! libFuzzer target `rig_config`: the properties of `robocap_fuzz::rig_config` (see that module).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| robocap_fuzz::rig_config::check(data));
