//! libFuzzer target `dataset_trial`: the properties of `robocap_fuzz::dataset_trial` (see that module).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| robocap_fuzz::dataset_trial::check(data));
