//! libFuzzer target `model_card`: the properties of `robocap_fuzz::model_card` (see that module).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| robocap_fuzz::model_card::check(data));
