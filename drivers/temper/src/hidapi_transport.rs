//! [`HidTransport`] through the `hidapi` crate (hidraw backend on Linux).
//!
//! hidapi's calls block, so each runs on tokio's blocking pool
//! ([`tokio::task::spawn_blocking`]) and is bounded twice: reads by hidapi's own
//! timeout, and every call by a tokio timeout of its deadline plus [`GRACE`]. A call
//! cut off that way (a write the kernel never completes) leaves its blocking thread
//! running until hidapi returns; the transport then drops the device (closed once that
//! thread lets go of it) and later calls fail with [`TemperError::NotOpen`] until it
//! is opened again.

use crate::error::TemperError;
use crate::transport::{HidDeviceInfo, HidTarget, HidTransport};
use async_trait::async_trait;
use hidapi::{HidApi, HidDevice, HidError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Extra time granted to a blocking call beyond its deadline before it is abandoned.
pub const GRACE: Duration = Duration::from_millis(250);

/// Largest input report read, bytes (a full-speed interrupt packet).
const MAX_REPORT: usize = 64;

/// The real HID backend.
#[derive(Debug, Default)]
pub struct HidapiTransport {
    device: Option<Open>,
}

#[derive(Debug)]
struct Open {
    handle: Arc<Mutex<HidDevice>>,
    name: String,
}

impl HidapiTransport {
    /// A transport with no device open yet (no I/O).
    pub fn new() -> Self {
        Self::default()
    }

    fn open_device(&self) -> Result<(Arc<Mutex<HidDevice>>, String), TemperError> {
        self.device
            .as_ref()
            .map(|o| (Arc::clone(&o.handle), o.name.clone()))
            .ok_or(TemperError::NotOpen)
    }
}

/// Runs `f` on the blocking pool, bounded by `deadline` + [`GRACE`]; `None` when cut
/// off.
async fn bounded<T: Send + 'static>(
    deadline: Duration,
    f: impl FnOnce() -> T + Send + 'static,
) -> Option<Result<T, tokio::task::JoinError>> {
    tokio::time::timeout(
        deadline.saturating_add(GRACE),
        tokio::task::spawn_blocking(f),
    )
    .await
    .ok()
}

/// The panic of a blocking task, in words.
fn crashed(name: &str, e: &tokio::task::JoinError) -> TemperError {
    TemperError::Disconnected {
        device: name.to_owned(),
        reason: format!("the HID call did not finish ({e})"),
    }
}

fn info_of(d: &hidapi::DeviceInfo) -> HidDeviceInfo {
    HidDeviceInfo {
        path: d.path().to_string_lossy().into_owned(),
        vendor_id: d.vendor_id(),
        product_id: d.product_id(),
        interface: Some(d.interface_number()).filter(|&i| i >= 0),
        serial: d
            .serial_number()
            .map(str::to_owned)
            .filter(|s| !s.is_empty()),
        manufacturer: d.manufacturer_string().map(str::to_owned),
        product: d.product_string().map(str::to_owned),
    }
}

/// Enumerates, picks the first match and opens it (blocking).
fn open_blocking(target: &HidTarget) -> Result<(HidDevice, HidDeviceInfo), TemperError> {
    let api = HidApi::new().map_err(|e| TemperError::HidUnavailable {
        reason: hid_reason(&e),
    })?;
    let found = api
        .device_list()
        .find(|d| target.matches(&info_of(d)))
        .ok_or_else(|| TemperError::NotFound {
            wanted: target.to_string(),
        })?;
    let info = info_of(found);
    let device = found
        .open_device(&api)
        .map_err(|e| open_error(&info.path, &e))?;
    // Non-blocking reads are never used: every read passes its timeout.
    Ok((device, info))
}

/// A failure to open `path`, in words and kind.
fn open_error(path: &str, e: &HidError) -> TemperError {
    let reason = hid_reason(e);
    let denied = match e {
        HidError::IoError { error } => error.kind() == std::io::ErrorKind::PermissionDenied,
        _ => {
            let r = reason.to_ascii_lowercase();
            r.contains("permission denied") || r.contains("access denied")
        }
    };
    if denied {
        TemperError::Permission {
            device: path.to_owned(),
        }
    } else {
        TemperError::Open {
            device: path.to_owned(),
            reason,
        }
    }
}

/// A hidapi error in words, without its `hidapi error:` prefix or OS error tail.
fn hid_reason(e: &HidError) -> String {
    let s = match e {
        HidError::HidApiError { message } => message.clone(),
        HidError::HidApiErrorEmpty => "no reason given".to_owned(),
        HidError::InitializationError => "hidapi could not initialise".to_owned(),
        HidError::IoError { error } => error.to_string(),
        other => other.to_string(),
    };
    match s.find(" (os error") {
        Some(i) => s[..i].to_owned(),
        None => s,
    }
}

/// An I/O failure on an open device: it is gone.
fn io_error(name: &str, what: &str, e: &HidError) -> TemperError {
    TemperError::Disconnected {
        device: name.to_owned(),
        reason: format!("{what} failed ({}; unplugged?)", hid_reason(e)),
    }
}

#[async_trait]
impl HidTransport for HidapiTransport {
    async fn open(
        &mut self,
        target: &HidTarget,
        timeout: Duration,
    ) -> Result<HidDeviceInfo, TemperError> {
        self.close();
        let t = target.clone();
        match bounded(timeout, move || open_blocking(&t)).await {
            None => Err(TemperError::NoReply {
                what: format!("opening USB HID {target}"),
                waited: timeout,
            }),
            Some(Err(e)) => Err(crashed(&target.to_string(), &e)),
            Some(Ok(Err(e))) => Err(e),
            Some(Ok(Ok((device, info)))) => {
                self.device = Some(Open {
                    handle: Arc::new(Mutex::new(device)),
                    name: info.path.clone(),
                });
                Ok(info)
            }
        }
    }

    async fn write_report(&mut self, report: &[u8], timeout: Duration) -> Result<(), TemperError> {
        let (handle, name) = self.open_device()?;
        let mut data = Vec::with_capacity(report.len() + 1);
        data.push(0); // report id 0: the sensor's reports are unnumbered
        data.extend_from_slice(report);
        let want = data.len();
        let result = bounded(timeout, move || {
            let d = handle.lock().map_err(|_| HidError::HidApiErrorEmpty)?;
            d.write(&data)
        })
        .await;
        match result {
            None => {
                self.close();
                Err(TemperError::NoReply {
                    what: format!("writing a report to {name}"),
                    waited: timeout,
                })
            }
            Some(Err(e)) => Err(crashed(&name, &e)),
            Some(Ok(Err(e))) => {
                self.close();
                Err(io_error(&name, "writing a report", &e))
            }
            Some(Ok(Ok(n))) if n < want => Err(TemperError::Disconnected {
                device: name,
                reason: format!("only {n} of {want} bytes of a report were written"),
            }),
            Some(Ok(Ok(_))) => Ok(()),
        }
    }

    async fn read_report(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TemperError> {
        let (handle, name) = self.open_device()?;
        let ms = i32::try_from(timeout.as_millis()).unwrap_or(i32::MAX);
        let result = bounded(timeout, move || {
            let d = handle.lock().map_err(|_| HidError::HidApiErrorEmpty)?;
            let mut buf = [0u8; MAX_REPORT];
            let n = d.read_timeout(&mut buf, ms)?;
            Ok::<Vec<u8>, HidError>(buf[..n].to_vec())
        })
        .await;
        match result {
            None => {
                self.close();
                Err(TemperError::NoReply {
                    what: format!("reading a report from {name}"),
                    waited: timeout,
                })
            }
            Some(Err(e)) => Err(crashed(&name, &e)),
            Some(Ok(Err(e))) => {
                self.close();
                Err(io_error(&name, "reading a report", &e))
            }
            Some(Ok(Ok(v))) if v.is_empty() => Ok(None),
            Some(Ok(Ok(v))) => Ok(Some(v)),
        }
    }

    fn close(&mut self) {
        self.device = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_drivers::{DriverError, ErrorKind};

    #[test]
    fn hid_errors_read_as_words() {
        let e = open_error(
            "/dev/hidraw3",
            &HidError::IoError {
                error: std::io::Error::from_raw_os_error(13),
            },
        );
        assert_eq!(e.kind(), ErrorKind::NotReady);
        assert!(e.to_string().contains("permission denied"), "{e}");
        let e = open_error(
            "/dev/hidraw3",
            &HidError::HidApiError {
                message: "Input/output error (os error 5)".into(),
            },
        );
        assert_eq!(e.kind(), ErrorKind::Disconnected);
        assert_eq!(
            e.to_string(),
            "TEMPer sensor /dev/hidraw3: cannot open it (Input/output error)"
        );
    }

    #[tokio::test]
    async fn calls_before_open_say_so() {
        let mut t = HidapiTransport::new();
        let e = t
            .write_report(&[0; 8], Duration::from_millis(10))
            .await
            .unwrap_err();
        assert_eq!(e, TemperError::NotOpen);
        let e = t.read_report(Duration::from_millis(10)).await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Disconnected);
    }
}
