//! The emulated USB side: [`Dt9836Emulator`] owns the board, [`EmulatedBus`] finds and
//! opens it, [`EmulatedDevice`] is one open handle. The transfers' waits are tokio
//! sleeps bounded by each transfer's own timeout.

use super::board::{Board, RecordFaults};
use super::boot::{Fx2Boot, Released};
use super::config::Dt9836EmulatorConfig;
use super::faults::Dt9836Fault;
use super::record::{Synth, FAR};
use crate::clock::SimClock;
use crate::emulator_faults::{self, RandomFaults};
use crate::world::SharedWorld;
use crate::SimError;
use async_trait::async_trait;
use std::collections::{BTreeMap, HashSet, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;
use tokio::time::Instant;
use vinescan_dt9836::eeprom::{PRODUCT_ID_BOOT, PRODUCT_ID_RUNNING, VENDOR_ID};
use vinescan_dt9836::packet;
use vinescan_dt9836::transport::{
    Endpoint, TransportError, UsbBus, UsbDevice, UsbId, VendorRequest,
};

/// The bus number the emulated board sits on.
pub const BUS: u8 = 1;
/// Longest sleep between two looks at the board while a transfer waits.
const POLL: Duration = Duration::from_millis(2);

/// Why the board leaves the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Leave {
    /// Power cycle: back pre-firmware.
    PowerCycle,
    /// Re-enumeration with the firmware running (a fault).
    Reenumerate,
    /// The firmware has just been released: back as 0x3698 with a fresh firmware.
    FirmwareStart,
}

/// Everything behind the emulator's lock.
#[derive(Debug)]
struct State {
    cfg: Dt9836EmulatorConfig,
    synth: Synth,
    boot: Fx2Boot,
    board: Board,
    /// The firmware runs (product id 0x3698).
    firmware: bool,
    /// On the bus now.
    present: bool,
    /// When the board comes back, while it is off the bus.
    back_at: Option<Instant>,
    /// Changes at every enumeration: handles of an older one are dead.
    session: u64,
    /// The device address of the current enumeration.
    address: u8,
    halted: HashSet<Endpoint>,
    replies: VecDeque<Vec<u8>>,
    /// Faults with the transfer count at which they are armed.
    faults: Vec<(u64, Dt9836Fault)>,
    /// Faults drawn at each transfer.
    random: RandomFaults<Dt9836Fault>,
    transfers: u64,
    downloads: Vec<BTreeMap<u16, u8>>,
    served_before: u64,
}

impl State {
    fn new_board(&self) -> Board {
        Board::new(
            self.cfg.version_id,
            self.cfg.input_fifo_samples,
            self.cfg.serial_bytes().unwrap_or_default(),
        )
    }

    fn product_id(&self) -> u16 {
        if self.firmware {
            PRODUCT_ID_RUNNING
        } else {
            PRODUCT_ID_BOOT
        }
    }

    /// Brings the bus up to `now`: a board whose delay has passed is back.
    fn tick(&mut self, now: Instant) {
        if let Some(at) = self.back_at {
            if now >= at {
                self.back_at = None;
                self.present = true;
                self.session += 1;
                // Addresses 2..=127, a new one at each enumeration.
                self.address = if self.address >= 127 {
                    2
                } else {
                    self.address + 1
                };
            }
        }
    }

    fn leave(&mut self, why: Leave, now: Instant) {
        self.present = false;
        self.session += 1;
        self.back_at = Some(now + Duration::from_millis(self.cfg.reenumerate_ms));
        self.halted.clear();
        self.replies.clear();
        match why {
            Leave::PowerCycle => {
                self.firmware = false;
                self.boot = Fx2Boot::new();
                self.served_before += self.board.served;
                self.board = self.new_board();
            }
            Leave::Reenumerate => self.board.discard_records(),
            Leave::FirmwareStart => {
                self.firmware = true;
                self.served_before += self.board.served;
                self.board = self.new_board();
            }
        }
    }

    fn id(&self) -> UsbId {
        UsbId {
            bus: BUS,
            address: self.address,
            vendor_id: VENDOR_ID,
            product_id: self.product_id(),
            serial: None,
        }
    }

    /// Faults armed by now that act by themselves (disconnects) or on the next record.
    fn fire_armed(&mut self, now: Instant) {
        let t = self.transfers;
        let mut leave = None;
        self.faults.retain(|(at, f)| {
            if *at > t {
                return true;
            }
            match f {
                Dt9836Fault::Disconnect { .. } => leave = Some(Leave::PowerCycle),
                Dt9836Fault::Reenumerate { .. } => leave = leave.or(Some(Leave::Reenumerate)),
                _ => return true,
            }
            false
        });
        let mut rf = RecordFaults::default();
        self.faults.retain(|(at, f)| match f {
            Dt9836Fault::ShortTransfer { .. } if *at <= t => {
                rf.short = true;
                false
            }
            Dt9836Fault::FifoOverflow { .. } if *at <= t => {
                rf.overflow = true;
                false
            }
            _ => true,
        });
        self.board.record_faults.short |= rf.short;
        self.board.record_faults.overflow |= rf.overflow;
        if let Some(why) = leave {
            if self.present {
                self.leave(why, now);
            }
        }
    }

    /// Takes an armed fault of this kind, if one is armed.
    fn take_fault(&mut self, pick: impl Fn(&Dt9836Fault) -> bool) -> bool {
        let t = self.transfers;
        match self.faults.iter().position(|(at, f)| *at <= t && pick(f)) {
            Some(i) => {
                self.faults.remove(i);
                true
            }
            None => false,
        }
    }

    /// The start of every transfer of a handle of `session`: counts it, fires the faults
    /// due, and fails if the handle is dead or the endpoint halted.
    fn begin(
        &mut self,
        session: u64,
        endpoint: Option<Endpoint>,
        what: &str,
        now: Instant,
    ) -> Result<(), TransportError> {
        self.tick(now);
        if !self.present || session != self.session {
            return Err(TransportError::Disconnected(what.to_owned()));
        }
        // Faults are armed by the transfers made before this one, random ones at this
        // one (not again while the same one still waits for its endpoint or reply).
        for f in self.random.draw() {
            if !self.faults.iter().any(|(_, armed)| *armed == f) {
                self.faults.push((self.transfers, f));
            }
        }
        self.fire_armed(now);
        if !self.present {
            return Err(TransportError::Disconnected(what.to_owned()));
        }
        if let Some(e) = endpoint {
            let address = e.address();
            if self.take_fault(
                |f| matches!(f, Dt9836Fault::Stall { endpoint, .. } if *endpoint == address),
            ) {
                self.halted.insert(e);
            }
        }
        self.transfers += 1;
        if endpoint.is_some_and(|e| self.halted.contains(&e)) {
            return Err(TransportError::Stall(what.to_owned()));
        }
        Ok(())
    }

    fn arm(&mut self, fault: Dt9836Fault) {
        let at = self.transfers.saturating_add(fault.after_transfers());
        self.faults.push((at, fault));
    }
}

/// The shared part of the emulator, its bus and its handles.
#[derive(Debug)]
struct Shared {
    state: Mutex<State>,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic while holding the lock leaves a usable state: take it anyway.
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// A DT9836 board emulated behind the transport traits of `vinescan-dt9836`, sharing
/// the rig's world and clock (see the [module docs](super)). Clones share the board.
#[derive(Debug, Clone)]
pub struct Dt9836Emulator {
    shared: Arc<Shared>,
}

impl Dt9836Emulator {
    /// A board on the bus as `config` says, recording `world` at `clock`'s time; `seed`
    /// seeds its noise (the same seed as a [`crate::SimDaq`] gives the same records).
    /// Fails with [`SimError::Config`] naming the `emulators.dt9836.*` key at fault.
    pub fn new(
        config: Dt9836EmulatorConfig,
        world: SharedWorld,
        clock: Arc<SimClock>,
        seed: u64,
    ) -> Result<Self, SimError> {
        config.validate().map_err(|e| SimError::Config {
            key: e.key,
            reason: e.reason,
        })?;
        let board = Board::new(
            config.version_id,
            config.input_fifo_samples,
            config.serial_bytes().unwrap_or_default(),
        );
        let mut state = State {
            firmware: config.firmware_loaded,
            synth: Synth::new(world, clock, seed),
            boot: Fx2Boot::new(),
            board,
            present: true,
            back_at: None,
            session: 1,
            address: 2,
            halted: HashSet::new(),
            replies: VecDeque::new(),
            faults: Vec::new(),
            random: RandomFaults::new(&config.faults),
            transfers: 0,
            downloads: Vec::new(),
            served_before: 0,
            cfg: config,
        };
        for f in emulator_faults::counted(&state.cfg.faults)
            .cloned()
            .collect::<Vec<_>>()
        {
            state.arm(f);
        }
        Ok(Self {
            shared: Arc::new(Shared {
                state: Mutex::new(state),
            }),
        })
    }

    /// The emulated bus: `find(0x0867)` lists the board while it is on the bus, `open`
    /// gives a handle to the current enumeration.
    pub fn bus(&self) -> Arc<dyn UsbBus> {
        Arc::new(EmulatedBus {
            shared: Arc::clone(&self.shared),
        })
    }

    /// Arms `fault` now (its `after_transfers` counted from here). A `disconnect` or
    /// `reenumerate` with `after_transfers = 0` drops the board at once.
    pub fn inject(&self, fault: Dt9836Fault) {
        let mut s = self.shared.lock();
        s.arm(fault);
        let now = Instant::now();
        s.tick(now);
        s.fire_armed(now);
    }

    /// The images downloaded so far, in order (loader, then firmware, then again after
    /// a power cycle): every byte written by 0xA0 (internal RAM) and 0xA3 (external
    /// RAM) between two CPU releases, by address.
    pub fn sim_downloads(&self) -> Vec<BTreeMap<u16, u8>> {
        self.shared.lock().downloads.clone()
    }

    /// A local-bus register as the host would read it now, or `None` while the
    /// firmware does not run.
    pub fn sim_register(&self, address: u16) -> Option<u16> {
        let mut s = self.shared.lock();
        if !s.firmware {
            return None;
        }
        Some(s.board.read_register(address, Instant::now()))
    }

    /// The EEPROM's 16 bytes.
    pub fn sim_eeprom(&self) -> [u8; 16] {
        self.shared.lock().board.eeprom()
    }

    /// Random faults fired so far (the config's entries with a `probability`).
    pub fn sim_random_faults_fired(&self) -> u64 {
        self.shared.lock().random.fired()
    }

    /// Transfers counted so far (those made while the board was on the bus).
    pub fn sim_transfers(&self) -> u64 {
        self.shared.lock().transfers
    }

    /// Records synthesized so far (acquisitions served), across power cycles.
    pub fn sim_acquisitions(&self) -> u64 {
        let s = self.shared.lock();
        s.served_before + s.board.served
    }

    /// The product id the board enumerates with now (0x9836 before firmware, 0x3698
    /// after), or `None` while it is off the bus.
    pub fn sim_product_id(&self) -> Option<u16> {
        let mut s = self.shared.lock();
        s.tick(Instant::now());
        s.present.then(|| s.product_id())
    }

    /// The board as enumeration shows it now, or `None` while it is off the bus.
    pub fn sim_usb_id(&self) -> Option<UsbId> {
        let mut s = self.shared.lock();
        s.tick(Instant::now());
        s.present.then(|| s.id())
    }
}

/// The bus the emulated board sits on (from [`Dt9836Emulator::bus`]).
#[derive(Debug)]
pub struct EmulatedBus {
    shared: Arc<Shared>,
}

#[async_trait]
impl UsbBus for EmulatedBus {
    async fn find(&self, vendor_id: u16) -> Result<Vec<UsbId>, TransportError> {
        let mut s = self.shared.lock();
        s.tick(Instant::now());
        Ok(if s.present && vendor_id == VENDOR_ID {
            vec![s.id()]
        } else {
            Vec::new()
        })
    }

    async fn open(&self, id: &UsbId) -> Result<Box<dyn UsbDevice>, TransportError> {
        let mut s = self.shared.lock();
        s.tick(Instant::now());
        if !s.present || s.id() != *id {
            return Err(TransportError::Other {
                what: format!("opening {id}"),
                reason: "no such device on the bus (gone or re-enumerated)".into(),
            });
        }
        Ok(Box::new(EmulatedDevice {
            shared: Arc::clone(&self.shared),
            id: id.clone(),
            session: s.session,
        }))
    }
}

/// One open handle of the emulated board; dead (every call `Disconnected`) once the
/// board has left the bus, even after it is back.
#[derive(Debug)]
pub struct EmulatedDevice {
    shared: Arc<Shared>,
    id: UsbId,
    session: u64,
}

/// What a waiting transfer's look at the board gave.
enum Look<T> {
    Done(Result<T, TransportError>),
    /// Nothing yet; look again at this instant at the latest.
    Wait(Option<Instant>),
}

impl EmulatedDevice {
    /// Looks at the board with `look` until it gives an answer or the deadline passes
    /// (then [`TransportError::Timeout`]). Every look re-checks the handle.
    async fn wait<T>(
        &self,
        endpoint: Endpoint,
        timeout: Duration,
        mut look: impl FnMut(&mut State, Instant, bool) -> Look<T>,
    ) -> Result<T, TransportError> {
        let what = format!("reading {}", endpoint.name());
        let now = Instant::now();
        let deadline = now.checked_add(timeout).unwrap_or(now + FAR);
        {
            let mut s = self.shared.lock();
            s.begin(self.session, Some(endpoint), &what, Instant::now())?;
        }
        loop {
            let wake = {
                let mut s = self.shared.lock();
                let now = Instant::now();
                s.tick(now);
                if !s.present || s.session != self.session {
                    return Err(TransportError::Disconnected(what));
                }
                match look(&mut s, now, now >= deadline) {
                    Look::Done(r) => return r,
                    Look::Wait(_) if now >= deadline => {
                        return Err(TransportError::Timeout { what, timeout });
                    }
                    Look::Wait(at) => at.map_or(deadline, |a| a.min(deadline)),
                }
            };
            // At least a microsecond, so that a paused test clock moves on.
            let now = Instant::now();
            let next = wake.min(now + POLL).max(now + Duration::from_micros(1));
            tokio::time::sleep_until(next).await;
        }
    }
}

#[async_trait]
impl UsbDevice for EmulatedDevice {
    fn id(&self) -> &UsbId {
        &self.id
    }

    async fn control_out(
        &mut self,
        request: VendorRequest,
        data: &[u8],
        _timeout: Duration,
    ) -> Result<(), TransportError> {
        let what = format!(
            "vendor request 0x{:02X} at 0x{:04X}",
            request.request, request.value
        );
        let now = Instant::now();
        let mut s = self.shared.lock();
        s.begin(self.session, None, &what, now)?;
        if s.firmware {
            return Err(TransportError::Stall(format!(
                "{what}: the running firmware takes no vendor request"
            )));
        }
        match s.boot.control(request.request, request.value, data) {
            Err(reason) => Err(TransportError::Stall(format!("{what}: {reason}"))),
            Ok(None) => Ok(()),
            Ok(Some((released, image))) => {
                if !image.is_empty() {
                    s.downloads.push(image);
                }
                if released == Released::Firmware {
                    s.leave(Leave::FirmwareStart, now);
                }
                Ok(())
            }
        }
    }

    async fn bulk_out(
        &mut self,
        endpoint: Endpoint,
        data: &[u8],
        _timeout: Duration,
    ) -> Result<(), TransportError> {
        let what = format!("writing {}", endpoint.name());
        let now = Instant::now();
        let mut s = self.shared.lock();
        s.begin(self.session, Some(endpoint), &what, now)?;
        if !s.firmware {
            return Err(TransportError::Stall(format!(
                "{what}: no firmware runs yet"
            )));
        }
        match endpoint {
            Endpoint::Command => {
                let channels = s.board.analog_channels();
                let cmd = match packet::parse(data, channels) {
                    Ok(c) => c,
                    Err(e) => {
                        s.halted.insert(endpoint);
                        return Err(TransportError::Stall(format!("{what}: {e}")));
                    }
                };
                let State { board, synth, .. } = &mut *s;
                let reply = board.execute(&cmd, now, synth);
                let bytes =
                    packet::encode_reply(&cmd, &reply).map_err(|e| TransportError::Other {
                        what: what.clone(),
                        reason: format!("emulator fault: {e}"),
                    })?;
                if !bytes.is_empty() {
                    s.replies.push_back(bytes);
                }
                Ok(())
            }
            Endpoint::DaStream => {
                s.board.load_dac(data);
                Ok(())
            }
            _ => Err(TransportError::Other {
                what,
                reason: "not an OUT endpoint".into(),
            }),
        }
    }

    async fn bulk_in(
        &mut self,
        endpoint: Endpoint,
        max_len: usize,
        timeout: Duration,
    ) -> Result<Vec<u8>, TransportError> {
        let what = format!("reading {}", endpoint.name());
        {
            let mut s = self.shared.lock();
            if !s.firmware && s.present && s.session == self.session {
                s.begin(self.session, Some(endpoint), &what, Instant::now())?;
                return Err(TransportError::Stall(format!(
                    "{what}: no firmware runs yet"
                )));
            }
        }
        match endpoint {
            Endpoint::Reply => {
                self.wait(endpoint, timeout, |s, _, _| {
                    let Some(len) = s.replies.front().map(Vec::len) else {
                        return Look::Wait(None);
                    };
                    let babble = s.take_fault(|f| matches!(f, Dt9836Fault::Babble { .. }));
                    if babble || len > max_len {
                        s.replies.pop_front();
                        return Look::Done(Err(TransportError::Babble(format!(
                            "reading {}",
                            endpoint.name()
                        ))));
                    }
                    Look::Done(Ok(s.replies.pop_front().unwrap_or_default()))
                })
                .await
            }
            Endpoint::AdStream => {
                self.wait(endpoint, timeout, |s, now, late| {
                    s.board.refresh(now);
                    let Some(st) = s.board.stream_mut() else {
                        return Look::Wait(None);
                    };
                    if st.exhausted() {
                        return Look::Wait(None);
                    }
                    let want = max_len.min(st.remaining());
                    let have = st.available(now);
                    if have >= want || (late && have > 0) {
                        return Look::Done(Ok(st.take(now, max_len)));
                    }
                    Look::Wait(Some(st.ready_for(want)))
                })
                .await
            }
            // The layout of the firmware's messages is not known: none is ever sent.
            Endpoint::Messages => {
                self.wait(endpoint, timeout, |_, _, _| Look::Wait(None))
                    .await
            }
            _ => Err(TransportError::Other {
                what,
                reason: "not an IN endpoint".into(),
            }),
        }
    }

    async fn clear_halt(&mut self, endpoint: Endpoint) -> Result<(), TransportError> {
        let what = format!("clearing the halt of {}", endpoint.name());
        let mut s = self.shared.lock();
        s.begin(self.session, None, &what, Instant::now())?;
        s.halted.remove(&endpoint);
        Ok(())
    }
}
