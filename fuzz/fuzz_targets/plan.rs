//! Fuzz target `plan`: [`vinescan_fuzz_harness::plan`] says what it checks.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| vinescan_fuzz_harness::plan(data));
