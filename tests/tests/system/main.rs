//! The system tests, in one test binary: each module drives the `vinescan` library or
//! binary end to end against the simulator and the device emulators, with independent
//! readers and clients (Python `mcap`, `eclipse-zenoh`, pyserial, the Foxglove web app).
//!
//! One binary rather than one per file: every test binary links zenoh and the daemon,
//! and a binary per file made a fresh `target/` several gigabytes larger and its links
//! minutes longer. Run one module with `cargo test -p vinescan-system-tests --test
//! system <module>::`.

mod acoustic_validation;
mod berries_sim;
mod control_security;
mod dt9836_emulated;
mod emulator_random_faults;
mod fault_matrix;
mod fault_policy;
mod foxglove_live;
mod foxglove_viewer;
mod gantry_control;
mod grbl_emulated;
mod grbl_pyserial;
mod live_volumes;
mod mcap_independent_reader;
mod openni2_dummy;
mod process_exports;
mod temper_emulated;
mod write_errors;
mod zenoh_live_python;
mod zenoh_router;
