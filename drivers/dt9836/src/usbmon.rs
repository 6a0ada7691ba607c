//! USB traffic capture in the Linux usbmon pcap format, readable by Wireshark, tshark
//! and `tests/python/read_usbmon.py`.
//!
//! [`TracedBus`] and [`TracedDevice`] wrap any [`UsbBus`] / [`UsbDevice`] and record
//! every transfer they pass on into a [`UsbTrace`]: one submit record when it starts
//! and one complete record when it ends, failed ones included with their status.
//!
//! ## The file
//! A classic pcap file (microsecond timestamps, little-endian, as written on the
//! little-endian hosts the rig runs on), link type [`LINKTYPE_USB_LINUX_MMAPPED`]
//! (220). Each record is the 64-byte `pcap_usb_header_mmapped` (the kernel's
//! `struct usbmon_packet` of the binary usbmon interface), in host byte order:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | URB id, the same in a submit and its completion |
//! | 8 | 1 | event type: `'S'` submit, `'C'` complete |
//! | 9 | 1 | transfer type: 2 control, 3 bulk |
//! | 10 | 1 | endpoint address, bit 7 set for IN |
//! | 11 | 1 | device address |
//! | 12 | 2 | bus number |
//! | 14 | 1 | setup flag: 0 when the setup packet at offset 40 is valid, else `'-'` |
//! | 15 | 1 | data flag: 0 when data follows, else `'<'` (IN submit), `'>'` (OUT completion) or `'='` (none) |
//! | 16 | 8 | timestamp, seconds (signed) |
//! | 24 | 4 | timestamp, microseconds (signed) |
//! | 28 | 4 | status: -EINPROGRESS (-115) on submit; 0, or a negative errno on completion |
//! | 32 | 4 | URB length: bytes to send or asked for on submit, transferred on completion |
//! | 36 | 4 | captured data length (the data after this header) |
//! | 40 | 8 | setup packet (control submits), else zero |
//! | 48 | 4 | interval (0: bulk and control) |
//! | 52 | 4 | start frame (0) |
//! | 56 | 4 | transfer flags: 0x200 (`URB_DIR_IN`) for IN transfers, else 0 |
//! | 60 | 4 | number of isochronous descriptors (0) |
//!
//! OUT data rides on the submit record, IN data on the completion, as the kernel
//! captures it. Data past [`SNAPLEN`] minus the header is cut (the URB length keeps the
//! true size).
//!
//! Statuses recorded for a failed transfer ([`status_of`]): timeout -ETIMEDOUT (-110),
//! stall -EPIPE (-32), babble -EOVERFLOW (-75), gone -ENODEV (-19), permission
//! -EACCES (-13), busy -EBUSY (-16), anything else -EIO (-5). The kernel would show a
//! host-side timeout as the -ENOENT / -ECONNRESET of the unlink; the trace states the
//! transport's own view instead.
//!
//! ## Failures of the trace itself
//! A trace that cannot be written stops recording at the first error (fail closed: no
//! file with a hole in it), the transfers go on, and [`UsbTrace::finish`] (or
//! [`UsbTrace::error`]) reports it, naming the file.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use async_trait::async_trait;

use crate::transport::{Endpoint, TransportError, UsbBus, UsbDevice, UsbId, VendorRequest};
use crate::Dt9836Error;

/// pcap link type of usbmon captures with the 64-byte header.
pub const LINKTYPE_USB_LINUX_MMAPPED: u32 = 220;

/// Size of `pcap_usb_header_mmapped`.
pub const HEADER_LEN: usize = 64;

/// The most bytes one record holds, header included (the file's snapshot length).
pub const SNAPLEN: u32 = 262_144;

/// -EINPROGRESS: the status of every submit record.
pub const STATUS_IN_PROGRESS: i32 = -115;

/// `URB_DIR_IN` in the transfer flags.
pub const URB_DIR_IN: u32 = 0x200;

/// Submit or completion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventType {
    /// The host hands the transfer to the controller (`'S'`).
    Submit,
    /// The transfer ended, well or not (`'C'`).
    Complete,
}

/// The transfer types the driver makes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TransferType {
    /// Control transfer on endpoint 0 (type 2).
    Control,
    /// Bulk transfer (type 3).
    Bulk,
}

/// One record of the trace, before encoding.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Event<'a> {
    /// URB id, shared by a submit and its completion.
    pub id: u64,
    /// Submit or completion.
    pub event: EventType,
    /// Control or bulk.
    pub transfer: TransferType,
    /// Endpoint address, bit 7 set for IN (0x00 for a control OUT request).
    pub endpoint: u8,
    /// Device address.
    pub device: u8,
    /// Bus number.
    pub bus: u16,
    /// The setup packet of a control submit.
    pub setup: Option<[u8; 8]>,
    /// When it happened.
    pub time: SystemTime,
    /// [`STATUS_IN_PROGRESS`] on submit; 0 or a negative errno on completion.
    pub status: i32,
    /// Bytes to send or asked for (submit), bytes transferred (completion).
    pub urb_len: u32,
    /// The bytes captured with this record (OUT data on submit, IN data on completion).
    pub data: &'a [u8],
}

/// The 24-byte pcap global header of a usbmon trace.
pub fn global_header() -> [u8; 24] {
    let mut h = [0u8; 24];
    h[0..4].copy_from_slice(&0xA1B2_C3D4u32.to_le_bytes());
    h[4..6].copy_from_slice(&2u16.to_le_bytes());
    h[6..8].copy_from_slice(&4u16.to_le_bytes());
    // thiszone and sigfigs stay 0.
    h[16..20].copy_from_slice(&SNAPLEN.to_le_bytes());
    h[20..24].copy_from_slice(&LINKTYPE_USB_LINUX_MMAPPED.to_le_bytes());
    h
}

/// One pcap record (16-byte record header, 64-byte usbmon header, data).
pub fn encode(e: &Event<'_>) -> Vec<u8> {
    let room = SNAPLEN as usize - HEADER_LEN;
    let captured = &e.data[..e.data.len().min(room)];
    let since = e.time.duration_since(UNIX_EPOCH).unwrap_or(Duration::ZERO);
    let is_in = e.endpoint & 0x80 != 0;

    let mut out = Vec::with_capacity(16 + HEADER_LEN + captured.len());
    // pcap record header: seconds, microseconds, included and original lengths.
    out.extend_from_slice(&(since.as_secs() as u32).to_le_bytes());
    out.extend_from_slice(&since.subsec_micros().to_le_bytes());
    out.extend_from_slice(&((HEADER_LEN + captured.len()) as u32).to_le_bytes());
    out.extend_from_slice(&((HEADER_LEN + e.data.len()) as u32).to_le_bytes());

    out.extend_from_slice(&e.id.to_le_bytes());
    out.push(match e.event {
        EventType::Submit => b'S',
        EventType::Complete => b'C',
    });
    out.push(match e.transfer {
        TransferType::Control => 2,
        TransferType::Bulk => 3,
    });
    out.push(e.endpoint);
    out.push(e.device);
    out.extend_from_slice(&e.bus.to_le_bytes());
    out.push(if e.setup.is_some() { 0 } else { b'-' });
    out.push(match (captured.is_empty(), e.event, is_in) {
        (false, _, _) => 0,
        (true, EventType::Submit, true) => b'<',
        (true, EventType::Complete, false) => b'>',
        (true, _, _) => b'=',
    });
    out.extend_from_slice(&(since.as_secs() as i64).to_le_bytes());
    out.extend_from_slice(&(since.subsec_micros() as i32).to_le_bytes());
    out.extend_from_slice(&e.status.to_le_bytes());
    out.extend_from_slice(&e.urb_len.to_le_bytes());
    out.extend_from_slice(&(captured.len() as u32).to_le_bytes());
    out.extend_from_slice(&e.setup.unwrap_or([0; 8]));
    out.extend_from_slice(&0i32.to_le_bytes()); // interval
    out.extend_from_slice(&0i32.to_le_bytes()); // start frame
    out.extend_from_slice(&(if is_in { URB_DIR_IN } else { 0 }).to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes()); // iso descriptors
    out.extend_from_slice(captured);
    out
}

/// The status a completion record gets for a transfer's result.
pub fn status_of<T>(result: &Result<T, TransportError>) -> i32 {
    match result {
        Ok(_) => 0,
        Err(TransportError::Timeout { .. }) => -110,
        Err(TransportError::Stall(_)) => -32,
        Err(TransportError::Babble(_)) => -75,
        Err(TransportError::Disconnected(_)) => -19,
        Err(TransportError::Permission(_)) => -13,
        Err(TransportError::Busy(_)) => -16,
        Err(_) => -5,
    }
}

/// Where a trace is written: after the first write error, nothing more.
struct Sink {
    out: Option<BufWriter<File>>,
    error: Option<Dt9836Error>,
}

/// A usbmon pcap file being written. Shared (`Arc`) by every traced device; records
/// are written whole under a lock and flushed one by one, so a crash leaves a file
/// readable up to its last transfer. Each record is a small blocking write on the
/// calling task: a trace is a bring-up and diagnosis tool, not for the fastest
/// streams.
pub struct UsbTrace {
    path: PathBuf,
    sink: Mutex<Sink>,
    next_id: AtomicU64,
}

impl std::fmt::Debug for UsbTrace {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UsbTrace")
            .field("path", &self.path)
            .finish()
    }
}

impl UsbTrace {
    /// Creates (or truncates) `path` and writes the pcap global header.
    pub fn create(path: impl AsRef<Path>) -> Result<Arc<UsbTrace>, Dt9836Error> {
        let path = path.as_ref().to_path_buf();
        let fail = |action: &str, e: std::io::Error| Dt9836Error::Trace {
            path: path.display().to_string(),
            reason: format!("{action}: {}", io_words(&e)),
        };
        let file = File::create(&path).map_err(|e| fail("cannot be created", e))?;
        let mut out = BufWriter::new(file);
        out.write_all(&global_header())
            .and_then(|()| out.flush())
            .map_err(|e| fail("cannot be written", e))?;
        Ok(Arc::new(UsbTrace {
            path,
            sink: Mutex::new(Sink {
                out: Some(out),
                error: None,
            }),
            next_id: AtomicU64::new(1),
        }))
    }

    /// The file being written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// A fresh URB id for a submit and its completion.
    pub fn next_id(&self) -> u64 {
        self.next_id.fetch_add(1, Ordering::Relaxed)
    }

    /// Writes and flushes one record. After a failure the trace is closed: this and
    /// every later call return the first error.
    pub fn record(&self, event: &Event<'_>) -> Result<(), Dt9836Error> {
        let bytes = encode(event);
        let mut sink = self
            .sink
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        if let Some(e) = &sink.error {
            return Err(e.clone());
        }
        let Some(out) = sink.out.as_mut() else {
            return Err(self.closed());
        };
        if let Err(e) = out.write_all(&bytes).and_then(|()| out.flush()) {
            let err = Dt9836Error::Trace {
                path: self.path.display().to_string(),
                reason: format!("cannot be written: {}; the trace stops here", io_words(&e)),
            };
            sink.out = None;
            sink.error = Some(err.clone());
            return Err(err);
        }
        Ok(())
    }

    /// The first write error, if the trace has stopped on one.
    pub fn error(&self) -> Option<Dt9836Error> {
        let sink = self
            .sink
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        sink.error.clone()
    }

    /// Flushes and closes the file; reports the first write error if there was one.
    /// Later records are refused.
    pub fn finish(&self) -> Result<(), Dt9836Error> {
        let mut sink = self
            .sink
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        if let Some(e) = &sink.error {
            return Err(e.clone());
        }
        if let Some(mut out) = sink.out.take() {
            out.flush().map_err(|e| Dt9836Error::Trace {
                path: self.path.display().to_string(),
                reason: format!("cannot be written: {}", io_words(&e)),
            })?;
        }
        Ok(())
    }

    fn closed(&self) -> Dt9836Error {
        Dt9836Error::Trace {
            path: self.path.display().to_string(),
            reason: "already finished".into(),
        }
    }
}

/// An I/O error in words (no OS message with paths in it).
fn io_words(e: &std::io::Error) -> String {
    use std::io::ErrorKind as K;
    match e.kind() {
        K::NotFound => "its folder does not exist".into(),
        K::PermissionDenied => "permission denied".into(),
        K::StorageFull => "the disk is full".into(),
        K::IsADirectory => "it is a directory".into(),
        _ => match e.raw_os_error() {
            Some(code) => format!("input/output error (OS error {code})"),
            None => "input/output error".into(),
        },
    }
}

/// A device whose every transfer goes into a [`UsbTrace`].
pub struct TracedDevice {
    inner: Box<dyn UsbDevice>,
    trace: Arc<UsbTrace>,
}

impl TracedDevice {
    /// Wraps `inner`.
    pub fn new(inner: Box<dyn UsbDevice>, trace: Arc<UsbTrace>) -> TracedDevice {
        TracedDevice { inner, trace }
    }

    /// The trace it writes to.
    pub fn trace(&self) -> &Arc<UsbTrace> {
        &self.trace
    }

    fn urb(&self, transfer: TransferType, endpoint: u8, setup: Option<[u8; 8]>) -> Urb {
        Urb {
            id: self.trace.next_id(),
            transfer,
            endpoint,
            setup,
        }
    }

    /// Records a submit (trace failures are kept by the trace, see
    /// [`UsbTrace::finish`]; the transfer goes on).
    fn submit(&self, urb: &Urb, urb_len: usize, data: &[u8]) {
        self.emit(
            urb,
            EventType::Submit,
            urb.setup,
            STATUS_IN_PROGRESS,
            urb_len,
            data,
        );
    }

    /// Records a completion.
    fn complete<T>(
        &self,
        urb: &Urb,
        result: &Result<T, TransportError>,
        urb_len: usize,
        data: &[u8],
    ) {
        self.emit(
            urb,
            EventType::Complete,
            None,
            status_of(result),
            urb_len,
            data,
        );
    }

    fn emit(
        &self,
        urb: &Urb,
        event: EventType,
        setup: Option<[u8; 8]>,
        status: i32,
        urb_len: usize,
        data: &[u8],
    ) {
        let dev = self.inner.id();
        let _ = self.trace.record(&Event {
            id: urb.id,
            event,
            transfer: urb.transfer,
            endpoint: urb.endpoint,
            device: dev.address,
            bus: u16::from(dev.bus),
            setup,
            time: SystemTime::now(),
            status,
            urb_len: u32::try_from(urb_len).unwrap_or(u32::MAX),
            data,
        });
    }
}

/// What a submit and its completion share.
struct Urb {
    id: u64,
    transfer: TransferType,
    endpoint: u8,
    setup: Option<[u8; 8]>,
}

/// A host-to-device setup packet.
fn setup_packet(request_type: u8, request: u8, value: u16, index: u16, len: usize) -> [u8; 8] {
    let [v0, v1] = value.to_le_bytes();
    let [i0, i1] = index.to_le_bytes();
    let [l0, l1] = u16::try_from(len).unwrap_or(u16::MAX).to_le_bytes();
    [request_type, request, v0, v1, i0, i1, l0, l1]
}

/// bmRequestType of a vendor request to the device, host to device.
const VENDOR_OUT: u8 = 0x40;
/// bmRequestType of a standard request to an endpoint, host to device.
const STANDARD_ENDPOINT_OUT: u8 = 0x02;
/// The standard request CLEAR_FEATURE.
const CLEAR_FEATURE: u8 = 0x01;
/// Its feature selector ENDPOINT_HALT.
const ENDPOINT_HALT: u16 = 0x00;

#[async_trait]
impl UsbDevice for TracedDevice {
    fn id(&self) -> &UsbId {
        self.inner.id()
    }

    async fn control_out(
        &mut self,
        request: VendorRequest,
        data: &[u8],
        timeout: Duration,
    ) -> Result<(), TransportError> {
        let setup = setup_packet(
            VENDOR_OUT,
            request.request,
            request.value,
            request.index,
            data.len(),
        );
        let urb = self.urb(TransferType::Control, 0x00, Some(setup));
        self.submit(&urb, data.len(), data);
        let result = self.inner.control_out(request, data, timeout).await;
        let done = if result.is_ok() { data.len() } else { 0 };
        self.complete(&urb, &result, done, &[]);
        result
    }

    async fn bulk_out(
        &mut self,
        endpoint: Endpoint,
        data: &[u8],
        timeout: Duration,
    ) -> Result<(), TransportError> {
        let urb = self.urb(TransferType::Bulk, endpoint.address(), None);
        self.submit(&urb, data.len(), data);
        let result = self.inner.bulk_out(endpoint, data, timeout).await;
        let done = if result.is_ok() { data.len() } else { 0 };
        self.complete(&urb, &result, done, &[]);
        result
    }

    async fn bulk_in(
        &mut self,
        endpoint: Endpoint,
        max_len: usize,
        timeout: Duration,
    ) -> Result<Vec<u8>, TransportError> {
        let urb = self.urb(TransferType::Bulk, endpoint.address(), None);
        self.submit(&urb, max_len, &[]);
        let result = self.inner.bulk_in(endpoint, max_len, timeout).await;
        let data: &[u8] = match &result {
            Ok(d) => d,
            Err(_) => &[],
        };
        self.complete(&urb, &result, data.len(), data);
        result
    }

    async fn clear_halt(&mut self, endpoint: Endpoint) -> Result<(), TransportError> {
        // Recorded as what goes on the wire: CLEAR_FEATURE(ENDPOINT_HALT) on endpoint 0.
        let setup = setup_packet(
            STANDARD_ENDPOINT_OUT,
            CLEAR_FEATURE,
            ENDPOINT_HALT,
            u16::from(endpoint.address()),
            0,
        );
        let urb = self.urb(TransferType::Control, 0x00, Some(setup));
        self.submit(&urb, 0, &[]);
        let result = self.inner.clear_halt(endpoint).await;
        self.complete(&urb, &result, 0, &[]);
        result
    }
}

/// A bus whose opened devices are [`TracedDevice`]s writing into one trace.
/// Enumeration ([`UsbBus::find`]) is the operating system's, not traffic of the
/// device, and is not recorded.
pub struct TracedBus {
    inner: Arc<dyn UsbBus>,
    trace: Arc<UsbTrace>,
}

impl TracedBus {
    /// Wraps `inner`.
    pub fn new(inner: Arc<dyn UsbBus>, trace: Arc<UsbTrace>) -> TracedBus {
        TracedBus { inner, trace }
    }

    /// The trace its devices write to.
    pub fn trace(&self) -> &Arc<UsbTrace> {
        &self.trace
    }
}

#[async_trait]
impl UsbBus for TracedBus {
    async fn find(&self, vendor_id: u16) -> Result<Vec<UsbId>, TransportError> {
        self.inner.find(vendor_id).await
    }

    async fn open(&self, id: &UsbId) -> Result<Box<dyn UsbDevice>, TransportError> {
        let dev = self.inner.open(id).await?;
        Ok(Box::new(TracedDevice::new(dev, self.trace.clone())))
    }
}

#[cfg(test)]
#[path = "usbmon_tests.rs"]
mod tests;
