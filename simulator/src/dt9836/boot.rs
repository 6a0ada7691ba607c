//! The FX2 before its firmware runs: vendor requests 0xA0 (internal RAM and CPUCS) and
//! 0xA3 (external RAM, only while the loader runs), and the images downloaded.

use std::collections::BTreeMap;
use vinescan_dt9836::hex::FX2_INTERNAL_RAM;

/// FX2 CPU control and status register.
pub const CPUCS: u16 = 0xE600;
/// Cypress "firmware load" request: internal RAM and CPUCS.
pub const REQUEST_INTERNAL: u8 = 0xA0;
/// The loader's request: external RAM.
pub const REQUEST_EXTERNAL: u8 = 0xA3;

/// The bytes of one download, by address.
pub(crate) type Image = BTreeMap<u16, u8>;

/// What a vendor request did: `None`, or a CPU release with the image it released.
pub(crate) type Release = Option<(Released, Image)>;

/// What a CPUCS release started.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Released {
    /// Nothing new (nothing was written since the last release).
    Nothing,
    /// The first image runs: the loader, answering 0xA3.
    Loader,
    /// The second image runs: the board firmware; the board re-enumerates.
    Firmware,
}

/// The boot state of the FX2.
#[derive(Debug, Clone)]
pub(crate) struct Fx2Boot {
    /// Internal RAM, 0x0000..0x4000.
    ram: Vec<u8>,
    /// CPU held in reset (CPUCS bit 0). A fresh FX2 without boot EEPROM code is held.
    cpu_held: bool,
    /// A loader image has been released and runs (while the CPU is not held).
    loader: bool,
    /// Bytes written since the last release, by address.
    current: BTreeMap<u16, u8>,
}

impl Fx2Boot {
    /// A board just powered.
    pub(crate) fn new() -> Self {
        Self {
            ram: vec![0; FX2_INTERNAL_RAM.end as usize],
            cpu_held: true,
            loader: false,
            current: BTreeMap::new(),
        }
    }

    /// A vendor request with its data; the image released, or why the FX2 refuses it
    /// (the transfer then stalls).
    pub(crate) fn control(
        &mut self,
        request: u8,
        address: u16,
        data: &[u8],
    ) -> Result<Release, String> {
        let end = u32::from(address) + data.len() as u32;
        match request {
            REQUEST_INTERNAL if address == CPUCS && data.len() == 1 => {
                Ok(self.write_cpucs(data[0]))
            }
            REQUEST_INTERNAL => {
                if end > FX2_INTERNAL_RAM.end {
                    return Err(format!(
                        "0xA0 to 0x{address:04X}..0x{end:04X}: outside internal RAM 0x0000..0x4000 and CPUCS 0xE600"
                    ));
                }
                if !self.cpu_held {
                    return Err(
                        "0xA0 to internal RAM while the CPU runs (hold it with CPUCS = 0x01 first)"
                            .into(),
                    );
                }
                self.store(address, data, true);
                Ok(None)
            }
            REQUEST_EXTERNAL => {
                if !self.loader || self.cpu_held {
                    return Err(
                        "0xA3 needs the loader running (download and release it first)".into(),
                    );
                }
                if end > 0x1_0000 {
                    return Err(format!(
                        "0xA3 to 0x{address:04X}: past the 64 KiB address space"
                    ));
                }
                self.store(address, data, false);
                Ok(None)
            }
            other => Err(format!(
                "vendor request 0x{other:02X} is not known to the FX2 boot code"
            )),
        }
    }

    fn store(&mut self, address: u16, data: &[u8], internal: bool) {
        for (i, b) in data.iter().enumerate() {
            let a = address.wrapping_add(i as u16);
            if internal {
                if let Some(slot) = self.ram.get_mut(usize::from(a)) {
                    *slot = *b;
                }
            }
            self.current.insert(a, *b);
        }
    }

    fn write_cpucs(&mut self, value: u8) -> Release {
        let hold = value & 0x01 != 0;
        if hold {
            self.cpu_held = true;
            return None;
        }
        if !self.cpu_held {
            return None;
        }
        self.cpu_held = false;
        if self.current.is_empty() {
            return Some((Released::Nothing, BTreeMap::new()));
        }
        let image = std::mem::take(&mut self.current);
        if self.loader {
            Some((Released::Firmware, image))
        } else {
            self.loader = true;
            Some((Released::Loader, image))
        }
    }
}
