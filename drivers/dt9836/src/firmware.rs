//! The EZ-USB FX2 firmware download, and the wait for the board to come back with its
//! firmware running.
//!
//! ## The procedure (DT9836.md, "Identity and firmware"; the standard FX2 one)
//! 1. Hold the 8051 in reset: vendor request [`REQUEST_INTERNAL`] (0xA0) writes `0x01`
//!    to [`CPUCS`] (0xE600).
//! 2. Write the loader's segments (internal RAM only) with 0xA0, in pieces of at most
//!    [`CHUNK_LEN`] bytes.
//! 3. Release the 8051 (`0x00` to CPUCS): the loader runs and serves request
//!    [`REQUEST_EXTERNAL`] (0xA3).
//! 4. Write the firmware's segments outside the FX2's on-chip RAM with 0xA3.
//! 5. Hold the 8051 again, write the firmware's on-chip segments with 0xA0 (this
//!    overwrites the loader), release it.
//! 6. The firmware disconnects and the board re-enumerates as product id 0x3698:
//!    [`wait_for_board`] watches the bus for it.
//!
//! On-chip RAM, reachable by 0xA0 while the CPU is held, is [`ON_CHIP_RAM`]: the 16 KiB
//! program/data RAM 0x0000–0x3FFF and the 512-byte scratch RAM 0xE000–0xE1FF (the FX2
//! memory map). A firmware segment crossing a boundary is split there.
//!
//! The final release may never be acknowledged: the firmware can disconnect before the
//! control transfer's status stage. A [`TransportError::Disconnected`] on that one
//! request is therefore taken as success (the board is re-enumerating); any other
//! failure is reported.
//!
//! Files: [`Images::load`] reads the two Intel HEX files the config names (blocking
//! reads of small files: call it before the download, or from `spawn_blocking`).

use std::ops::Range;
use std::path::Path;
use std::time::Duration;

use crate::eeprom::{PRODUCT_ID_RUNNING, VENDOR_ID};
use crate::hex::{self, Segment};
use crate::transport::{TransportError, UsbBus, UsbDevice, UsbId, VendorRequest};
use crate::Dt9836Error;

/// Vendor request writing the FX2's on-chip RAM (served by the chip itself).
pub const REQUEST_INTERNAL: u8 = 0xA0;

/// Vendor request writing external RAM (served by the loader, once it runs).
pub const REQUEST_EXTERNAL: u8 = 0xA3;

/// The FX2's CPU control and status register; bit 0 holds the 8051 in reset.
pub const CPUCS: u16 = 0xE600;

/// The most bytes one vendor request carries. 1 KiB: a multiple of the 64-byte control
/// packet, well under the 4 KiB that Linux usbfs has accepted per control transfer on
/// every kernel, and what the FX2 handles without trouble.
pub const CHUNK_LEN: usize = 1024;

/// How long one vendor request of the download may take.
pub const REQUEST_TIMEOUT: Duration = Duration::from_secs(2);

/// How often [`wait_for_board`] looks at the bus.
pub const POLL_INTERVAL: Duration = Duration::from_millis(100);

/// How long a board takes to come back after the download, at most (it is typically
/// under 2 s).
pub const REENUMERATION_TIMEOUT: Duration = Duration::from_secs(10);

/// The FX2's on-chip RAM, written with 0xA0: program/data RAM and scratch RAM.
pub const ON_CHIP_RAM: [Range<u32>; 2] = [0x0000..0x4000, 0xE000..0xE200];

/// The loader and the firmware, parsed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Images {
    /// The loader: internal RAM only.
    pub loader: Vec<Segment>,
    /// The board firmware: the whole 64 KiB address space.
    pub firmware: Vec<Segment>,
}

impl Images {
    /// Reads and parses the loader and firmware files. A missing or unreadable file
    /// is [`Dt9836Error::FirmwareFile`] naming its path; a malformed one
    /// [`Dt9836Error::Hex`] with its line.
    pub fn load(loader: &Path, firmware: &Path) -> Result<Images, Dt9836Error> {
        Ok(Images {
            loader: load_hex(loader, hex::FX2_INTERNAL_RAM)?,
            firmware: load_hex(firmware, hex::FX2_ADDRESS_SPACE)?,
        })
    }
}

/// Reads one Intel HEX file and parses it with every byte in `allowed`.
pub fn load_hex(path: &Path, allowed: Range<u32>) -> Result<Vec<Segment>, Dt9836Error> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| Dt9836Error::FirmwareFile {
        path: name.clone(),
        reason: match e.kind() {
            std::io::ErrorKind::NotFound => {
                "no such file (check the path in the config; the vendor's firmware is not \
                 shipped with vinescan)"
                    .to_owned()
            }
            std::io::ErrorKind::PermissionDenied => "permission denied".to_owned(),
            std::io::ErrorKind::InvalidData => {
                "not a text file (an Intel HEX file is expected)".to_owned()
            }
            std::io::ErrorKind::IsADirectory => "is a directory, not a file".to_owned(),
            _ => format!("cannot be read ({e})"),
        },
    })?;
    Ok(hex::parse(&name, &text, allowed)?)
}

/// Whether `address` lies in the FX2's on-chip RAM.
fn on_chip(address: u32) -> bool {
    ON_CHIP_RAM.iter().any(|r| r.contains(&address))
}

/// Splits segments at the on-chip RAM boundaries: (on-chip, external), each in
/// address order.
pub fn split_on_chip(segments: &[Segment]) -> (Vec<Segment>, Vec<Segment>) {
    let cuts: Vec<u32> = ON_CHIP_RAM.iter().flat_map(|r| [r.start, r.end]).collect();
    let mut inside = Vec::new();
    let mut outside = Vec::new();
    for seg in segments {
        let mut start = u32::from(seg.address);
        let end = seg.end();
        while start < end {
            let next = cuts
                .iter()
                .copied()
                .filter(|&c| c > start && c < end)
                .min()
                .unwrap_or(end);
            let from = (start - u32::from(seg.address)) as usize;
            let to = (next - u32::from(seg.address)) as usize;
            // `start` < `end` <= 0x10000, so it fits.
            let piece = Segment {
                address: start as u16,
                data: seg.data[from..to].to_vec(),
            };
            if on_chip(start) {
                inside.push(piece);
            } else {
                outside.push(piece);
            }
            start = next;
        }
    }
    (inside, outside)
}

/// Writes 0x01 (hold) or 0x00 (release) to CPUCS.
async fn cpucs(dev: &mut dyn UsbDevice, hold: bool) -> Result<(), TransportError> {
    let request = VendorRequest {
        request: REQUEST_INTERNAL,
        value: CPUCS,
        index: 0,
    };
    dev.control_out(request, &[u8::from(hold)], REQUEST_TIMEOUT)
        .await
}

/// Writes segments with `request`, [`CHUNK_LEN`] bytes at a time.
async fn write_segments(
    dev: &mut dyn UsbDevice,
    request: u8,
    segments: &[Segment],
    step: &str,
) -> Result<(), Dt9836Error> {
    for seg in segments {
        for (i, chunk) in seg.data.chunks(CHUNK_LEN).enumerate() {
            let address = u32::from(seg.address) + (i * CHUNK_LEN) as u32;
            let req = VendorRequest {
                request,
                // Within the segment, which ends at or below 0x10000.
                value: address as u16,
                index: 0,
            };
            dev.control_out(req, chunk, REQUEST_TIMEOUT)
                .await
                .map_err(|source| Dt9836Error::Download {
                    step: format!("{step} at 0x{address:04X}"),
                    source,
                })?;
        }
    }
    Ok(())
}

fn step_error(step: &str) -> impl FnOnce(TransportError) -> Dt9836Error + '_ {
    move |source| Dt9836Error::Download {
        step: step.to_owned(),
        source,
    }
}

/// Runs the two-stage download on a board enumerated as product id 0x9836. After
/// success the device is gone (re-enumerating): drop it and call [`wait_for_board`].
pub async fn download(dev: &mut dyn UsbDevice, images: &Images) -> Result<(), Dt9836Error> {
    let (on_chip_fw, external_fw) = split_on_chip(&images.firmware);

    cpucs(dev, true)
        .await
        .map_err(step_error("holding the CPU for the loader"))?;
    write_segments(dev, REQUEST_INTERNAL, &images.loader, "writing the loader").await?;
    cpucs(dev, false)
        .await
        .map_err(step_error("starting the loader"))?;

    write_segments(
        dev,
        REQUEST_EXTERNAL,
        &external_fw,
        "writing the firmware's external RAM through the loader",
    )
    .await?;

    cpucs(dev, true)
        .await
        .map_err(step_error("holding the CPU for the firmware"))?;
    write_segments(
        dev,
        REQUEST_INTERNAL,
        &on_chip_fw,
        "writing the firmware's on-chip RAM",
    )
    .await?;
    match cpucs(dev, false).await {
        // The firmware may disconnect before the request's status stage.
        Ok(()) | Err(TransportError::Disconnected(_)) => Ok(()),
        Err(e) => Err(step_error("starting the firmware")(e)),
    }
}

/// Watches the bus until a DT9836 running its firmware (product id 0x3698) appears that
/// is not in `already_there` (boards that were running before the download) and, when
/// `serial` is given, has that serial number. Looks every [`POLL_INTERVAL`] for at
/// most `timeout`, then fails with [`Dt9836Error::Reenumeration`].
pub async fn wait_for_board(
    bus: &dyn UsbBus,
    serial: Option<&str>,
    already_there: &[UsbId],
    timeout: Duration,
) -> Result<UsbId, Dt9836Error> {
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        let found = bus
            .find(VENDOR_ID)
            .await
            .map_err(step_error("waiting for the board to re-enumerate"))?;
        let board = found.into_iter().find(|id| {
            id.product_id == PRODUCT_ID_RUNNING
                && !already_there
                    .iter()
                    .any(|old| old.bus == id.bus && old.address == id.address)
                && serial.is_none_or(|s| id.serial.as_deref() == Some(s))
        });
        if let Some(board) = board {
            return Ok(board);
        }
        let now = tokio::time::Instant::now();
        if now >= deadline {
            return Err(Dt9836Error::Reenumeration {
                waited: timeout,
                serial: serial.map(|s| format!(", serial {s}")).unwrap_or_default(),
            });
        }
        tokio::time::sleep(POLL_INTERVAL.min(deadline - now)).await;
    }
}

/// Opens the board `id` (product id 0x9836), downloads `images`, and waits for it to
/// come back running its firmware; returns its new identity.
pub async fn load_board(
    bus: &dyn UsbBus,
    id: &UsbId,
    images: &Images,
    timeout: Duration,
) -> Result<UsbId, Dt9836Error> {
    let step = format!("before opening {id}");
    let running: Vec<UsbId> = bus
        .find(VENDOR_ID)
        .await
        .map_err(step_error(&step))?
        .into_iter()
        .filter(|d| d.product_id == PRODUCT_ID_RUNNING)
        .collect();
    let step = format!("opening {id}");
    let mut dev = bus.open(id).await.map_err(step_error(&step))?;
    download(dev.as_mut(), images).await?;
    drop(dev);
    wait_for_board(bus, id.serial.as_deref(), &running, timeout).await
}

#[cfg(test)]
#[path = "firmware_tests.rs"]
mod tests;
