//! What a device table leaves to its driver: the driver's name (`kind`) and the keys only
//! that driver understands.
//!
//! A `[devices.<role>]` table holds two kinds of keys. The daemon's own (deadlines, soft
//! limits, feed rate, image size) are typed fields of the table's struct and mean the same
//! for every driver. Every other key belongs to the driver `kind` names and is kept here,
//! untyped, as [`DriverSettings`]: the driver's crate parses it into its own config struct
//! (rejecting unknown keys, naming the key at fault), so this crate, which every client
//! links, does not grow a section per driver. The daemon's driver registry knows which
//! `kind`s a build has; this crate only knows the simulator (`"sim"`, the default) and, for
//! optional roles, `"none"`.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;

/// A device table's keys that belong to its driver, by key, as written.
pub type DriverSettings = BTreeMap<String, serde_json::Value>;

/// The name of the driver that runs a device: `kind` in its table.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(transparent)]
pub struct DriverKind(String);

impl DriverKind {
    /// The simulator's name.
    pub const SIM: &'static str = "sim";
    /// No device (optional roles only).
    pub const NONE: &'static str = "none";

    /// The simulator.
    pub fn sim() -> Self {
        Self(Self::SIM.into())
    }

    /// No device.
    pub fn none() -> Self {
        Self(Self::NONE.into())
    }

    /// The name as written.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// Whether this is `"none"`: the rig has no such device.
    pub fn is_none(&self) -> bool {
        self.0 == Self::NONE
    }
}

impl Default for DriverKind {
    fn default() -> Self {
        Self::sim()
    }
}

impl From<&str> for DriverKind {
    fn from(s: &str) -> Self {
        Self(s.into())
    }
}

impl fmt::Display for DriverKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}
