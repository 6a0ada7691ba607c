//! # vinescan-protocol
//!
//! Everything the vinescan processes agree on, with no I/O and no runtime:
//!
//! - [`proto`]: the protobuf messages generated from the versioned `.proto` files under
//!   `protocol/proto/` (`vinescan.v1.*` and the Foxglove well-known schemas), and
//!   [`schema`], their embedded `FileDescriptorSet` for self-describing recordings.
//! - [`gantry_control`]: operator commands for the gantry (control plane and CLI).
//! - [`topics`]: MCAP topic names and Zenoh key expressions (`vinescan/<rig>/<stream>`).
//! - [`config`]: the daemon configuration (`configs/*.toml`) and its validation.
//! - [`plan`]: the raster scan plan, validated against the gantry work envelope.
//! - [`capture`], [`waveform`], [`time`], [`acoustics`]: the domain types that devices
//!   produce and the scan engine records.
//! - [`convert`]: domain types to protobuf messages; [`decode`]: back, with every field
//!   checked.
//!
//! ```
//! use vinescan_protocol::{config::ScanConfig, capture::Envelope};
//! let plan = ScanConfig::default().plan(&Envelope::default()).unwrap();
//! assert_eq!(plan.points_per_phase(), 24 * 9);
//! ```

pub mod acoustics;
pub mod capture;
pub mod config;
pub mod convert;
pub mod decode;
pub mod gantry_control;
pub mod plan;
pub mod preflight;
pub mod proto;
pub mod scene3d;
pub mod schema;
pub mod time;
pub mod topics;
pub mod waveform;
