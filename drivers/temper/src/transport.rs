//! The HID seam: the few calls the driver makes, behind one small trait, so that the
//! same driver code runs against a sensor (through `hidapi`, [`crate::HidapiTransport`])
//! and against the emulator in `vinescan-simulator`.
//!
//! Every call carries its own deadline: a transport never waits longer than the
//! `timeout` it was given. A read that sees no report in time is not an error of the
//! transport: it answers `Ok(None)` and the driver decides (a missing reply is
//! [`TemperError::NoReply`]; the end of a firmware name is a quiet gap). The driver
//! also bounds every call itself, so a transport that overstays its deadline is cut
//! off with [`TemperError::NoReply`].
//!
//! Cancel safety (every method): a dropped call leaves the device open and consistent;
//! a report it asked for may still arrive later, so the driver discards queued reports
//! before each query.

use crate::error::TemperError;
use async_trait::async_trait;
use std::time::Duration;

/// Which HID device to open.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HidTarget {
    /// USB vendor id.
    pub vendor_id: u16,
    /// USB product id.
    pub product_id: u16,
    /// USB interface number to use (`None`: any).
    pub interface: Option<u8>,
    /// Only the device with this serial number string.
    pub serial: Option<String>,
    /// Only the device at this platform path (`/dev/hidraw3` on Linux); when set, the
    /// ids and interface must still match what enumeration says of it.
    pub path: Option<String>,
}

impl std::fmt::Display for HidTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:04x}:{:04x}", self.vendor_id, self.product_id)?;
        if let Some(i) = self.interface {
            write!(f, " interface {i}")?;
        }
        if let Some(s) = &self.serial {
            write!(f, " serial `{s}`")?;
        }
        if let Some(p) = &self.path {
            write!(f, " at {p}")?;
        }
        Ok(())
    }
}

impl HidTarget {
    /// Whether a device as enumeration shows it is this target.
    pub fn matches(&self, d: &HidDeviceInfo) -> bool {
        d.vendor_id == self.vendor_id
            && d.product_id == self.product_id
            && self
                .interface
                .is_none_or(|i| d.interface == Some(i32::from(i)))
            && self
                .serial
                .as_ref()
                .is_none_or(|s| d.serial.as_deref() == Some(s.as_str()))
            && self.path.as_ref().is_none_or(|p| &d.path == p)
    }
}

/// An opened device as enumeration showed it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HidDeviceInfo {
    /// Platform path (`/dev/hidraw3`).
    pub path: String,
    /// USB vendor id.
    pub vendor_id: u16,
    /// USB product id.
    pub product_id: u16,
    /// USB interface number, when the platform reports it.
    pub interface: Option<i32>,
    /// Serial number string, if the device has one.
    pub serial: Option<String>,
    /// Manufacturer string, if any.
    pub manufacturer: Option<String>,
    /// Product string, if any.
    pub product: Option<String>,
}

/// A HID device: open one, write output reports, read input reports.
#[async_trait]
pub trait HidTransport: Send + Sync {
    /// Opens the one device `target` names (the first match if several do), closing
    /// any device open before. Errors: [`TemperError::NotFound`] when nothing
    /// matches, [`TemperError::Permission`] when the system refuses access.
    async fn open(
        &mut self,
        target: &HidTarget,
        timeout: Duration,
    ) -> Result<HidDeviceInfo, TemperError>;

    /// Writes one output report: `report` is the data without a report id (the
    /// transport adds report id 0 where the platform needs it).
    async fn write_report(&mut self, report: &[u8], timeout: Duration) -> Result<(), TemperError>;

    /// Reads one input report (data without a report id), waiting at most `timeout`;
    /// `Ok(None)` when none came in time. A zero `timeout` only takes what is queued.
    async fn read_report(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TemperError>;

    /// Closes the device (nothing happens if none is open).
    fn close(&mut self);
}
