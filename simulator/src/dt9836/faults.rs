//! Faults the emulated board can be made to show on its USB side.

use serde::{Deserialize, Serialize};
use vinescan_dt9836::transport::Endpoint;

/// One fault, armed once `after_transfers` transfers (control, bulk and clear-halt
/// calls on any handle, counted from the emulator's creation for a config entry, from
/// the injection for [`super::Dt9836Emulator::inject`]) have been made; each fires once.
/// In TOML: `{ kind = "stall", endpoint = 0x82, after_transfers = 3 }`.
///
/// In a config's `faults` list, `probability` and `seed` instead of `after_transfers`
/// arm it at each transfer with that probability ([`crate::emulator_faults`]; about 40
/// transfers make one acquisition, so the chance per acquisition is about 40 times
/// larger), as often as it is drawn; an armed fault acts as a counted one does, and one
/// drawn while the same one still waits (a `stall` for a transfer on its endpoint, a
/// `babble` for a reply) changes nothing. While an endpoint is halted a `stall` on it
/// changes nothing either (it halts again once the host has cleared the halt); several
/// `short_transfer`s or `fifo_overflow`s before one acquisition spoil that one
/// acquisition; a `disconnect` or `reenumerate` takes the board off the bus for
/// `reenumerate_ms`, and while it is away no transfer is counted, so none fires.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Dt9836Fault {
    /// The next transfer on `endpoint` (its address: 0x01, 0x81, 0x82, 0x06, 0x88)
    /// fails with [`TransportError::Stall`](vinescan_dt9836::transport::TransportError),
    /// and so does every later one until the host clears the halt. Also
    /// `transfer_error`, its name in the shared vocabulary.
    #[serde(alias = "transfer_error")]
    Stall {
        /// Endpoint address.
        endpoint: u8,
        /// Transfers to wait for.
        #[serde(default)]
        after_transfers: u64,
    },
    /// The next acquisition's A/D stream ends after half its scans: no further data,
    /// reads of 0x82 time out. No status bit says so (as a lost USB packet would not).
    /// Also `short_read`.
    #[serde(alias = "short_read")]
    ShortTransfer {
        /// Transfers to wait for.
        #[serde(default)]
        after_transfers: u64,
    },
    /// The next read of the reply endpoint 0x81 gets more bytes than asked for: it
    /// fails with `TransportError::Babble` and the answer is lost.
    Babble {
        /// Transfers to wait for.
        #[serde(default)]
        after_transfers: u64,
    },
    /// The board loses power: every open handle fails with `Disconnected`, the board
    /// leaves the bus, and after `reenumerate_ms` it is back pre-firmware (0867:9836,
    /// RAM, registers and records cleared), as a power-cycled board.
    Disconnect {
        /// Transfers to wait for.
        #[serde(default)]
        after_transfers: u64,
    },
    /// The board drops off the bus (handles fail with `Disconnected`) and after
    /// `reenumerate_ms` is back at a new address with its firmware still running
    /// (0867:3698); registers kept, any record in progress discarded.
    Reenumerate {
        /// Transfers to wait for.
        #[serde(default)]
        after_transfers: u64,
    },
    /// The next acquisition overflows the input FIFO at once: the interrupt status gets
    /// its input FIFO overflow bit (0x01) and the A/D stream gives no data.
    FifoOverflow {
        /// Transfers to wait for.
        #[serde(default)]
        after_transfers: u64,
    },
}

/// The largest `after_transfers` accepted (a guard against typos).
pub const MAX_AFTER_TRANSFERS: u64 = 1_000_000_000;

impl Dt9836Fault {
    /// Transfers to wait for.
    pub fn after_transfers(&self) -> u64 {
        match self {
            Dt9836Fault::Stall {
                after_transfers, ..
            }
            | Dt9836Fault::ShortTransfer { after_transfers }
            | Dt9836Fault::Babble { after_transfers }
            | Dt9836Fault::Disconnect { after_transfers }
            | Dt9836Fault::Reenumerate { after_transfers }
            | Dt9836Fault::FifoOverflow { after_transfers } => *after_transfers,
        }
    }
}

impl crate::emulator_faults::CountedFault for Dt9836Fault {
    const COUNT_KEY: &'static str = "after_transfers";

    fn check(&self) -> Result<(), String> {
        if let Dt9836Fault::Stall { endpoint, .. } = self {
            if Endpoint::from_address(*endpoint).is_none() {
                return Err(format!(
                    "endpoint 0x{endpoint:02X} is not one of the board's (0x01, 0x81, 0x82, 0x06, 0x88)"
                ));
            }
        }
        let n = self.after_transfers();
        if n > MAX_AFTER_TRANSFERS {
            return Err(format!(
                "after_transfers at most {MAX_AFTER_TRANSFERS} (got {n})"
            ));
        }
        Ok(())
    }
}
