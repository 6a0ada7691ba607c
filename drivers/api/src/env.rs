//! The environment sensor.

use crate::{DeviceError, DeviceInfo};
use async_trait::async_trait;
use vinescan_protocol::capture::EnvReading;

/// An air-temperature (and possibly humidity) sensor, read for the speed of sound.
#[async_trait]
pub trait EnvSensor: Send + Sync {
    /// What the device says about itself.
    fn info(&self) -> DeviceInfo;

    /// Opens the sensor, or re-opens it after a disconnect.
    ///
    /// Cancel safety: cancel-safe.
    async fn open(&mut self) -> Result<(), DeviceError>;

    /// One reading.
    ///
    /// Cancel safety: cancel-safe.
    async fn read(&mut self) -> Result<EnvReading, DeviceError>;
}
