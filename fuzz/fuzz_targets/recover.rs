//! Fuzz target `recover`: [`vinescan_fuzz_harness::recover`] says what it checks.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| vinescan_fuzz_harness::recover(data));
