//! The real transport: [`NusbBus`] and the device it opens, on the pure-Rust `nusb`
//! crate (Linux usbfs, no libusb).
//!
//! ## Setup
//! On Linux the board's device node belongs to root until a udev rule hands it to a
//! group: install `configs/99-vinescan.rules` (the file says how) and add the user to
//! `plugdev`. Without it, [`UsbBus::open`] fails with [`TransportError::Permission`].
//!
//! ## Runtime
//! Every method must run inside a tokio runtime: opening and claiming are blocking
//! system calls and go to [`tokio::task::spawn_blocking`]; transfers are `nusb`'s own
//! futures (driven by its event thread), raced against [`tokio::time::timeout`].
//!
//! ## Deadlines and cancellation
//! - Enumeration and opening are bounded by [`OPEN_TIMEOUT`].
//! - A control transfer carries its timeout to the kernel, and the wait for it is
//!   bounded by that timeout plus [`CANCEL_GRACE`].
//! - A bulk transfer that has not completed by its timeout is cancelled, and the
//!   cancellation is awaited for at most [`CANCEL_GRACE`]; the call then returns
//!   [`TransportError::Timeout`]. Should the kernel not hand the cancelled transfer
//!   back in that time, the next transfer on the endpoint first collects it (bounded
//!   the same way) so that its answer is never taken for the stale one's.
//! - The futures are not cancel-safe beyond that: dropping a `bulk_*` future mid-way
//!   leaves the transfer pending on the endpoint, to be collected and discarded by
//!   the next call.
//!
//! ## Error mapping
//! `nusb` folds EOVERFLOW, EPROTO and EILSEQ into one "fault". On an IN endpoint
//! overflow (babble) is by far the likeliest, so a fault there is reported as
//! [`TransportError::Babble`]; on OUT and control transfers it is
//! [`TransportError::Other`]. An IN transfer that brings more than the `max_len`
//! asked for (the request is rounded up to whole packets) is also `Babble`.

use std::collections::HashMap;
use std::future::IntoFuture;
use std::time::Duration;

use async_trait::async_trait;
use nusb::transfer::{Buffer, Bulk, ControlOut, ControlType, In, Out, Recipient, TransferError};
use nusb::MaybeFuture;

use crate::transport::{Endpoint, TransportError, UsbBus, UsbDevice, UsbId, VendorRequest};

/// The longest enumeration or opening (with the claim of interface 0) may take.
pub const OPEN_TIMEOUT: Duration = Duration::from_secs(5);

/// How long a timed-out transfer's cancellation is awaited.
pub const CANCEL_GRACE: Duration = Duration::from_secs(1);

/// The interface every DT9836 transfer goes through.
const INTERFACE: u8 = 0;

/// Enumerates and opens real USB devices through `nusb`.
///
/// ```no_run
/// # async fn f() -> Result<(), vinescan_dt9836::transport::TransportError> {
/// use vinescan_dt9836::transport::UsbBus;
/// use vinescan_dt9836::usb_nusb::NusbBus;
///
/// let bus = NusbBus::new();
/// for id in bus.find(0x0867).await? {
///     println!("{id} serial {:?}", id.serial);
/// }
/// # Ok(()) }
/// ```
#[derive(Debug, Clone, Default)]
pub struct NusbBus {
    _private: (),
}

impl NusbBus {
    /// The system's USB buses.
    pub fn new() -> Self {
        Self::default()
    }
}

#[async_trait]
impl UsbBus for NusbBus {
    async fn find(&self, vendor_id: u16) -> Result<Vec<UsbId>, TransportError> {
        let what = format!("listing USB devices of vendor {vendor_id:04x}");
        blocking(&what, move || {
            let devices = nusb::list_devices().wait().map_err(|e| {
                list_error(
                    &format!("listing USB devices of vendor {vendor_id:04x}"),
                    &e,
                )
            })?;
            Ok(devices
                .filter(|d| d.vendor_id() == vendor_id)
                .map(|d| usb_id(&d))
                .collect())
        })
        .await
    }

    async fn open(&self, id: &UsbId) -> Result<Box<dyn UsbDevice>, TransportError> {
        let what = format!("opening USB device {id}");
        let wanted = id.clone();
        let w = what.clone();
        let (device, interface) = blocking(&what, move || {
            let info = nusb::list_devices()
                .wait()
                .map_err(|e| list_error(&w, &e))?
                .find(|d| {
                    let found = usb_id(d);
                    found.bus == wanted.bus
                        && found.address == wanted.address
                        && found.vendor_id == wanted.vendor_id
                        && found.product_id == wanted.product_id
                })
                .ok_or_else(|| TransportError::Disconnected(w.clone()))?;
            let device = info.open().wait().map_err(|e| open_error(&w, &e))?;
            let interface = device
                .claim_interface(INTERFACE)
                .wait()
                .map_err(|e| open_error(&format!("{w}: claiming interface 0"), &e))?;
            Ok((device, interface))
        })
        .await?;
        Ok(Box::new(NusbDevice {
            id: id.clone(),
            _device: device,
            interface,
            outs: HashMap::new(),
            ins: HashMap::new(),
        }))
    }
}

/// An opened device with interface 0 claimed; endpoints are opened on first use
/// (a board still without its firmware has none of the DT9836's endpoints).
struct NusbDevice {
    id: UsbId,
    /// Kept so the device stays open as long as the interface.
    _device: nusb::Device,
    interface: nusb::Interface,
    outs: HashMap<Endpoint, nusb::Endpoint<Bulk, Out>>,
    ins: HashMap<Endpoint, nusb::Endpoint<Bulk, In>>,
}

impl NusbDevice {
    fn describe(&self, action: &str) -> String {
        format!("{} {action}", self.id)
    }

    fn out_endpoint(
        &mut self,
        endpoint: Endpoint,
    ) -> Result<&mut nusb::Endpoint<Bulk, Out>, TransportError> {
        if endpoint.is_in() {
            return Err(TransportError::Other {
                what: self.describe(&format!("writing {}", endpoint.name())),
                reason: "it is an IN endpoint".into(),
            });
        }
        if !self.outs.contains_key(&endpoint) {
            let ep = self
                .interface
                .endpoint::<Bulk, Out>(endpoint.address())
                .map_err(|e| endpoint_error(&self.describe(endpoint.name()), &e))?;
            self.outs.insert(endpoint, ep);
        }
        self.outs
            .get_mut(&endpoint)
            .ok_or_else(|| TransportError::Other {
                what: format!("{} {}", self.id, endpoint.name()),
                reason: "the endpoint was opened but is not held".into(),
            })
    }

    fn in_endpoint(
        &mut self,
        endpoint: Endpoint,
    ) -> Result<&mut nusb::Endpoint<Bulk, In>, TransportError> {
        if !endpoint.is_in() {
            return Err(TransportError::Other {
                what: self.describe(&format!("reading {}", endpoint.name())),
                reason: "it is an OUT endpoint".into(),
            });
        }
        if !self.ins.contains_key(&endpoint) {
            let ep = self
                .interface
                .endpoint::<Bulk, In>(endpoint.address())
                .map_err(|e| endpoint_error(&self.describe(endpoint.name()), &e))?;
            self.ins.insert(endpoint, ep);
        }
        self.ins
            .get_mut(&endpoint)
            .ok_or_else(|| TransportError::Other {
                what: format!("{} {}", self.id, endpoint.name()),
                reason: "the endpoint was opened but is not held".into(),
            })
    }
}

#[async_trait]
impl UsbDevice for NusbDevice {
    fn id(&self) -> &UsbId {
        &self.id
    }

    async fn control_out(
        &mut self,
        request: VendorRequest,
        data: &[u8],
        timeout: Duration,
    ) -> Result<(), TransportError> {
        let what = self.describe(&format!(
            "vendor request 0x{:02X} at 0x{:04X} ({} bytes)",
            request.request,
            request.value,
            data.len()
        ));
        if u16::try_from(data.len()).is_err() {
            return Err(TransportError::Other {
                what,
                reason: "a control transfer carries at most 65535 bytes".into(),
            });
        }
        let transfer = self.interface.control_out(
            ControlOut {
                control_type: ControlType::Vendor,
                recipient: Recipient::Device,
                request: request.request,
                value: request.value,
                index: request.index,
                data,
            },
            timeout,
        );
        match tokio::time::timeout(timeout + CANCEL_GRACE, transfer.into_future()).await {
            Err(_) => Err(TransportError::Timeout { what, timeout }),
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(transfer_error(what, timeout, e, false)),
        }
    }

    async fn bulk_out(
        &mut self,
        endpoint: Endpoint,
        data: &[u8],
        timeout: Duration,
    ) -> Result<(), TransportError> {
        let what = self.describe(&format!(
            "writing {} bytes to {}",
            data.len(),
            endpoint.name()
        ));
        let ep = self.out_endpoint(endpoint)?;
        collect_stale(ep).await;
        ep.submit(Buffer::from(data.to_vec()));
        let done = complete(ep, timeout, &what).await?;
        done.status
            .map_err(|e| transfer_error(what.clone(), timeout, e, false))?;
        if done.actual_len != data.len() {
            return Err(TransportError::Other {
                what,
                reason: format!("only {} bytes went out", done.actual_len),
            });
        }
        Ok(())
    }

    async fn bulk_in(
        &mut self,
        endpoint: Endpoint,
        max_len: usize,
        timeout: Duration,
    ) -> Result<Vec<u8>, TransportError> {
        let what = self.describe(&format!(
            "reading up to {max_len} bytes from {}",
            endpoint.name()
        ));
        let ep = self.in_endpoint(endpoint)?;
        collect_stale(ep).await;
        // nusb wants whole packets; a short packet still ends the transfer early.
        let packet = ep.max_packet_size().max(1);
        let requested = max_len.max(1).div_ceil(packet) * packet;
        ep.submit(Buffer::new(requested));
        let done = complete(ep, timeout, &what).await?;
        done.status
            .map_err(|e| transfer_error(what.clone(), timeout, e, true))?;
        if done.actual_len > max_len {
            return Err(TransportError::Babble(format!(
                "{what}: {} bytes came",
                done.actual_len
            )));
        }
        let mut data = done.buffer.into_vec();
        data.truncate(done.actual_len);
        Ok(data)
    }

    async fn clear_halt(&mut self, endpoint: Endpoint) -> Result<(), TransportError> {
        let what = self.describe(&format!("clearing the halt of {}", endpoint.name()));
        let w = what.clone();
        let result = if endpoint.is_in() {
            let ep = self.in_endpoint(endpoint)?;
            collect_stale(ep).await;
            tokio::time::timeout(OPEN_TIMEOUT, ep.clear_halt().into_future()).await
        } else {
            let ep = self.out_endpoint(endpoint)?;
            collect_stale(ep).await;
            tokio::time::timeout(OPEN_TIMEOUT, ep.clear_halt().into_future()).await
        };
        match result {
            Err(_) => Err(TransportError::Timeout {
                what: w,
                timeout: OPEN_TIMEOUT,
            }),
            Ok(r) => r.map_err(|e| open_error(&what, &e)),
        }
    }
}

/// Collects (and drops) transfers a timed-out call left pending, for at most
/// [`CANCEL_GRACE`] each.
async fn collect_stale<D: nusb::transfer::EndpointDirection>(ep: &mut nusb::Endpoint<Bulk, D>) {
    while ep.pending() > 0 {
        ep.cancel_all();
        if tokio::time::timeout(CANCEL_GRACE, ep.next_complete())
            .await
            .is_err()
        {
            return;
        }
    }
}

/// Waits for the one submitted transfer, cancelling it at `timeout`.
async fn complete<D: nusb::transfer::EndpointDirection>(
    ep: &mut nusb::Endpoint<Bulk, D>,
    timeout: Duration,
    what: &str,
) -> Result<nusb::transfer::Completion, TransportError> {
    match tokio::time::timeout(timeout, ep.next_complete()).await {
        Ok(done) => Ok(done),
        Err(_) => {
            ep.cancel_all();
            // Collected now if the kernel is quick; else by the next call.
            let _ = tokio::time::timeout(CANCEL_GRACE, ep.next_complete()).await;
            Err(TransportError::Timeout {
                what: what.to_owned(),
                timeout,
            })
        }
    }
}

/// Runs a blocking `nusb` call on tokio's blocking pool, bounded by [`OPEN_TIMEOUT`].
async fn blocking<T: Send + 'static>(
    what: &str,
    f: impl FnOnce() -> Result<T, TransportError> + Send + 'static,
) -> Result<T, TransportError> {
    match tokio::time::timeout(OPEN_TIMEOUT, tokio::task::spawn_blocking(f)).await {
        Err(_) => Err(TransportError::Timeout {
            what: what.to_owned(),
            timeout: OPEN_TIMEOUT,
        }),
        Ok(Err(join)) => Err(TransportError::Other {
            what: what.to_owned(),
            reason: format!("the USB call did not finish ({join})"),
        }),
        Ok(Ok(result)) => result,
    }
}

/// A device's identity as the trait has it.
fn usb_id(d: &nusb::DeviceInfo) -> UsbId {
    UsbId {
        // `bus_id` is the bus number in decimal on Linux.
        bus: d.bus_id().parse().unwrap_or(0),
        address: d.device_address(),
        vendor_id: d.vendor_id(),
        product_id: d.product_id(),
        serial: d.serial_number().map(str::to_owned),
    }
}

/// The OS error code in words, for messages.
fn os_code(e: &nusb::Error) -> String {
    match e.os_error() {
        Some(code) => format!(" (OS error {code})"),
        None => String::new(),
    }
}

/// Enumeration failed.
fn list_error(what: &str, e: &nusb::Error) -> TransportError {
    match e.kind() {
        nusb::ErrorKind::PermissionDenied => TransportError::Permission(what.to_owned()),
        _ if e.os_error() == Some(2) => TransportError::Other {
            what: what.to_owned(),
            reason: "this system shows no USB bus (no /sys/bus/usb/devices: no USB support \
                     in this kernel, or a container without /sys/bus/usb)"
                .into(),
        },
        _ => TransportError::Other {
            what: what.to_owned(),
            reason: format!("the system's USB device list cannot be read{}", os_code(e)),
        },
    }
}

/// Opening a device, claiming its interface or clearing a halt failed.
fn open_error(what: &str, e: &nusb::Error) -> TransportError {
    match e.kind() {
        nusb::ErrorKind::PermissionDenied => TransportError::Permission(what.to_owned()),
        nusb::ErrorKind::Busy => TransportError::Busy(what.to_owned()),
        nusb::ErrorKind::Disconnected => TransportError::Disconnected(what.to_owned()),
        nusb::ErrorKind::NotFound => TransportError::Other {
            what: what.to_owned(),
            reason: format!("the device has no such interface or setting{}", os_code(e)),
        },
        _ => TransportError::Other {
            what: what.to_owned(),
            reason: format!("the USB stack refused{}", os_code(e)),
        },
    }
}

/// Opening an endpoint of the claimed interface failed.
fn endpoint_error(what: &str, e: &nusb::Error) -> TransportError {
    match e.kind() {
        nusb::ErrorKind::NotFound => TransportError::Other {
            what: what.to_owned(),
            reason: "interface 0 has no such bulk endpoint (is the board's firmware loaded?)"
                .into(),
        },
        nusb::ErrorKind::Busy => TransportError::Busy(what.to_owned()),
        _ => TransportError::Other {
            what: what.to_owned(),
            reason: "interface 0 has it, but not as a bulk endpoint of that direction".into(),
        },
    }
}

/// A transfer's failure in the trait's words.
fn transfer_error(
    what: String,
    timeout: Duration,
    e: TransferError,
    is_in: bool,
) -> TransportError {
    match e {
        // nusb reports the kernel's own timeout (ETIMEDOUT) as a cancellation.
        TransferError::Cancelled => TransportError::Timeout { what, timeout },
        TransferError::Stall => TransportError::Stall(what),
        TransferError::Disconnected => TransportError::Disconnected(what),
        TransferError::Fault if is_in => TransportError::Babble(what),
        TransferError::Fault => TransportError::Other {
            what,
            reason: "the transfer failed on the wire (CRC, bit-stuffing or protocol error)".into(),
        },
        TransferError::InvalidArgument => TransportError::Other {
            what,
            reason: "the USB stack refused the transfer as invalid".into(),
        },
        TransferError::Unknown(code) => TransportError::Other {
            what,
            reason: format!("the USB stack failed it (OS error {code})"),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send_sync<T: Send + Sync>() {}

    #[test]
    fn handles_cross_tasks() {
        assert_send_sync::<NusbBus>();
        assert_send_sync::<NusbDevice>();
    }

    /// This machine has no DT9836: the list is empty, or, where the sandbox shows no
    /// USB bus at all, a clear error (never a panic).
    #[tokio::test]
    async fn find_without_a_board_is_empty_or_a_clear_error() {
        match NusbBus::new().find(0x0867).await {
            Ok(found) => assert!(found.is_empty(), "unexpected DT9836: {found:?}"),
            Err(e) => {
                let text = e.to_string();
                eprintln!("find: {text}");
                assert!(
                    text.starts_with("listing USB devices of vendor 0867"),
                    "{text}"
                );
                assert!(!text.contains("failed to read sysfs"), "{text}");
            }
        }
    }

    #[tokio::test]
    async fn opening_a_device_that_is_not_there_is_disconnected_or_clear() {
        let id = UsbId {
            bus: 250,
            address: 127,
            vendor_id: 0x0867,
            product_id: 0x9836,
            serial: None,
        };
        match NusbBus::new().open(&id).await {
            Ok(_) => panic!("opened a board that does not exist"),
            Err(TransportError::Disconnected(what)) => assert!(what.contains("0867:9836")),
            Err(TransportError::Other { what, .. }) => assert!(what.contains("0867:9836")),
            Err(other) => panic!("unexpected error: {other}"),
        }
    }

    #[test]
    fn transfer_errors_in_words() {
        let t = Duration::from_secs(5);
        let w = || "x".to_owned();
        assert!(matches!(
            transfer_error(w(), t, TransferError::Stall, true),
            TransportError::Stall(_)
        ));
        assert!(matches!(
            transfer_error(w(), t, TransferError::Fault, true),
            TransportError::Babble(_)
        ));
        assert!(matches!(
            transfer_error(w(), t, TransferError::Fault, false),
            TransportError::Other { .. }
        ));
        assert!(matches!(
            transfer_error(w(), t, TransferError::Cancelled, false),
            TransportError::Timeout { .. }
        ));
        assert!(matches!(
            transfer_error(w(), t, TransferError::Disconnected, false),
            TransportError::Disconnected(_)
        ));
    }
}
