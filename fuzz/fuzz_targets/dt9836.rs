//! Fuzz target `dt9836`: [`vinescan_fuzz_harness::dt9836`] says what it checks.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| vinescan_fuzz_harness::dt9836(data));
