//! The board with its firmware running: the local-bus register file, FX2 memory, the
//! EEPROM and other I2C reads, the command set, and the acquisition control (arm,
//! trigger, stop) that makes records.

use super::record::{self, Stream, Synth};
use crate::daq::{MAX_ADC_RATE_HZ, MAX_DAC_RATE_HZ, MAX_SAMPLES_PER_CHANNEL};
use std::collections::BTreeMap;
use std::time::Duration;
use tokio::time::Instant;
use vinescan_dt9836::command::{Command, Reply, Rmw, Subsystem};
use vinescan_dt9836::eeprom::{self, EEPROM_DEVICE, EEPROM_LEN};
use vinescan_dt9836::registers::{self as reg, CLOCK_HZ};
use vinescan_protocol::waveform::Waveform;

/// I/O operation control (0x006) bits.
pub mod io {
    /// Single input sample (strobe).
    pub const SINGLE_SAMPLE: u16 = 0x8000;
    /// Output active (read-only).
    pub const OUTPUT_ACTIVE: u16 = 0x0400;
    /// Input active (read-only).
    pub const INPUT_ACTIVE: u16 = 0x0200;
    /// Output arm.
    pub const OUTPUT_ARM: u16 = 0x0100;
    /// Output soft trigger (strobe).
    pub const OUTPUT_TRIGGER: u16 = 0x0080;
    /// Output first-register load (strobe).
    pub const OUTPUT_FIRST_LOAD: u16 = 0x0040;
    /// Input scan arm.
    pub const INPUT_ARM: u16 = 0x0020;
    /// Input scan stop (strobe).
    pub const INPUT_STOP: u16 = 0x0010;
    /// Input soft trigger (strobe).
    pub const INPUT_TRIGGER: u16 = 0x0008;
    /// Counter/timer reset (strobe).
    pub const COUNTER_RESET: u16 = 0x0001;
    /// Bits that act when written and read back as 0.
    pub const STROBES: u16 = SINGLE_SAMPLE
        | OUTPUT_TRIGGER
        | OUTPUT_FIRST_LOAD
        | INPUT_STOP
        | INPUT_TRIGGER
        | COUNTER_RESET;
}

/// Input control 0 (0x000): input active, read-only.
const INPUT_CONTROL_ACTIVE: u16 = 0x2000;
/// Output control (0x005): output active, read-only.
const OUTPUT_CONTROL_ACTIVE: u16 = 0x0400;
/// Output control: waveform generator mode (the D/A samples are kept for the next
/// trigger).
const OUTPUT_WAVEFORM_MODE: u16 = 0x0020;
/// Output control: D/A channel 0 and 1 select (the board has two DACs).
const OUTPUT_DAC_SELECT: u16 = 0x0003;
/// Register pairs (low, high).
const SAMPLES_PER_TRIGGER_HIGH: u16 = 0x002;
const INPUT_CLOCK_PERIOD_HIGH: u16 = 0x00A;
const OUTPUT_CLOCK_PERIOD_HIGH: u16 = 0x00C;
/// Answer of an I2C read of a device that is not there (the bus pulls SDA high).
const I2C_ABSENT: u8 = 0xFF;

/// What an acquisition fault armed for the next record does.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct RecordFaults {
    /// End the stream after half the scans.
    pub(crate) short: bool,
    /// Overflow the FIFO at once.
    pub(crate) overflow: bool,
}

/// The board's firmware-side state.
#[derive(Debug)]
pub(crate) struct Board {
    version_id: u16,
    fifo_samples: usize,
    regs: BTreeMap<u16, u16>,
    fx2: [u8; 256],
    eeprom: [u8; EEPROM_LEN],
    pots: BTreeMap<(u8, u8, u8), u8>,
    singles: BTreeMap<(u8, u8), u16>,
    dac: Vec<u8>,
    output_armed: bool,
    input_armed: bool,
    input_pending: bool,
    transmitted: Option<Waveform>,
    output_done_at: Option<Instant>,
    stream: Option<Stream>,
    /// Faults for the next record.
    pub(crate) record_faults: RecordFaults,
    /// Records synthesized so far.
    pub(crate) served: u64,
}

impl Board {
    /// A board whose firmware has just started.
    pub(crate) fn new(version_id: u16, fifo_samples: usize, serial: [u8; 4]) -> Self {
        let mut e = [0u8; EEPROM_LEN];
        e[0] = eeprom::C0_MARKER;
        e[1..3].copy_from_slice(&eeprom::VENDOR_ID.to_le_bytes());
        e[3..5].copy_from_slice(&eeprom::PRODUCT_ID_BOOT.to_le_bytes());
        e[5..7].copy_from_slice(&1u16.to_le_bytes());
        e[7] = 0x04;
        e[8..12].copy_from_slice(&serial);
        Self {
            version_id,
            fifo_samples,
            regs: BTreeMap::new(),
            fx2: [0; 256],
            eeprom: e,
            pots: BTreeMap::new(),
            singles: BTreeMap::new(),
            dac: Vec::new(),
            output_armed: false,
            input_armed: false,
            input_pending: false,
            transmitted: None,
            output_done_at: None,
            stream: None,
            record_faults: RecordFaults::default(),
            served: 0,
        }
    }

    /// The A/D channels the board has, as a mask.
    fn board_mask(&self) -> u16 {
        match reg::analog_inputs(self.version_id) {
            Some(6) => 0x003F,
            _ => 0x0FFF,
        }
    }

    /// How many A/D channels a read-every-channel command answers.
    pub(crate) fn analog_channels(&self) -> u8 {
        self.board_mask().count_ones() as u8
    }

    /// The EEPROM bytes.
    pub(crate) fn eeprom(&self) -> [u8; EEPROM_LEN] {
        self.eeprom
    }

    /// Drops the record in progress and the output state (a re-enumeration).
    pub(crate) fn discard_records(&mut self) {
        self.stream = None;
        self.transmitted = None;
        self.input_pending = false;
        self.input_armed = false;
        self.output_armed = false;
        self.output_done_at = None;
    }

    fn stored(&self, address: u16) -> u16 {
        self.regs.get(&address).copied().unwrap_or(0)
    }

    fn pair(&self, low: u16, high: u16) -> u32 {
        u32::from(self.stored(low)) | (u32::from(self.stored(high)) << 16)
    }

    fn set_status(&mut self, bits: u16) {
        let s = self.stored(reg::INTERRUPT_STATUS) | bits;
        self.regs.insert(reg::INTERRUPT_STATUS, s);
    }

    /// Brings the time-dependent state up to `now`: output done, FIFO overflow.
    pub(crate) fn refresh(&mut self, now: Instant) {
        if let Some(at) = self.output_done_at {
            if now >= at {
                self.output_done_at = None;
                self.set_status(reg::STATUS_OUTPUT_DONE);
            }
        }
        if self.stream.as_mut().is_some_and(|s| s.overflows(now)) {
            self.set_status(reg::STATUS_INPUT_FIFO_OVERFLOW);
        }
    }

    /// A register as the host reads it at `now` (read-only bits filled in).
    pub(crate) fn read_register(&mut self, address: u16, now: Instant) -> u16 {
        self.refresh(now);
        // Active: triggered and converting (or waiting for the output trigger).
        let input_active =
            self.stream.as_ref().is_some_and(|s| s.converting(now)) || self.input_pending;
        let output_active = self.output_done_at.is_some();
        let bit = |on: bool, b: u16| if on { b } else { 0 };
        let v = self.stored(address);
        match address {
            reg::VERSION_ID => self.version_id,
            reg::INPUT_CONTROL_0 => {
                v & !INPUT_CONTROL_ACTIVE | bit(input_active, INPUT_CONTROL_ACTIVE)
            }
            reg::OUTPUT_CONTROL => {
                v & !OUTPUT_CONTROL_ACTIVE | bit(output_active, OUTPUT_CONTROL_ACTIVE)
            }
            reg::IO_OPERATION_CONTROL => {
                v & !(io::INPUT_ACTIVE | io::OUTPUT_ACTIVE)
                    | bit(input_active, io::INPUT_ACTIVE)
                    | bit(output_active, io::OUTPUT_ACTIVE)
            }
            _ => v,
        }
    }

    /// A register write by the host at `now`, with its effects.
    pub(crate) fn write_register(
        &mut self,
        address: u16,
        value: u16,
        now: Instant,
        synth: &mut Synth,
    ) {
        self.refresh(now);
        match address {
            reg::VERSION_ID => {}
            // Assumption: write 1 to clear (the init sequence writes 0xFFFF then 0).
            reg::INTERRUPT_STATUS => {
                let s = self.stored(address) & !value;
                self.regs.insert(address, s);
            }
            reg::INPUT_CONTROL_0 => {
                self.regs.insert(address, value & !INPUT_CONTROL_ACTIVE);
            }
            reg::OUTPUT_CONTROL => {
                self.regs.insert(address, value & !OUTPUT_CONTROL_ACTIVE);
            }
            reg::IO_OPERATION_CONTROL => {
                let kept = value & !(io::STROBES | io::INPUT_ACTIVE | io::OUTPUT_ACTIVE);
                self.regs.insert(address, kept);
                self.operate(value, now, synth);
            }
            _ => {
                self.regs.insert(address, value);
            }
        }
    }

    /// The actions of an I/O operation control write, in the order stop, arm, trigger.
    fn operate(&mut self, v: u16, now: Instant, synth: &mut Synth) {
        if v & io::INPUT_STOP != 0 {
            self.stream = None;
            self.input_armed = false;
            self.input_pending = false;
        }
        if v & io::OUTPUT_ARM != 0 && !self.output_armed {
            self.output_armed = true;
            self.output_done_at = None;
        }
        if v & io::INPUT_ARM != 0 {
            // A new arm discards whatever remains of the previous record.
            self.stream = None;
            self.transmitted = None;
            self.input_armed = true;
            self.input_pending = false;
        }
        if v & io::OUTPUT_TRIGGER != 0 && self.output_armed {
            self.trigger_output(now, synth.clock().time_scale());
        }
        if v & io::INPUT_TRIGGER != 0 && self.input_armed {
            self.input_armed = false;
            self.input_pending = true;
        }
        // The record starts once both sides are triggered (or the output is not armed).
        if self.input_pending && !self.output_armed {
            self.input_pending = false;
            self.start_record(now, synth);
        }
    }

    /// Output soft trigger: the D/A samples loaded become the transmitted waveform.
    fn trigger_output(&mut self, now: Instant, scale: f64) {
        self.output_armed = false;
        let ctrl = self.stored(reg::OUTPUT_CONTROL);
        let channels = (ctrl & OUTPUT_DAC_SELECT).count_ones() as usize;
        let period = self.pair(reg::OUTPUT_CLOCK_PERIOD_LOW, OUTPUT_CLOCK_PERIOD_HIGH);
        self.transmitted = None;
        if channels == 0 || period == 0 {
            if period == 0 && channels > 0 {
                self.set_status(reg::STATUS_DAC_OVER_SAMPLE);
            }
            self.output_done_at = Some(now);
            return;
        }
        let rate = f64::from(CLOCK_HZ) / f64::from(period);
        if rate > MAX_DAC_RATE_HZ {
            self.set_status(reg::STATUS_DAC_OVER_SAMPLE);
        }
        // Underflow rule (assumption): no sample loaded, or a last frame short of a
        // sample for one of the selected channels.
        let frame = 2 * channels;
        if self.dac.is_empty() || self.dac.len() % frame != 0 {
            self.set_status(reg::STATUS_OUTPUT_FIFO_UNDERFLOW);
        }
        let whole = self.dac.len() / frame * frame;
        let w = record::waveform_from_dac(&self.dac[..whole], channels, rate);
        if ctrl & OUTPUT_WAVEFORM_MODE == 0 {
            self.dac.clear();
        }
        let real = Duration::try_from_secs_f64(w.duration_s() * scale).unwrap_or(Duration::ZERO);
        self.output_done_at = Some(now + real);
        if w.samples_per_channel > 0 {
            self.transmitted = Some(w);
        }
    }

    /// Input trigger met: synthesize the record and start its stream.
    fn start_record(&mut self, now: Instant, synth: &mut Synth) {
        self.stream = None;
        let transmitted = self.transmitted.take();
        let mask = self.stored(reg::INPUT_CHANNEL_MASK_LOW) & self.board_mask();
        let period = self.pair(reg::INPUT_CLOCK_PERIOD_LOW, INPUT_CLOCK_PERIOD_HIGH);
        let samples = (self.pair(reg::SAMPLES_PER_TRIGGER_LOW, SAMPLES_PER_TRIGGER_HIGH) as usize)
            .min(MAX_SAMPLES_PER_CHANNEL);
        if period == 0 {
            self.set_status(reg::STATUS_ADC_OVER_SAMPLE);
            return;
        }
        if mask == 0 || samples == 0 {
            return;
        }
        let rate = f64::from(CLOCK_HZ) / f64::from(period);
        if rate > MAX_ADC_RATE_HZ {
            self.set_status(reg::STATUS_ADC_OVER_SAMPLE);
        }
        // An armed fault waits for a record that is made.
        let faults = std::mem::take(&mut self.record_faults);
        let top = 16 - mask.leading_zeros() as usize;
        let w = transmitted.unwrap_or_else(|| record::silence(rate));
        let counts = synth.record(rate, samples, top, &w);
        let bytes = record::interleave(&counts, samples, mask);
        let scan_bytes = 2 * mask.count_ones() as usize;
        let limit = if faults.overflow {
            self.set_status(reg::STATUS_INPUT_FIFO_OVERFLOW);
            0
        } else if faults.short {
            samples / 2 * scan_bytes
        } else {
            bytes.len()
        };
        let scale = synth.clock().time_scale();
        self.served += 1;
        self.stream = Some(Stream::new(
            bytes,
            limit,
            now,
            scale / rate,
            scan_bytes,
            self.fifo_samples,
        ));
    }

    /// D/A stream bytes (endpoint 0x06), appended to the samples loaded.
    pub(crate) fn load_dac(&mut self, bytes: &[u8]) {
        self.dac.extend_from_slice(bytes);
    }

    /// The A/D stream, if a record is under way.
    pub(crate) fn stream_mut(&mut self) -> Option<&mut Stream> {
        self.stream.as_mut()
    }

    /// Carries out one command at `now`; its answer, if it has one.
    pub(crate) fn execute(&mut self, cmd: &Command, now: Instant, synth: &mut Synth) -> Reply {
        match cmd {
            Command::ReadFx2 { address } => Reply::Byte(self.fx2[usize::from(*address)]),
            Command::WriteFx2 { address, value } => {
                self.fx2[usize::from(*address)] = *value;
                Reply::None
            }
            Command::ReadFx2Multi { addresses } => Reply::Bytes(
                addresses
                    .iter()
                    .map(|a| self.fx2[usize::from(*a)])
                    .collect(),
            ),
            Command::WriteFx2Multi { writes } => {
                for (a, v) in writes {
                    self.fx2[usize::from(*a)] = *v;
                }
                Reply::None
            }
            Command::ModifyFx2(r) => {
                self.modify_fx2(r);
                Reply::None
            }
            Command::ModifyFx2Multi(v) => {
                v.iter().for_each(|r| self.modify_fx2(r));
                Reply::None
            }
            Command::ReadI2c { device, register } => Reply::Byte(self.read_i2c(*device, *register)),
            Command::WriteI2c {
                device,
                register,
                value,
            } => {
                self.write_i2c(*device, *register, *value);
                Reply::None
            }
            Command::ReadI2cMulti { reads } => {
                Reply::Bytes(reads.iter().map(|(d, r)| self.read_i2c(*d, *r)).collect())
            }
            Command::WriteI2cMulti { writes } => {
                for (d, r, v) in writes {
                    self.write_i2c(*d, *r, *v);
                }
                Reply::None
            }
            Command::ReadRegister { address } => Reply::Word(self.read_register(*address, now)),
            Command::WriteRegister { address, value } => {
                self.write_register(*address, *value, now, synth);
                Reply::None
            }
            Command::ReadRegisters { addresses } => Reply::Words(
                addresses
                    .iter()
                    .map(|a| self.read_register(*a, now))
                    .collect(),
            ),
            Command::WriteRegisters { writes } => {
                for (a, v) in writes {
                    self.write_register(*a, *v, now, synth);
                }
                Reply::None
            }
            Command::ModifyRegister(r) => {
                self.modify_register(r, now, synth);
                Reply::None
            }
            Command::ModifyRegisters(v) => {
                for r in v {
                    self.modify_register(r, now, synth);
                }
                Reply::None
            }
            Command::Start { subsystem, .. } => {
                self.start_stop(*subsystem, false);
                Reply::None
            }
            Command::Stop { subsystem, .. } => {
                self.start_stop(*subsystem, true);
                Reply::None
            }
            // Assumption: single values read 0 (no converter runs outside a record).
            Command::ReadSingle { .. } => Reply::Word(0),
            Command::WriteSingle {
                subsystem,
                channel,
                value,
            } => {
                self.singles.insert((*subsystem as u8, *channel), *value);
                Reply::None
            }
            Command::ReadAllChannels { channels } => Reply::Words(vec![0; usize::from(*channels)]),
            Command::SetDacFifoSize(_) | Command::SetAdcFifoSize(_) => Reply::None,
            Command::WritePot {
                chip,
                pot,
                register,
                value,
            } => {
                self.pots.insert((*chip, *pot, *register), *value);
                Reply::None
            }
            Command::ReadPot {
                chip,
                pot,
                register,
            } => Reply::Byte(
                self.pots
                    .get(&(*chip, *pot, *register))
                    .copied()
                    .unwrap_or(0),
            ),
            // `Command` is non-exhaustive: a command added later has no effect here.
            _ => Reply::None,
        }
    }

    /// Start or stop (30/31): either discards what remains of the subsystem's last
    /// record (A/D: the stream; D/A: the waveform played); a stop also disarms (and for
    /// the D/A, empties the samples loaded). The flags are ignored.
    fn start_stop(&mut self, s: Subsystem, stop: bool) {
        match s {
            Subsystem::Ad => {
                self.stream = None;
                if stop {
                    self.input_armed = false;
                    self.input_pending = false;
                }
            }
            Subsystem::Da => {
                self.transmitted = None;
                self.output_done_at = None;
                if stop {
                    self.dac.clear();
                    self.output_armed = false;
                }
            }
            _ => {}
        }
    }

    fn modify_fx2(&mut self, r: &Rmw<u8>) {
        let slot = &mut self.fx2[usize::from(r.address)];
        *slot = (*slot & r.and_mask) | r.or_value;
    }

    fn modify_register(&mut self, r: &Rmw<u16>, now: Instant, synth: &mut Synth) {
        let old = self.read_register(r.address, now);
        self.write_register(r.address, (old & r.and_mask) | r.or_value, now, synth);
    }

    fn read_i2c(&self, device: u8, register: u8) -> u8 {
        if device == EEPROM_DEVICE {
            self.eeprom
                .get(usize::from(register))
                .copied()
                .unwrap_or(I2C_ABSENT)
        } else {
            I2C_ABSENT
        }
    }

    fn write_i2c(&mut self, device: u8, register: u8, value: u8) {
        if device == EEPROM_DEVICE {
            if let Some(slot) = self.eeprom.get_mut(usize::from(register)) {
                *slot = value;
            }
        }
    }
}
