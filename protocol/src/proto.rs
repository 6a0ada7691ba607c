//! Protobuf messages generated at build time from `protocol/proto/` by prost + protox.
//!
//! `google.protobuf.Timestamp` is [`prost_types::Timestamp`].

#![allow(missing_docs, clippy::all)]

/// `vinescan.v1`: the project's own messages.
pub mod vinescan {
    /// Version 1 of the vinescan schemas.
    pub mod v1 {
        include!(concat!(env!("OUT_DIR"), "/vinescan.v1.rs"));
    }
}

/// Foxglove's well-known schemas, so the recordings open meaningfully in Foxglove.
pub mod foxglove {
    include!(concat!(env!("OUT_DIR"), "/foxglove.rs"));
}

pub use self::vinescan::v1;
