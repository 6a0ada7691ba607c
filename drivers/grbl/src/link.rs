//! The serial link: one OS thread owns the port, splits what arrives into lines and
//! streams G-code lines by character counting.
//!
//! GRBL acknowledges every line with `ok` or `error:N`, in order, and holds lines in a
//! 128-byte receive buffer. The link counts the bytes of lines sent but not yet
//! acknowledged and never sends a line that would take them past [`RX_BUFFER`]; a line
//! longer than that is refused. Lines end with `\n` only (`\r\n` earns two `ok`s).
//! Real-time bytes ([`realtime`]) are written at once, outside the count. Status reports,
//! alarms and messages arrive between the replies and go to the event channel; the
//! data lines answering a command (`$$`, `$#`, `$I`, `$G`) are returned with its `ok`.
//! A soft reset (sent, or seen as a new banner) flushes GRBL's buffers: the count
//! restarts and every pending line fails with [`GrblError::Flushed`].
//!
//! The thread never blocks the runtime: it reads with a short timeout, and between reads
//! takes commands from a channel. Dropping every [`Link`] handle ends it and closes the
//! port.

use crate::report::{self, ParseError, Report};
use crate::GrblError;
use std::collections::VecDeque;
use std::io::{Read, Write};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;
use tokio::sync::{mpsc as tmpsc, oneshot};

/// GRBL 1.1's usable receive buffer, bytes (`RX_BUFFER_SIZE` 128, minus one).
pub const RX_BUFFER: usize = 127;

/// How long one read waits before the thread looks at its commands again.
const READ_SLICE: Duration = Duration::from_millis(1);

/// Longest line kept while waiting for its `\n` (GRBL's lines are far shorter).
const MAX_INCOMING: usize = 1024;

/// GRBL 1.1's real-time commands.
pub mod realtime {
    /// Status report query.
    pub const STATUS: u8 = b'?';
    /// Feed hold.
    pub const HOLD: u8 = b'!';
    /// Cycle start / resume.
    pub const RESUME: u8 = b'~';
    /// Soft reset (ctrl-x).
    pub const RESET: u8 = 0x18;
    /// Jog cancel.
    pub const JOG_CANCEL: u8 = 0x85;
}

/// The controller's answer to one line.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    /// `Ok(())` for `ok`, `Err(n)` for `error:N`.
    pub outcome: Result<(), u8>,
    /// Data lines that arrived while the line was the oldest unanswered one (settings,
    /// parameters, parser state, build info).
    pub lines: Vec<Report>,
    /// Number of the reply line among every line received on this link (see
    /// [`Event::Report`]): reports numbered higher came after the reply.
    pub line: u64,
}

/// What the link saw, apart from replies.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A status report, alarm, message or banner, and its number among every line
    /// received on this link (numbers replies and reports in one order).
    Report(u64, Report),
    /// A line the parser could not read (logged by the caller, otherwise ignored).
    Unreadable(ParseError),
    /// The port failed or closed; the thread has ended.
    Closed(GrblError),
}

/// Where a line's reply arrives.
pub type ReplyReceiver = oneshot::Receiver<Result<Reply, GrblError>>;

enum Command {
    Line {
        id: u64,
        text: String,
        reply: oneshot::Sender<Result<Reply, GrblError>>,
    },
    Realtime(u8),
    Close(oneshot::Sender<()>),
    Forget(u64),
}

/// A handle on the link thread (cheap to clone).
#[derive(Debug, Clone)]
pub struct Link {
    tx: mpsc::Sender<Command>,
    port: String,
    next_id: Arc<AtomicU64>,
}

/// Whether a line may be streamed: printable ASCII without GRBL's real-time
/// characters, and short enough for the receive buffer with its `\n`.
pub fn check_line(line: &str) -> Result<(), GrblError> {
    let bad = |reason: &str| {
        Err(GrblError::BadLine {
            line: line.chars().take(80).collect(),
            reason: reason.to_owned(),
        })
    };
    if line.len() + 1 > RX_BUFFER {
        return bad(&format!(
            "{} bytes with its newline, longer than GRBL's {RX_BUFFER}-byte receive buffer",
            line.len() + 1
        ));
    }
    if line
        .bytes()
        .any(|b| !(b' '..=b'}').contains(&b) || b == b'?' || b == b'!')
    {
        return bad("contains a control or real-time character");
    }
    Ok(())
}

impl Link {
    /// Opens `port` at `baud` and starts the thread; events go to the returned
    /// receiver.
    pub fn open(
        port: &str,
        baud: u32,
    ) -> Result<(Link, tmpsc::UnboundedReceiver<Event>), GrblError> {
        let serial = serialport::new(port, baud)
            .timeout(READ_SLICE)
            .open_native()
            .map_err(|e| GrblError::open(port, &e))?;
        Ok(Self::start(serial, port))
    }

    /// Starts the thread on an open port (any `Read + Write` whose reads time out,
    /// e.g. one end of a pty pair).
    pub fn start<P: Read + Write + Send + 'static>(
        port: P,
        name: &str,
    ) -> (Link, tmpsc::UnboundedReceiver<Event>) {
        let (tx, rx) = mpsc::channel();
        let (etx, erx) = tmpsc::unbounded_channel();
        let t = Thread {
            port,
            name: name.to_owned(),
            commands: rx,
            events: etx,
            queued: VecDeque::new(),
            in_flight: VecDeque::new(),
            used: 0,
            incoming: Vec::new(),
            received: 0,
        };
        let spawned = std::thread::Builder::new()
            .name(format!("grbl {name}"))
            .spawn(move || t.run());
        if let Err(e) = spawned {
            // No thread: the handle's commands fail as disconnected.
            drop(e);
        }
        (
            Link {
                tx,
                port: name.to_owned(),
                next_id: Arc::new(AtomicU64::new(0)),
            },
            erx,
        )
    }

    /// The port's name.
    pub fn port(&self) -> &str {
        &self.port
    }

    /// Queues `line` (without line ending) and waits for its reply. Cancel-safe: the
    /// reply is still counted by the thread when the future is dropped.
    pub async fn send(&self, line: &str) -> Result<Reply, GrblError> {
        let (_, rx) = self.submit(line)?;
        rx.await.map_err(|_| self.gone())?
    }

    /// Queues `line` (without line ending); its reply comes on the receiver. The id
    /// names the line to [`Link::forget`].
    pub fn submit(&self, line: &str) -> Result<(u64, ReplyReceiver), GrblError> {
        check_line(line)?;
        let id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let (reply, rx) = oneshot::channel();
        self.tx
            .send(Command::Line {
                id,
                text: line.to_owned(),
                reply,
            })
            .map_err(|_| self.gone())?;
        Ok((id, rx))
    }

    /// Gives up on line `id`'s reply: taken as lost, its bytes no longer count. (If the
    /// reply was only late, it will be taken for the next line's: the lesser harm than
    /// every later reply shifting by one.)
    pub fn forget(&self, id: u64) {
        let _ = self.tx.send(Command::Forget(id));
    }

    /// Writes a real-time byte at once.
    pub fn realtime(&self, byte: u8) -> Result<(), GrblError> {
        self.tx
            .send(Command::Realtime(byte))
            .map_err(|_| self.gone())
    }

    /// Closes the port and waits (at most `limit`) until the thread has let go of it,
    /// so that it can be opened again. Lines still pending fail as disconnected.
    pub async fn close(&self, limit: Duration) {
        let (done, rx) = oneshot::channel();
        if self.tx.send(Command::Close(done)).is_ok() {
            let _ = tokio::time::timeout(limit, rx).await;
        }
    }

    fn gone(&self) -> GrblError {
        GrblError::Disconnected {
            port: self.port.clone(),
            reason: "link closed".into(),
        }
    }
}

struct Pending {
    id: u64,
    text: String,
    reply: oneshot::Sender<Result<Reply, GrblError>>,
}

struct InFlight {
    pending: Pending,
    bytes: usize,
    lines: Vec<Report>,
}

struct Thread<P> {
    port: P,
    name: String,
    commands: mpsc::Receiver<Command>,
    events: tmpsc::UnboundedSender<Event>,
    queued: VecDeque<Pending>,
    in_flight: VecDeque<InFlight>,
    /// Bytes sent and not yet acknowledged.
    used: usize,
    incoming: Vec<u8>,
    /// Lines received so far.
    received: u64,
}

impl<P: Read + Write> Thread<P> {
    fn run(mut self) {
        let mut closer = None;
        let err = self.serve(&mut closer);
        self.fail_all(|| err.clone());
        let _ = self.events.send(Event::Closed(err));
        // Let go of the port before saying it is closed.
        drop(self);
        if let Some(c) = closer {
            let _ = c.send(());
        }
    }

    /// Runs until the port fails, the driver closes it or every handle is gone.
    fn serve(&mut self, closer: &mut Option<oneshot::Sender<()>>) -> GrblError {
        let mut buf = [0u8; 256];
        loop {
            loop {
                match self.commands.try_recv() {
                    Ok(Command::Line { id, text, reply }) => {
                        self.queued.push_back(Pending { id, text, reply })
                    }
                    Ok(Command::Forget(id)) => {
                        self.queued.retain(|p| p.id != id);
                        if let Some(i) = self.in_flight.iter().position(|f| f.pending.id == id) {
                            if let Some(f) = self.in_flight.remove(i) {
                                self.used = self.used.saturating_sub(f.bytes);
                            }
                        }
                    }
                    Ok(Command::Realtime(b)) => {
                        if let Err(e) = self.write(&[b]) {
                            return e;
                        }
                        if b == realtime::RESET {
                            self.flush();
                        }
                    }
                    Ok(Command::Close(done)) => {
                        *closer = Some(done);
                        return GrblError::Disconnected {
                            port: self.name.clone(),
                            reason: "closed by the driver".into(),
                        };
                    }
                    Err(mpsc::TryRecvError::Empty) => break,
                    Err(mpsc::TryRecvError::Disconnected) => {
                        return GrblError::Disconnected {
                            port: self.name.clone(),
                            reason: "closed by the driver".into(),
                        }
                    }
                }
            }
            if let Err(e) = self.stream() {
                return e;
            }
            match self.port.read(&mut buf) {
                Ok(0) => {
                    return GrblError::io(
                        &self.name,
                        &std::io::Error::from(std::io::ErrorKind::UnexpectedEof),
                    )
                }
                Ok(n) => self.take(&buf[..n]),
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::Interrupted
                            | std::io::ErrorKind::WouldBlock
                    ) => {}
                Err(e) => return GrblError::io(&self.name, &e),
            }
        }
    }

    fn write(&mut self, bytes: &[u8]) -> Result<(), GrblError> {
        self.port
            .write_all(bytes)
            .and_then(|()| self.port.flush())
            .map_err(|e| GrblError::io(&self.name, &e))
    }

    /// Sends queued lines while they fit in the receive buffer.
    fn stream(&mut self) -> Result<(), GrblError> {
        while let Some(p) = self.queued.front() {
            let bytes = p.text.len() + 1;
            if self.used + bytes > RX_BUFFER {
                break;
            }
            let Some(p) = self.queued.pop_front() else {
                break;
            };
            let mut out = p.text.clone().into_bytes();
            out.push(b'\n');
            self.write(&out)?;
            self.used += bytes;
            self.in_flight.push_back(InFlight {
                pending: p,
                bytes,
                lines: Vec::new(),
            });
        }
        Ok(())
    }

    fn take(&mut self, bytes: &[u8]) {
        for &b in bytes {
            match b {
                b'\n' => {
                    let raw = std::mem::take(&mut self.incoming);
                    let line = String::from_utf8_lossy(&raw);
                    let line = line.trim_end_matches('\r');
                    if !line.trim().is_empty() {
                        self.line(line);
                    }
                }
                _ if self.incoming.len() < MAX_INCOMING => self.incoming.push(b),
                _ => {}
            }
        }
    }

    fn line(&mut self, line: &str) {
        self.received += 1;
        let n = self.received;
        let r = match report::parse(line) {
            Ok(r) => r,
            Err(e) => {
                let _ = self.events.send(Event::Unreadable(e));
                return;
            }
        };
        match r {
            Report::Ok => self.answer(Ok(())),
            Report::Error(n) => self.answer(Err(n)),
            Report::Banner(_) => {
                // The controller restarted: its buffers are empty.
                self.flush();
                let _ = self.events.send(Event::Report(n, r));
            }
            Report::Setting { .. }
            | Report::StartupLine { .. }
            | Report::Parameter { .. }
            | Report::ParserState(_)
            | Report::Version(_)
            | Report::Options(_)
            | Report::Help(_)
            | Report::Echo(_)
                if !self.in_flight.is_empty() =>
            {
                if let Some(f) = self.in_flight.front_mut() {
                    f.lines.push(r);
                }
            }
            r => {
                let _ = self.events.send(Event::Report(n, r));
            }
        }
    }

    fn answer(&mut self, outcome: Result<(), u8>) {
        // An `ok` with nothing in flight (a stray `\r`, a line from before we
        // connected) is ignored.
        if let Some(f) = self.in_flight.pop_front() {
            self.used = self.used.saturating_sub(f.bytes);
            let _ = f.pending.reply.send(Ok(Reply {
                outcome,
                lines: f.lines,
                line: self.received,
            }));
        }
    }

    /// GRBL dropped everything it had: fail the lines in flight (and queued: they were
    /// meant for the controller as it was), restart the count.
    fn flush(&mut self) {
        self.fail_all_flushed();
        self.used = 0;
    }

    fn fail_all_flushed(&mut self) {
        for f in self.in_flight.drain(..) {
            let line = f.pending.text;
            let _ = f.pending.reply.send(Err(GrblError::Flushed { line }));
        }
        for p in self.queued.drain(..) {
            let line = p.text;
            let _ = p.reply.send(Err(GrblError::Flushed { line }));
        }
    }

    fn fail_all(&mut self, err: impl Fn() -> GrblError) {
        for f in self.in_flight.drain(..) {
            let _ = f.pending.reply.send(Err(err()));
        }
        for p in self.queued.drain(..) {
            let _ = p.reply.send(Err(err()));
        }
        self.used = 0;
    }
}

#[cfg(test)]
#[path = "link_tests.rs"]
mod tests;
