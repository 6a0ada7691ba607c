//! The USB seam: the few transfers the driver makes, behind two small traits, so that
//! the same driver code runs against a board (through `nusb`) and against the board
//! emulator in `vinescan-simulator`.
//!
//! [`UsbBus`] finds devices and opens one; [`UsbDevice`] is one opened device with its
//! interface 0 claimed. Every transfer carries its own deadline: a transport never
//! waits longer than the `timeout` it was given, and says so with
//! [`TransportError::Timeout`].
//!
//! A board re-enumerates after its firmware download: the open [`UsbDevice`] then fails
//! with [`TransportError::Disconnected`], and the board appears again on the bus under
//! a new address and product id (`0x9836` → `0x3698`).

use async_trait::async_trait;
use std::time::Duration;
use vinescan_drivers::{DriverError, ErrorKind};

/// The bulk endpoints of interface 0 (DT9836.md, "Endpoints").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Endpoint {
    /// 0x01 OUT: command packets, at most 64 bytes each.
    Command,
    /// 0x81 IN: the answers of read commands.
    Reply,
    /// 0x88 IN: asynchronous messages from the firmware, at most 64 bytes.
    Messages,
    /// 0x82 IN: the A/D sample stream.
    AdStream,
    /// 0x06 OUT: the D/A sample stream.
    DaStream,
}

impl Endpoint {
    /// Every endpoint, in address order.
    pub const ALL: [Endpoint; 5] = [
        Endpoint::Command,
        Endpoint::DaStream,
        Endpoint::Reply,
        Endpoint::AdStream,
        Endpoint::Messages,
    ];

    /// The endpoint address (bit 7 set for IN).
    pub fn address(self) -> u8 {
        match self {
            Endpoint::Command => 0x01,
            Endpoint::Reply => 0x81,
            Endpoint::Messages => 0x88,
            Endpoint::AdStream => 0x82,
            Endpoint::DaStream => 0x06,
        }
    }

    /// The endpoint of an address, if it is one of the board's.
    pub fn from_address(address: u8) -> Option<Endpoint> {
        Endpoint::ALL.into_iter().find(|e| e.address() == address)
    }

    /// Whether data flows from the board to the host.
    pub fn is_in(self) -> bool {
        self.address() & 0x80 != 0
    }

    /// A short name for messages.
    pub fn name(self) -> &'static str {
        match self {
            Endpoint::Command => "command endpoint 0x01",
            Endpoint::Reply => "reply endpoint 0x81",
            Endpoint::Messages => "message endpoint 0x88",
            Endpoint::AdStream => "A/D stream endpoint 0x82",
            Endpoint::DaStream => "D/A stream endpoint 0x06",
        }
    }
}

/// A device as enumeration shows it, before it is opened.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UsbId {
    /// Bus number.
    pub bus: u8,
    /// Device address on the bus (changes when the device re-enumerates).
    pub address: u8,
    /// USB vendor id.
    pub vendor_id: u16,
    /// USB product id.
    pub product_id: u16,
    /// The serial number string descriptor, when the device has one.
    pub serial: Option<String>,
}

impl std::fmt::Display for UsbId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:04x}:{:04x} at bus {} address {}",
            self.vendor_id, self.product_id, self.bus, self.address
        )
    }
}

/// A vendor control request, host to device (the only control transfers the driver
/// makes: the EZ-USB firmware download).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VendorRequest {
    /// `bRequest`: 0xA0 (internal RAM) or 0xA3 (external RAM, the loader's).
    pub request: u8,
    /// `wValue`: the start address.
    pub value: u16,
    /// `wIndex`.
    pub index: u16,
}

/// What a transfer can fail with.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum TransportError {
    /// No answer within the deadline.
    #[error("{what}: no answer within {timeout:?}")]
    Timeout {
        /// The transfer, in words.
        what: String,
        /// The deadline it had.
        timeout: Duration,
    },
    /// The device is gone (unplugged, or re-enumerating after a firmware download).
    #[error("{0}: the device is gone (unplugged or re-enumerating)")]
    Disconnected(String),
    /// The endpoint stalled.
    #[error("{0}: the endpoint stalled")]
    Stall(String),
    /// The device sent more than was asked for.
    #[error("{0}: the device sent more data than was asked for (babble)")]
    Babble(String),
    /// The operating system refused access to the device.
    #[error("{0}: permission denied (see configs/99-vinescan.rules for the udev rule)")]
    Permission(String),
    /// The device is held by another program or driver.
    #[error("{0}: the device is busy (another program or kernel driver holds interface 0)")]
    Busy(String),
    /// Anything else the USB stack reported, in its words.
    #[error("{what}: {reason}")]
    Other {
        /// The transfer, in words.
        what: String,
        /// What the stack said.
        reason: String,
    },
}

impl DriverError for TransportError {
    fn kind(&self) -> ErrorKind {
        match self {
            TransportError::Timeout { .. } => ErrorKind::Timeout,
            TransportError::Disconnected(_) => ErrorKind::Disconnected,
            TransportError::Stall(_) | TransportError::Babble(_) => ErrorKind::Protocol,
            TransportError::Permission(_) => ErrorKind::NotReady,
            TransportError::Busy(_) => ErrorKind::Busy,
            TransportError::Other { .. } => ErrorKind::DeviceFault,
        }
    }
}

/// The devices on the bus, and opening one.
#[async_trait]
pub trait UsbBus: Send + Sync {
    /// Every device with vendor id `vendor_id` now on the bus.
    async fn find(&self, vendor_id: u16) -> Result<Vec<UsbId>, TransportError>;

    /// Opens `id` and claims its interface 0.
    async fn open(&self, id: &UsbId) -> Result<Box<dyn UsbDevice>, TransportError>;
}

/// One opened device with interface 0 claimed. Dropping it releases the interface.
#[async_trait]
pub trait UsbDevice: Send + Sync {
    /// The device as it was found.
    fn id(&self) -> &UsbId;

    /// A vendor control request carrying `data` to the device.
    async fn control_out(
        &mut self,
        request: VendorRequest,
        data: &[u8],
        timeout: Duration,
    ) -> Result<(), TransportError>;

    /// Writes `data` to an OUT endpoint as one transfer.
    async fn bulk_out(
        &mut self,
        endpoint: Endpoint,
        data: &[u8],
        timeout: Duration,
    ) -> Result<(), TransportError>;

    /// Reads one transfer of at most `max_len` bytes from an IN endpoint. A transfer
    /// ends at a short packet, so fewer bytes may come back; an empty answer is a
    /// zero-length packet.
    async fn bulk_in(
        &mut self,
        endpoint: Endpoint,
        max_len: usize,
        timeout: Duration,
    ) -> Result<Vec<u8>, TransportError>;

    /// Clears a halt (stall) on `endpoint`.
    async fn clear_halt(&mut self, endpoint: Endpoint) -> Result<(), TransportError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_round_trip_their_addresses() {
        for e in Endpoint::ALL {
            assert_eq!(Endpoint::from_address(e.address()), Some(e));
        }
        assert_eq!(Endpoint::from_address(0x02), None);
        assert!(Endpoint::AdStream.is_in() && !Endpoint::DaStream.is_in());
    }

    #[test]
    fn transport_errors_map_to_kinds() {
        assert_eq!(
            TransportError::Disconnected("x".into()).kind(),
            ErrorKind::Disconnected
        );
        let t = TransportError::Timeout {
            what: "reading 0x81".into(),
            timeout: Duration::from_secs(5),
        };
        assert_eq!(t.kind(), ErrorKind::Timeout);
        assert_eq!(t.to_string(), "reading 0x81: no answer within 5s");
    }
}
