//! Fuzz target `control_request`: [`vinescan_fuzz_harness::control_request`] says what it checks.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| vinescan_fuzz_harness::control_request(data));
