//! Fuzz target `grbl_line`: [`vinescan_fuzz_harness::grbl_line`] says what it checks.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| vinescan_fuzz_harness::grbl_line(data));
