//! libFuzzer target `robocap_toml`: the properties of `robocap_fuzz::robocap_toml` (see that module).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| robocap_fuzz::robocap_toml::check(data));
