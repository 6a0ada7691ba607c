//! The foliage fan.

use crate::{DeviceError, DeviceInfo};
use async_trait::async_trait;

/// The fan that agitates the foliage in `agitated` phases (thesis: 2.5 m/s at the leaves).
#[async_trait]
pub trait Fan: Send + Sync {
    /// What the device says about itself.
    fn info(&self) -> DeviceInfo;

    /// Opens the fan's switch, or re-opens it after a disconnect; the fan is off
    /// afterwards.
    ///
    /// Cancel safety: cancel-safe.
    async fn open(&mut self) -> Result<(), DeviceError>;

    /// Switches the fan on or off; returns once the airflow is established or stopped.
    ///
    /// Cancel safety: cancel-safe; the fan is left in the state last reached.
    async fn set_running(&mut self, on: bool) -> Result<(), DeviceError>;
}
