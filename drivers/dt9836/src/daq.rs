//! [`Dt9836Daq`]: the [`Daq`] trait on a DT9836 behind a [`UsbBus`].
//!
//! - `open` finds the board (by its EEPROM serial number when the config names one),
//!   downloads the loader and firmware to a board still showing the pre-firmware
//!   product id and waits for it to come back, initialises it as the published driver
//!   does, and checks that it is a 12-channel board.
//! - `configure` checks the setup against the board's capabilities (rates must be
//!   36 MHz over an integer) and programs channel mask, clock periods and samples per
//!   trigger; `load_waveform` turns the waveform into DAC counts.
//! - `acquire` sends the DAC samples, arms both subsystems, starts them with one soft
//!   trigger (stamped on the rig clock), reads the whole A/D record and checks the
//!   interrupt status: an overflow or underflow fails the recording.
//!
//! The steps the public description leaves open are in [`crate::assumptions`].

use crate::assumptions;
use crate::board::Board;
use crate::command::{Command, Subsystem};
use crate::config::{format_serial, Dt9836Config};
use crate::eeprom::{self, PRODUCT_ID_BOOT, PRODUCT_ID_RUNNING, VENDOR_ID};
use crate::error::Dt9836Error;
use crate::registers as reg;
use crate::stream::Deinterleaver;
use crate::transport::{TransportError, UsbBus, UsbId};
use async_trait::async_trait;
use std::sync::Arc;
use std::time::Duration;
use vinescan_drivers::{AcquisitionSetup, Clock, Daq, DaqCapabilities, DeviceError, DeviceInfo};
use vinescan_protocol::capture::AcousticFrame;
use vinescan_protocol::waveform::Waveform;

/// The board clock, Hz.
pub const BOARD_CLOCK_HZ: f64 = reg::CLOCK_HZ as f64;
/// Highest ADC rate per channel, Hz.
pub const MAX_ADC_RATE_HZ: f64 = 225_000.0;
/// Highest DAC rate, Hz.
pub const MAX_DAC_RATE_HZ: f64 = 500_000.0;
/// DAC channels.
pub const DAC_CHANNELS: usize = 2;
/// The input and output range, ±V (see [`crate::assumptions`]).
pub const RANGE_V: f64 = 10.0;
/// Largest record asked for, samples per channel: the samples-per-trigger register
/// pair holds 32 bits, and a record is kept in memory whole.
pub const MAX_SAMPLES_PER_CHANNEL: usize = 1 << 20;

const DEVICE: &str = "daq (dt9836)";

/// What a 12-channel DT9836 can do.
pub fn capabilities() -> DaqCapabilities {
    DaqCapabilities {
        base_clock_hz: Some(BOARD_CLOCK_HZ),
        max_adc_rate_hz: MAX_ADC_RATE_HZ,
        max_dac_rate_hz: MAX_DAC_RATE_HZ,
        adc_channels: crate::stream::MAX_CHANNELS,
        dac_channels: DAC_CHANNELS,
        adc_ranges_v: vec![RANGE_V],
        dac_ranges_v: vec![RANGE_V],
        max_samples_per_channel: MAX_SAMPLES_PER_CHANNEL,
    }
}

/// What `open` learnt about the board.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BoardIdentity {
    /// Where it is on the bus.
    pub usb: UsbId,
    /// The version id register (0x020).
    pub version_id: u16,
    /// A/D channels the version id names.
    pub analog_inputs: usize,
    /// The EEPROM serial number, as 8 hex digits.
    pub serial: String,
    /// Whether `open` downloaded the firmware (the board showed 0x9836).
    pub firmware_loaded_now: bool,
}

/// A DT9836 behind a USB transport.
pub struct Dt9836Daq {
    config: Dt9836Config,
    bus: Arc<dyn UsbBus>,
    clock: Arc<dyn Clock>,
    board: Option<Board>,
    identity: Option<BoardIdentity>,
    setup: Option<AcquisitionSetup>,
    dac_bytes: Option<Vec<u8>>,
    /// Whether the subsystems may be running: false only after a stop that succeeded,
    /// so that a record after a clean one does not stop the board a second time.
    maybe_running: bool,
}

impl std::fmt::Debug for Dt9836Daq {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dt9836Daq")
            .field("identity", &self.identity)
            .field("setup", &self.setup)
            .finish_non_exhaustive()
    }
}

impl Dt9836Daq {
    /// A driver for the board `config` describes, on `bus`, stamping recordings with
    /// `clock`. Nothing is opened yet.
    pub fn new(config: Dt9836Config, bus: Arc<dyn UsbBus>, clock: Arc<dyn Clock>) -> Self {
        Self {
            config,
            bus,
            clock,
            board: None,
            identity: None,
            setup: None,
            dac_bytes: None,
            maybe_running: true,
        }
    }

    /// The board found by the last `open`.
    pub fn identity(&self) -> Option<&BoardIdentity> {
        self.identity.as_ref()
    }

    fn forget(&mut self) {
        self.setup = None;
        self.dac_bytes = None;
    }

    fn board(&mut self) -> Result<&mut Board, Dt9836Error> {
        self.board.as_mut().ok_or(Dt9836Error::NotConfigured(
            "the board is not open (call open first)",
        ))
    }

    async fn open_board(&mut self) -> Result<(), Dt9836Error> {
        self.board = None;
        self.maybe_running = true;
        self.identity = None;
        let mut firmware_loaded_now = false;
        let mut found = self.find().await?;
        let running: Vec<&UsbId> = found
            .iter()
            .filter(|d| d.product_id == PRODUCT_ID_RUNNING)
            .collect();
        if running.is_empty() {
            let Some(boot) = found.iter().find(|d| d.product_id == PRODUCT_ID_BOOT) else {
                return Err(not_found(&found));
            };
            let boot = boot.clone();
            self.download_firmware(&boot).await?;
            firmware_loaded_now = true;
            found = self.find().await?;
        }
        let candidates: Vec<UsbId> = found
            .into_iter()
            .filter(|d| d.product_id == PRODUCT_ID_RUNNING)
            .collect();
        let timeout = self.config.command_timeout();
        let wanted = self.config.serial_bytes();
        let mut seen = Vec::new();
        for id in &candidates {
            let mut board = Board::new(self.bus.open(id).await?, timeout);
            let serial = read_serial(&mut board).await?;
            if wanted.is_none_or(|w| w == serial) {
                if wanted.is_none() && candidates.len() > 1 {
                    return Err(Dt9836Error::Ambiguous(format!(
                        "{} DT9836 boards are attached; set devices.daq.serial to one of \
                         their serial numbers (`vinescan daq info` lists them)",
                        candidates.len()
                    )));
                }
                return self.initialise(board, serial, firmware_loaded_now).await;
            }
            seen.push(format_serial(serial));
        }
        Err(Dt9836Error::NotFound(format!(
            "no DT9836 with serial number {} (devices.daq.serial); boards found: {}",
            self.config.serial.as_deref().unwrap_or(""),
            if seen.is_empty() {
                "none".into()
            } else {
                seen.join(", ")
            }
        )))
    }

    async fn find(&self) -> Result<Vec<UsbId>, Dt9836Error> {
        match self.bus.find(VENDOR_ID).await {
            Ok(found) => Ok(found),
            // The board cannot be there if the bus cannot be listed: say both.
            Err(e @ TransportError::Other { .. }) => Err(Dt9836Error::NotFound(format!(
                "{} ({e})",
                not_found_text(&[])
            ))),
            Err(e) => Err(e.into()),
        }
    }

    async fn download_firmware(&mut self, boot: &UsbId) -> Result<(), Dt9836Error> {
        let (Some(loader), Some(firmware)) = (&self.config.loader, &self.config.firmware) else {
            return Err(Dt9836Error::Invalid(format!(
                "the DT9836 at {boot} has no firmware yet (product id 0x9836): set \
                 devices.daq.loader and devices.daq.firmware to the vendor's Intel HEX \
                 files (vinescan does not ship them)"
            )));
        };
        let images = crate::firmware::Images::load(loader, firmware)?;
        crate::firmware::load_board(
            self.bus.as_ref(),
            boot,
            &images,
            self.config.reenumerate_timeout(),
        )
        .await?;
        Ok(())
    }

    async fn initialise(
        &mut self,
        mut board: Board,
        serial: [u8; 4],
        firmware_loaded_now: bool,
    ) -> Result<(), Dt9836Error> {
        for c in reg::init_commands() {
            board.run(&c).await?;
        }
        let version_id = board.read(reg::VERSION_ID).await?;
        let Some(analog_inputs) = reg::analog_inputs(version_id) else {
            return Err(Dt9836Error::WrongBoard(format!(
                "version id 0x{version_id:04X} is not a DT9836 model vinescan knows \
                 (0x4 = 12 A/D channels, 0x6 = 6)"
            )));
        };
        if analog_inputs < crate::stream::MAX_CHANNELS {
            return Err(Dt9836Error::WrongBoard(format!(
                "this DT9836 has {analog_inputs} A/D channels (version id \
                 0x{version_id:04X}); the 12-ring microphone array needs the 12-channel \
                 board"
            )));
        }
        self.identity = Some(BoardIdentity {
            usb: board.id().clone(),
            version_id,
            analog_inputs,
            serial: format_serial(serial),
            firmware_loaded_now,
        });
        self.board = Some(board);
        Ok(())
    }

    async fn stop_all(&mut self) -> Result<(), Dt9836Error> {
        self.maybe_running = true;
        let board = self.board()?;
        board
            .write(reg::IO_OPERATION_CONTROL, reg::IO_INPUT_SCAN_STOP)
            .await?;
        for subsystem in [Subsystem::Ad, Subsystem::Da] {
            board
                .run(&Command::Stop {
                    subsystem,
                    flags: assumptions::START_STOP_FLAGS,
                })
                .await?;
        }
        board.write(reg::IO_OPERATION_CONTROL, 0).await?;
        self.maybe_running = false;
        Ok(())
    }

    async fn program(&mut self, setup: &AcquisitionSetup) -> Result<(), Dt9836Error> {
        let adc_period = reg::clock_period(whole_hz(setup.adc_sample_rate_hz)?)?;
        let dac_period = reg::clock_period(whole_hz(setup.dac_sample_rate_hz)?)?;
        let mask = reg::channel_mask(setup.adc_channels)?;
        let samples = u32::try_from(setup.samples_per_channel)
            .map_err(|_| Dt9836Error::Invalid("too many samples per channel".into()))?;
        let (spt_lo, spt_hi) = reg::split_u32(samples);
        let (in_lo, in_hi) = reg::split_u32(adc_period);
        let (out_lo, out_hi) = reg::split_u32(dac_period);
        let dacs = (0..setup.dac_channels as u16).fold(0, |m, d| m | reg::output_select(d));
        self.stop_all().await?;
        self.board()?
            .write_all(&[
                (reg::INPUT_CONTROL_0, assumptions::INPUT_CONTROL_0),
                (
                    reg::MISC_CONTROLS,
                    reg::MISC_ADC_TWOS_COMPLEMENT | reg::MISC_DAC_TWOS_COMPLEMENT,
                ),
                (reg::INPUT_CHANNEL_MASK_LOW, mask),
                (reg::INPUT_CHANNEL_MASK_HIGH, 0),
                (reg::INPUT_CLOCK_PERIOD_LOW, in_lo),
                (reg::INPUT_CLOCK_PERIOD_HIGH, in_hi),
                (reg::SAMPLES_PER_TRIGGER_LOW, spt_lo),
                (reg::SAMPLES_PER_TRIGGER_HIGH, spt_hi),
                (reg::OUTPUT_CLOCK_PERIOD_LOW, out_lo),
                (reg::OUTPUT_CLOCK_PERIOD_HIGH, out_hi),
                (
                    reg::OUTPUT_CONTROL,
                    reg::OUTPUT_DACS_NOT_CLEAR | reg::OUTPUT_RESET_ALL_NOT | dacs,
                ),
                (reg::INTERRUPT_MASK, 0),
            ])
            .await
    }

    async fn record(
        &mut self,
        setup: &AcquisitionSetup,
        dac: &[u8],
    ) -> Result<AcousticFrame, Dt9836Error> {
        // Whatever a cancelled or failed acquisition left running is stopped and
        // discarded; after a clean one the board is stopped already.
        if self.maybe_running {
            self.stop_all().await?;
        }
        self.maybe_running = true;
        let margin = self.config.stream_margin();
        let board = self.board()?;
        board
            .write_all(&[(reg::INTERRUPT_STATUS, 0xFFFF), (reg::INTERRUPT_STATUS, 0)])
            .await?;
        let flags = assumptions::START_STOP_FLAGS;
        board
            .run(&Command::Start {
                subsystem: Subsystem::Da,
                flags,
            })
            .await?;
        board.send_da(dac).await?;
        board
            .run(&Command::Start {
                subsystem: Subsystem::Ad,
                flags,
            })
            .await?;
        let armed = reg::IO_OUTPUT_ARM | reg::IO_INPUT_SCAN_ARM;
        board.write(reg::IO_OPERATION_CONTROL, armed).await?;
        let acquired_at = self.clock.now();
        let board = self.board()?;
        board
            .write(
                reg::IO_OPERATION_CONTROL,
                armed | reg::IO_OUTPUT_SOFT_TRIGGER | reg::IO_INPUT_SOFT_TRIGGER,
            )
            .await?;
        let record_s = setup.samples_per_channel as f64 / setup.adc_sample_rate_hz;
        let deadline = tokio::time::Instant::now()
            + Duration::try_from_secs_f64(record_s).unwrap_or(Duration::ZERO)
            + margin;
        let mut decoder = Deinterleaver::new(setup.adc_channels)?;
        decoder.reserve(setup.samples_per_channel);
        let len = setup.adc_channels * setup.samples_per_channel * 2;
        let streamed = board.read_ad(len, deadline, |b| decoder.push(b)).await;
        let status = board.read(reg::INTERRUPT_STATUS).await;
        // A stream that stopped early because the FIFO overflowed says so.
        if let (Err(Dt9836Error::StreamTimeout { .. }), Ok(st)) = (&streamed, &status) {
            reg::check_interrupt_status(*st)?;
        }
        streamed?;
        reg::check_interrupt_status(status?)?;
        self.stop_all().await?;
        let samples: Vec<i16> = decoder.finish()?.concat();
        Ok(AcousticFrame {
            acquired_at,
            sample_rate_hz: setup.adc_sample_rate_hz,
            channel_count: setup.adc_channels,
            samples_per_channel: setup.samples_per_channel,
            volts_per_count: setup.adc_range_v / 32768.0,
            samples,
        })
    }
}

fn whole_hz(rate: f64) -> Result<u32, Dt9836Error> {
    if rate.is_finite() && rate >= 1.0 && rate <= f64::from(u32::MAX) && rate.fract() == 0.0 {
        Ok(rate as u32)
    } else {
        Err(Dt9836Error::Invalid(format!(
            "rate {rate} Hz is not a whole number of hertz the 36 MHz clock can make"
        )))
    }
}

async fn read_serial(board: &mut Board) -> Result<[u8; 4], Dt9836Error> {
    let cmd = eeprom::serial_command();
    match board.run(&cmd).await? {
        crate::command::Reply::Bytes(b) => eeprom::parse_serial(&b),
        other => Err(Dt9836Error::Garbage {
            command: "read EEPROM serial",
            reason: format!("answer {other:?}"),
        }),
    }
}

fn not_found(found: &[UsbId]) -> Dt9836Error {
    Dt9836Error::NotFound(not_found_text(found))
}

fn not_found_text(found: &[UsbId]) -> String {
    let others = if found.is_empty() {
        String::new()
    } else {
        format!(
            " (Data Translation devices seen: {})",
            found
                .iter()
                .map(ToString::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    format!(
        "no DT9836 found on USB (looked for {VENDOR_ID:04x}:{PRODUCT_ID_BOOT:04x} before \
         firmware and {VENDOR_ID:04x}:{PRODUCT_ID_RUNNING:04x} after){others}. Is it \
         plugged in and powered? `lsusb -d {VENDOR_ID:04x}:` lists it; if it is listed \
         there, this user may lack permission: install configs/99-vinescan.rules \
         (see its first lines)"
    )
}

/// DAC counts of a waveform, interleaved sample by sample across channels, in the
/// stream format [`crate::assumptions`] gives.
pub fn dac_stream(waveform: &Waveform, range_v: f64) -> Result<Vec<u8>, Dt9836Error> {
    let n = waveform.samples_per_channel;
    let ch = waveform.channel_count;
    if ch == 0 || waveform.samples.len() != ch * n {
        return Err(Dt9836Error::Invalid(format!(
            "waveform has {} samples, expected {ch} channels × {n}",
            waveform.samples.len()
        )));
    }
    // The board's count is range / 32768 V; a waveform made for another scale is
    // rescaled (and clipped at full scale).
    let board_volts_per_count = range_v / 32768.0;
    let same_scale =
        (waveform.volts_per_count - board_volts_per_count).abs() <= 1e-12 * board_volts_per_count;
    let scale = waveform.volts_per_count / board_volts_per_count;
    if !scale.is_finite() || scale <= 0.0 {
        return Err(Dt9836Error::Invalid(format!(
            "waveform of {} V per count",
            waveform.volts_per_count
        )));
    }
    let mut out = Vec::with_capacity(2 * ch * n);
    for i in 0..n {
        for c in 0..ch {
            let v = waveform.samples[c * n + i];
            let counts = if same_scale {
                v
            } else {
                (f64::from(v) * scale)
                    .round()
                    .clamp(f64::from(i16::MIN), f64::from(i16::MAX)) as i16
            };
            out.extend(assumptions::sample_bytes(
                counts,
                assumptions::DAC_SAMPLE_BYTE_ORDER,
                assumptions::DAC_SAMPLE_CODING,
            ));
        }
    }
    Ok(out)
}

fn wrap(action: &'static str) -> impl Fn(Dt9836Error) -> DeviceError {
    move |e| DeviceError::from_driver(DEVICE, action, e)
}

#[async_trait]
impl Daq for Dt9836Daq {
    fn info(&self) -> DeviceInfo {
        DeviceInfo {
            role: "daq".into(),
            kind: "dt9836".into(),
            model: match &self.identity {
                Some(i) => format!("Data Translation DT9836 ({} A/D channels)", i.analog_inputs),
                None => "Data Translation DT9836".into(),
            },
            serial: self.identity.as_ref().map(|i| i.serial.clone()),
            firmware: self
                .identity
                .as_ref()
                .map(|i| format!("version id 0x{:04X}", i.version_id)),
        }
    }

    fn capabilities(&self) -> DaqCapabilities {
        capabilities()
    }

    async fn open(&mut self) -> Result<(), DeviceError> {
        self.forget();
        self.open_board().await.map_err(wrap("opening"))
    }

    async fn reset(&mut self) -> Result<(), DeviceError> {
        self.forget();
        let r = async {
            self.stop_all().await?;
            let board = self.board()?;
            for c in reg::init_commands() {
                board.run(&c).await?;
            }
            Ok(())
        };
        r.await.map_err(wrap("resetting"))
    }

    async fn close(&mut self) -> Result<(), DeviceError> {
        self.forget();
        if self.board.is_some() {
            // Best effort: a board that is gone needs no stopping.
            let _ = self.stop_all().await;
        }
        self.board = None;
        Ok(())
    }

    async fn configure(&mut self, setup: &AcquisitionSetup) -> Result<(), DeviceError> {
        let w = wrap("configuring acquisition");
        self.forget();
        self.capabilities()
            .check(setup)
            .map_err(|(_, reason)| w(Dt9836Error::Invalid(reason)))?;
        self.program(setup).await.map_err(&w)?;
        self.setup = Some(setup.clone());
        Ok(())
    }

    async fn load_waveform(&mut self, waveform: &Waveform) -> Result<(), DeviceError> {
        let w = wrap("loading the waveform");
        self.dac_bytes = None;
        let Some(setup) = self.setup.as_ref() else {
            return Err(w(Dt9836Error::NotConfigured(
                "the DAQ is not configured (configure before loading a waveform)",
            )));
        };
        setup
            .check_waveform(waveform)
            .map_err(|reason| w(Dt9836Error::Invalid(reason)))?;
        self.dac_bytes = Some(dac_stream(waveform, setup.dac_range_v).map_err(&w)?);
        Ok(())
    }

    async fn acquire(&mut self) -> Result<AcousticFrame, DeviceError> {
        let w = wrap("acquiring recording");
        let (Some(setup), Some(dac)) = (self.setup.clone(), self.dac_bytes.clone()) else {
            return Err(w(Dt9836Error::NotConfigured(
                "the DAQ has no setup or waveform (configure and load a waveform first)",
            )));
        };
        self.record(&setup, &dac).await.map_err(w)
    }
}
