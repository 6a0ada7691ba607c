//! One opened board running its firmware: commands and their answers, and the two
//! sample streams, each transfer under its deadline.

use crate::command::{Command, Reply};
use crate::error::Dt9836Error;
use crate::transport::{Endpoint, TransportError, UsbDevice, UsbId};
use std::time::Duration;
use tokio::time::Instant;

/// Largest A/D transfer asked for at once, bytes (a multiple of the 512-byte
/// high-speed bulk packet).
pub const AD_TRANSFER_MAX: usize = 64 * 1024;

/// A board with its firmware running, behind the transport.
pub struct Board {
    device: Box<dyn UsbDevice>,
    command_timeout: Duration,
}

impl std::fmt::Debug for Board {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Board")
            .field("id", self.device.id())
            .field("command_timeout", &self.command_timeout)
            .finish()
    }
}

impl Board {
    /// Wraps an opened device; every command and answer waits at most
    /// `command_timeout`.
    pub fn new(device: Box<dyn UsbDevice>, command_timeout: Duration) -> Self {
        Self {
            device,
            command_timeout,
        }
    }

    /// The device as it was found.
    pub fn id(&self) -> &UsbId {
        self.device.id()
    }

    /// Sends `command` (split into packets when it is a multi command with more
    /// entries than one packet holds) and reads and checks each answer. The answers of
    /// a split multi-read come back joined, as one.
    pub async fn run(&mut self, command: &Command) -> Result<Reply, Dt9836Error> {
        let mut joined: Option<Reply> = None;
        for part in command.split() {
            let packet = part.encode()?;
            let sent = self
                .device
                .bulk_out(Endpoint::Command, &packet, self.command_timeout)
                .await;
            self.after(Endpoint::Command, sent).await?;
            let len = part.reply_len();
            let reply = if len == 0 {
                Reply::None
            } else {
                let got = self
                    .device
                    .bulk_in(Endpoint::Reply, len, self.command_timeout)
                    .await;
                let bytes = self.after(Endpoint::Reply, got).await?;
                part.decode_reply(&bytes)?
            };
            joined = Some(match (joined, reply) {
                (None, r) => r,
                (Some(Reply::Bytes(mut a)), Reply::Bytes(b)) => {
                    a.extend(b);
                    Reply::Bytes(a)
                }
                (Some(Reply::Words(mut a)), Reply::Words(b)) => {
                    a.extend(b);
                    Reply::Words(a)
                }
                (Some(_), r) => r,
            });
        }
        Ok(joined.unwrap_or(Reply::None))
    }

    /// Passes a transfer's result on; after a stall, first clears the endpoint's halt
    /// (best effort), so that the next transfer can succeed: the stalled one is lost.
    async fn after<T>(
        &mut self,
        endpoint: Endpoint,
        result: Result<T, TransportError>,
    ) -> Result<T, Dt9836Error> {
        if let Err(TransportError::Stall(_)) = &result {
            let _ = self.device.clear_halt(endpoint).await;
        }
        result.map_err(Dt9836Error::from)
    }

    /// Writes one register.
    pub async fn write(&mut self, address: u16, value: u16) -> Result<(), Dt9836Error> {
        self.run(&Command::WriteRegister { address, value })
            .await
            .map(|_| ())
    }

    /// Writes several registers in order (as few multi-write packets as hold them).
    pub async fn write_all(&mut self, writes: &[(u16, u16)]) -> Result<(), Dt9836Error> {
        if writes.is_empty() {
            return Ok(());
        }
        self.run(&Command::WriteRegisters {
            writes: writes.to_vec(),
        })
        .await
        .map(|_| ())
    }

    /// Reads one register.
    pub async fn read(&mut self, address: u16) -> Result<u16, Dt9836Error> {
        match self.run(&Command::ReadRegister { address }).await? {
            Reply::Word(w) => Ok(w),
            other => Err(Dt9836Error::Garbage {
                command: "read register",
                reason: format!("answer {other:?} instead of one word"),
            }),
        }
    }

    /// Sends the D/A samples as one transfer on the D/A stream.
    pub async fn send_da(&mut self, bytes: &[u8]) -> Result<(), Dt9836Error> {
        let timeout = self.command_timeout;
        let sent = self
            .device
            .bulk_out(Endpoint::DaStream, bytes, timeout)
            .await;
        self.after(Endpoint::DaStream, sent).await
    }

    /// Reads exactly `len` bytes of the A/D stream by `deadline`, handing each
    /// transfer to `sink`. More data than asked for is babble; a stream that stops
    /// early is a timeout at the deadline.
    pub async fn read_ad(
        &mut self,
        len: usize,
        deadline: Instant,
        mut sink: impl FnMut(&[u8]),
    ) -> Result<(), Dt9836Error> {
        let mut got = 0usize;
        while got < len {
            let now = Instant::now();
            let Some(left) = deadline
                .checked_duration_since(now)
                .filter(|d| !d.is_zero())
            else {
                return Err(Dt9836Error::StreamTimeout { got, expected: len });
            };
            let want = (len - got).min(AD_TRANSFER_MAX);
            let want = want.div_ceil(512) * 512;
            let bytes = match self.device.bulk_in(Endpoint::AdStream, want, left).await {
                Ok(b) => b,
                Err(TransportError::Timeout { .. }) => {
                    return Err(Dt9836Error::StreamTimeout { got, expected: len })
                }
                Err(e) => return self.after(Endpoint::AdStream, Err(e)).await,
            };
            if got + bytes.len() > len {
                return Err(TransportError::Babble(format!(
                    "A/D stream: {} bytes, {len} expected",
                    got + bytes.len()
                ))
                .into());
            }
            got += bytes.len();
            sink(&bytes);
        }
        Ok(())
    }

    /// Gives the device back (to be dropped, which releases it).
    pub fn into_device(self) -> Box<dyn UsbDevice> {
        self.device
    }
}
