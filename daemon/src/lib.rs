//! # vinescan
//!
//! The daemon and CLI. It owns the instruments behind the `vinescan-drivers` traits,
//! runs raster scans ([`engine`]), records every capture to MCAP ([`recorder`]), publishes
//! it live over Zenoh ([`live`]), and is steered over Zenoh queryables ([`control`]).
//!
//! | module | role |
//! |---|---|
//! | [`config_file`] | load and validate `configs/*.toml` with errors naming file, key, reason |
//! | [`devices`] | devices as trait objects chosen by `kind` |
//! | [`motion`] | soft limits and alarm checks in front of every gantry move |
//! | [`engine`] | the scan loop: one retry loop, deadlines, requests answered in any state |
//! | [`fault_policy`] | what each kind of device fault leads to |
//! | [`scan_run`] | one scan from metadata to a closed file |
//! | [`rig`] | the running rig: devices, session, one scan at a time |
//! | [`sinks`] | captures in domain terms, encoded once for the recorder and the live paths |
//! | [`recorder`] | MCAP writer thread, back-pressured, fail-closed |
//! | [`recorder_seal`] | after a write error, the file cut back to its last complete point and closed in place |
//! | [`live`], [`drop_queue`] | Zenoh publishers behind drop-oldest queues; schema queryables |
//! | [`foxglove_ws`] | the live view in Foxglove: a Foxglove WebSocket server |
//! | [`control`] | `control/{start,pause,resume,abort,status}`, rate-limited per verb ([`rate_limit`]) |
//! | [`session_security`] | `[zenoh]` auth, TLS and roles as Zenoh's usrpwd, TLS and access-control settings |
//! | [`certs_ops`] | `vinescan certs`: a lab's test CA and certificates |
//! | [`router_config`] | `vinescan router-config`: a `zenohd` router's config and access control for several rigs |
//! | [`cli`], [`commands`], [`progress`], [`status_json`] | the command line |
//! | [`health`], [`malloc_arenas`] | the process's memory, threads and tasks; glibc's arenas capped |

pub mod beam_pattern_ops;
pub mod berries_ops;
pub mod camera_ops;
pub mod certs_ops;
pub mod cli;
pub mod commands;
pub mod config_file;
pub mod control;
pub mod daq_ops;
pub mod device_recording;
pub mod device_report;
pub mod devices;
pub mod drivers;
pub mod drop_queue;
pub mod engine;
pub mod fault_policy;
pub mod figures;
pub mod foxglove_ws;
pub mod gantry_ops;
pub mod health;
pub mod labels_ops;
pub mod live;
pub mod live_berries;
pub mod live_volume;
pub mod malloc_arenas;
pub mod motion;
pub mod ply;
pub mod process_ops;
pub mod processing_sink;
pub mod progress;
pub mod quality_gate;
pub mod rate_limit;
pub mod recorder;
pub mod recorder_seal;
pub mod recover_ops;
pub mod resume_ops;
pub mod rig;
pub mod router_config;
pub mod scan_run;
pub mod session_security;
pub mod sim_bunch_ops;
pub mod sinks;
pub mod status_json;
pub mod volume_ply;
pub mod volume_report;
