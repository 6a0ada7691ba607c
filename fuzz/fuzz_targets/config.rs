//! Fuzz target `config`: [`vinescan_fuzz_harness::config`] says what it checks.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| vinescan_fuzz_harness::config(data));
