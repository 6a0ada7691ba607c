//! Fuzz target `hid_report`: [`vinescan_fuzz_harness::hid_report`] says what it checks.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| vinescan_fuzz_harness::hid_report(data));
