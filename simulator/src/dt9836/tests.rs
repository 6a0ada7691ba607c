//! The emulator driven only through the `UsbBus`/`UsbDevice` traits and the driver
//! crate's codec, as the DT9836 driver will drive it.

use super::*;
use crate::clock::SimClock;
use crate::daq::SimDaq;
use crate::faults::FaultInjector;
use crate::world::{SharedWorld, World};
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use vinescan_drivers::{AcquisitionSetup, Clock, Daq};
use vinescan_dt9836::command::{Command, Reply};
use vinescan_dt9836::registers as reg;
use vinescan_dt9836::transport::{Endpoint, TransportError, UsbBus, UsbDevice, VendorRequest};
use vinescan_dt9836::{eeprom, hex, stream};
use vinescan_protocol::capture::Position;
use vinescan_protocol::config::{Config, WorldConfig};
use vinescan_protocol::time::Timestamp;
use vinescan_protocol::waveform::Waveform;

const T: Duration = Duration::from_secs(5);
const SEED: u64 = 7;
const START: Timestamp = Timestamp(1_700_000_000_000_000_000);

fn world() -> SharedWorld {
    let mut w = World::new(&WorldConfig::default(), SEED, START);
    // The vine centred in front of the array.
    w.set_gantry_position(Position::new(700.0, 700.0));
    Arc::new(Mutex::new(w))
}

fn emulator_with(cfg: Dt9836EmulatorConfig, time_scale: f64) -> Dt9836Emulator {
    let clock = Arc::new(SimClock::new(START, time_scale));
    Dt9836Emulator::new(cfg, world(), clock, SEED).unwrap()
}

fn running() -> Dt9836EmulatorConfig {
    Dt9836EmulatorConfig {
        firmware_loaded: true,
        reenumerate_ms: 200,
        ..Default::default()
    }
}

async fn open(bus: &dyn UsbBus, product_id: u16) -> Box<dyn UsbDevice> {
    let found = bus.find(eeprom::VENDOR_ID).await.unwrap();
    let id = found
        .iter()
        .find(|d| d.product_id == product_id)
        .unwrap_or_else(|| panic!("no {product_id:04x} in {found:?}"));
    bus.open(id).await.unwrap()
}

async fn send(dev: &mut dyn UsbDevice, cmd: &Command) {
    dev.bulk_out(Endpoint::Command, &cmd.encode().unwrap(), T)
        .await
        .unwrap();
}

async fn ask(dev: &mut dyn UsbDevice, cmd: &Command) -> Reply {
    send(dev, cmd).await;
    let b = dev
        .bulk_in(Endpoint::Reply, cmd.reply_len(), T)
        .await
        .unwrap();
    cmd.decode_reply(&b).unwrap()
}

async fn write(dev: &mut dyn UsbDevice, address: u16, value: u16) {
    send(dev, &Command::WriteRegister { address, value }).await;
}

async fn read(dev: &mut dyn UsbDevice, address: u16) -> u16 {
    match ask(dev, &Command::ReadRegister { address }).await {
        Reply::Word(w) => w,
        other => panic!("{other:?}"),
    }
}

fn vendor(request: u8, value: u16) -> VendorRequest {
    VendorRequest {
        request,
        value,
        index: 0,
    }
}

/// An Intel HEX file of `records` (address, bytes), as a vendor would ship one.
fn hex_file(records: &[(u16, Vec<u8>)]) -> String {
    let mut out = String::new();
    for (address, data) in records {
        let mut bytes = vec![data.len() as u8, (address >> 8) as u8, *address as u8, 0];
        bytes.extend(data);
        let sum = bytes.iter().fold(0u8, |s, b| s.wrapping_add(*b));
        bytes.push(sum.wrapping_neg());
        out.push(':');
        for b in bytes {
            out.push_str(&format!("{b:02X}"));
        }
        out.push('\n');
    }
    out.push_str(":00000001FF\n");
    out
}

fn image(segments: &[hex::Segment]) -> BTreeMap<u16, u8> {
    let mut m = BTreeMap::new();
    for s in segments {
        for (i, b) in s.data.iter().enumerate() {
            m.insert(s.address + i as u16, *b);
        }
    }
    m
}

async fn cpucs(dev: &mut dyn UsbDevice, value: u8) -> Result<(), TransportError> {
    dev.control_out(vendor(0xA0, 0xE600), &[value], T).await
}

/// Loader (internal RAM) then firmware (external by 0xA3, internal by 0xA0), the
/// Cypress way; returns the two HEX files' images.
async fn download(dev: &mut dyn UsbDevice) -> (BTreeMap<u16, u8>, BTreeMap<u16, u8>) {
    let loader_hex = hex_file(&[(0x0000, vec![0x02, 0x00, 0x10]), (0x0010, vec![0xAA; 16])]);
    let loader = hex::parse("loader.hex", &loader_hex, hex::FX2_INTERNAL_RAM).unwrap();
    cpucs(dev, 0x01).await.unwrap();
    for s in &loader {
        dev.control_out(vendor(0xA0, s.address), &s.data, T)
            .await
            .unwrap();
    }
    cpucs(dev, 0x00).await.unwrap();

    let fw_hex = hex_file(&[
        (0x0000, vec![0x02, 0x01, 0x00]),
        (0x0100, (0..32).collect()),
        (0x8000, vec![0x55; 20]),
    ]);
    let fw = hex::parse("dt9836.fw", &fw_hex, hex::FX2_ADDRESS_SPACE).unwrap();
    for s in fw.iter().filter(|s| s.end() > hex::FX2_INTERNAL_RAM.end) {
        dev.control_out(vendor(0xA3, s.address), &s.data, T)
            .await
            .unwrap();
    }
    cpucs(dev, 0x01).await.unwrap();
    for s in fw.iter().filter(|s| s.end() <= hex::FX2_INTERNAL_RAM.end) {
        dev.control_out(vendor(0xA0, s.address), &s.data, T)
            .await
            .unwrap();
    }
    cpucs(dev, 0x00).await.unwrap();
    (image(&loader), image(&fw))
}

#[tokio::test(start_paused = true)]
async fn firmware_download_reenumerates_as_3698() {
    let emu = emulator_with(
        Dt9836EmulatorConfig {
            reenumerate_ms: 1500,
            ..Default::default()
        },
        0.0,
    );
    let bus = emu.bus();
    let found = bus.find(0x0867).await.unwrap();
    assert_eq!(found.len(), 1);
    assert_eq!(found[0].product_id, 0x9836);
    assert!(bus.find(0x1234).await.unwrap().is_empty());
    let first = found[0].address;
    let mut dev = bus.open(&found[0]).await.unwrap();

    // Before firmware: bulk endpoints stall, 0xA3 needs the loader.
    for e in [Endpoint::Command, Endpoint::DaStream] {
        let r = dev.bulk_out(e, &[20, 0, 0, 0, 0, 0x20], T).await;
        assert!(matches!(r, Err(TransportError::Stall(_))), "{r:?}");
    }
    let r = dev.bulk_in(Endpoint::Reply, 2, T).await;
    assert!(matches!(r, Err(TransportError::Stall(_))), "{r:?}");
    let r = dev.control_out(vendor(0xA3, 0x8000), &[1], T).await;
    assert!(matches!(r, Err(TransportError::Stall(_))), "{r:?}");
    let r = dev.control_out(vendor(0xA0, 0x3FFF), &[1, 2], T).await;
    assert!(matches!(r, Err(TransportError::Stall(_))), "{r:?}");

    let (loader, firmware) = download(&mut *dev).await;
    assert_eq!(emu.sim_downloads(), vec![loader, firmware]);

    // The old handle is dead; the board is off the bus for reenumerate_ms.
    let r = dev.bulk_in(Endpoint::Reply, 2, T).await;
    assert!(matches!(r, Err(TransportError::Disconnected(_))), "{r:?}");
    assert!(bus.find(0x0867).await.unwrap().is_empty());
    assert_eq!(emu.sim_product_id(), None);
    tokio::time::sleep(Duration::from_millis(1400)).await;
    assert!(bus.find(0x0867).await.unwrap().is_empty());
    tokio::time::sleep(Duration::from_millis(100)).await;
    let found = bus.find(0x0867).await.unwrap();
    assert_eq!(found.len(), 1);
    assert_eq!(found[0].product_id, 0x3698);
    assert_ne!(found[0].address, first);
    assert_eq!(emu.sim_product_id(), Some(0x3698));
    // The old id does not open; the new one answers.
    let r = bus.open(&dev.id().clone()).await;
    assert!(r.is_err());
    let mut dev = bus.open(&found[0]).await.unwrap();
    assert_eq!(read(&mut *dev, reg::VERSION_ID).await, 0x4);
    let r = dev.control_out(vendor(0xA0, 0xE600), &[1], T).await;
    assert!(matches!(r, Err(TransportError::Stall(_))), "{r:?}");
}

#[tokio::test]
async fn registers_write_and_read_back_with_their_read_only_bits() {
    let emu = emulator_with(running(), 0.0);
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    for c in reg::init_commands() {
        send(&mut *dev, &c).await;
    }
    assert_eq!(read(&mut *dev, reg::OUTPUT_CONTROL).await, 0xF800);
    write(&mut *dev, reg::INPUT_CLOCK_PERIOD_LOW, 160).await;
    assert_eq!(read(&mut *dev, reg::INPUT_CLOCK_PERIOD_LOW).await, 160);
    // Multi write and multi read.
    send(
        &mut *dev,
        &Command::WriteRegisters {
            writes: vec![(reg::INPUT_CHANNEL_MASK_LOW, 0x0FFF), (0x0C0, 0xBEEF)],
        },
    )
    .await;
    let r = ask(
        &mut *dev,
        &Command::ReadRegisters {
            addresses: vec![reg::INPUT_CHANNEL_MASK_LOW, 0x0C0, reg::VERSION_ID],
        },
    )
    .await;
    assert_eq!(r, Reply::Words(vec![0x0FFF, 0xBEEF, 0x4]));
    // Read-modify-write.
    send(
        &mut *dev,
        &Command::ModifyRegister(vinescan_dt9836::command::Rmw {
            address: 0x0C0,
            and_mask: 0xFF00,
            or_value: 0x0012,
        }),
    )
    .await;
    assert_eq!(read(&mut *dev, 0x0C0).await, 0xBE12);
    assert_eq!(emu.sim_register(0x0C0), Some(0xBE12));
    // Version id is read-only, active bits too, strobes read back as 0.
    write(&mut *dev, reg::VERSION_ID, 0x6).await;
    assert_eq!(read(&mut *dev, reg::VERSION_ID).await, 0x4);
    write(&mut *dev, reg::OUTPUT_CONTROL, 0xFC00).await;
    assert_eq!(read(&mut *dev, reg::OUTPUT_CONTROL).await, 0xF800);
    write(&mut *dev, reg::IO_OPERATION_CONTROL, 0x0601).await;
    assert_eq!(read(&mut *dev, reg::IO_OPERATION_CONTROL).await, 0);
    // FX2 memory.
    send(
        &mut *dev,
        &Command::WriteFx2 {
            address: 0x92,
            value: 0x5A,
        },
    )
    .await;
    assert_eq!(
        ask(&mut *dev, &Command::ReadFx2 { address: 0x92 }).await,
        Reply::Byte(0x5A)
    );
    // A packet that does not parse halts the command endpoint.
    let r = dev.bulk_out(Endpoint::Command, &[99, 0, 0, 0], T).await;
    assert!(
        matches!(r, Err(TransportError::Stall(ref m)) if m.contains("unknown command code 99")),
        "{r:?}"
    );
    assert!(matches!(
        dev.bulk_out(
            Endpoint::Command,
            &Command::ReadRegister { address: 0 }.encode().unwrap(),
            T
        )
        .await,
        Err(TransportError::Stall(_))
    ));
    dev.clear_halt(Endpoint::Command).await.unwrap();
    assert_eq!(read(&mut *dev, reg::VERSION_ID).await, 0x4);
    // Nothing asked, nothing answered; no asynchronous message ever.
    for e in [Endpoint::Reply, Endpoint::Messages] {
        let r = dev.bulk_in(e, 64, Duration::from_millis(20)).await;
        assert!(matches!(r, Err(TransportError::Timeout { .. })), "{r:?}");
    }
    // Directions are checked.
    assert!(dev.bulk_in(Endpoint::Command, 64, T).await.is_err());
    assert!(dev.bulk_out(Endpoint::Reply, &[0], T).await.is_err());
}

#[tokio::test]
async fn the_eeprom_holds_the_serial_number() {
    let emu = emulator_with(
        Dt9836EmulatorConfig {
            serial: "87654321".into(),
            ..running()
        },
        0.0,
    );
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    let cmd = eeprom::serial_command();
    send(&mut *dev, &cmd).await;
    let b = dev.bulk_in(Endpoint::Reply, 4, T).await.unwrap();
    assert_eq!(eeprom::parse_serial(&b).unwrap(), [0x87, 0x65, 0x43, 0x21]);
    let cmd = eeprom::read_command();
    send(&mut *dev, &cmd).await;
    let b = dev.bulk_in(Endpoint::Reply, 16, T).await.unwrap();
    let e = eeprom::Eeprom::parse(&b).unwrap();
    assert_eq!((e.vendor_id, e.product_id), (0x0867, 0x9836));
    assert_eq!(e.serial, [0x87, 0x65, 0x43, 0x21]);
    assert_eq!(b, emu.sim_eeprom());
}

#[tokio::test]
async fn a_six_channel_board_says_so() {
    let emu = emulator_with(
        Dt9836EmulatorConfig {
            version_id: 0x6,
            ..running()
        },
        0.0,
    );
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    let v = read(&mut *dev, reg::VERSION_ID).await;
    assert_eq!(reg::analog_inputs(v), Some(6));
    assert_eq!(
        ask(&mut *dev, &Command::ReadAllChannels { channels: 6 }).await,
        Reply::Words(vec![0; 6])
    );
}

/// The chirp of the `sim` rig's config.
fn chirp() -> (Config, Waveform) {
    let cfg = Config::with_rig("sim");
    let a = &cfg.acquisition;
    let w = a.chirp.to_waveform(a.dac_channels, a.dac_volts_per_count());
    (cfg, w)
}

/// The D/A stream of a channel-major waveform: frames interleaved, 16-bit LE.
fn dac_bytes(w: &Waveform) -> Vec<u8> {
    let n = w.samples_per_channel;
    let mut out = Vec::new();
    for f in 0..n {
        for c in 0..w.channel_count {
            out.extend(w.samples[c * n + f].to_le_bytes());
        }
    }
    out
}

/// Programs a 12 × 4500 record at 225 kHz, loads `w` at 500 kHz, arms and triggers.
async fn acquire(dev: &mut dyn UsbDevice, w: &Waveform) {
    for c in reg::init_commands() {
        send(dev, &c).await;
    }
    let (spt_lo, spt_hi) = reg::split_u32(4500);
    let (in_lo, in_hi) = reg::split_u32(reg::clock_period(225_000).unwrap());
    let (out_lo, out_hi) = reg::split_u32(reg::clock_period(w.sample_rate_hz as u32).unwrap());
    send(
        dev,
        &Command::WriteRegisters {
            writes: vec![
                (reg::INPUT_CHANNEL_MASK_LOW, reg::channel_mask(12).unwrap()),
                (reg::SAMPLES_PER_TRIGGER_LOW, spt_lo),
                (0x002, spt_hi),
                (reg::INPUT_CLOCK_PERIOD_LOW, in_lo),
                (0x00A, in_hi),
                (reg::OUTPUT_CLOCK_PERIOD_LOW, out_lo),
                (0x00C, out_hi),
                (reg::OUTPUT_CONTROL, 0xF800 | 0x0003),
                (reg::MISC_CONTROLS, 0x0003),
            ],
        },
    )
    .await;
    for chunk in dac_bytes(w).chunks(512) {
        dev.bulk_out(Endpoint::DaStream, chunk, T).await.unwrap();
    }
    write(dev, reg::IO_OPERATION_CONTROL, 0x0100 | 0x0020).await;
    write(dev, reg::IO_OPERATION_CONTROL, 0x0080 | 0x0008).await;
}

/// Reads the A/D stream until `bytes` have come or a read fails.
async fn read_stream(
    dev: &mut dyn UsbDevice,
    bytes: usize,
    timeout: Duration,
) -> (Vec<u8>, Option<TransportError>) {
    let mut got = Vec::new();
    while got.len() < bytes {
        match dev.bulk_in(Endpoint::AdStream, 16_384, timeout).await {
            Ok(b) => {
                assert!(b.len() <= 16_384);
                got.extend(b);
            }
            Err(e) => return (got, Some(e)),
        }
    }
    (got, None)
}

const RECORD_BYTES: usize = 12 * 4500 * 2;

#[tokio::test]
async fn an_acquisition_is_the_sim_daqs_recording() {
    let (cfg, w) = chirp();
    let emu = emulator_with(running(), 0.0);
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    acquire(&mut *dev, &w).await;
    let (bytes, err) = read_stream(&mut *dev, RECORD_BYTES, T).await;
    assert!(err.is_none(), "{err:?}");
    assert_eq!(bytes.len(), RECORD_BYTES);
    let runs = stream::deinterleave(&bytes, 12).unwrap();
    let status = read(&mut *dev, reg::INTERRUPT_STATUS).await;
    assert_eq!(status, reg::STATUS_OUTPUT_DONE);
    reg::check_interrupt_status(status).unwrap();
    assert_eq!(emu.sim_acquisitions(), 1);
    // Nothing more.
    let r = dev
        .bulk_in(Endpoint::AdStream, 512, Duration::from_millis(10))
        .await;
    assert!(matches!(r, Err(TransportError::Timeout { .. })), "{r:?}");

    // The same world, clock start, seed and waveform (without the chirp it came from:
    // the emulator only has the counts) through SimDaq.
    let clock = Arc::new(SimClock::new(START, 0.0));
    let mut daq = SimDaq::new(
        world(),
        Arc::clone(&clock),
        SEED,
        FaultInjector::from_config("daq", &[]).unwrap(),
    );
    daq.configure(&AcquisitionSetup::from_config(&cfg.acquisition))
        .await
        .unwrap();
    daq.load_waveform(&Waveform {
        chirp: None,
        ..w.clone()
    })
    .await
    .unwrap();
    let frame = daq.acquire().await.unwrap();
    assert_eq!(frame.acquired_at, START);
    let flat: Vec<i16> = runs.concat();
    assert_eq!(flat, frame.samples, "emulated record differs from SimDaq's");
    assert_eq!(clock.now().since(START), Duration::from_millis(20));

    // And it holds an echo: past the ≈ 3 ms dead zone, far above the 20-count noise.
    let peak = runs
        .iter()
        .flat_map(|r| r[900..].iter())
        .map(|v| v.unsigned_abs())
        .max()
        .unwrap();
    assert!(peak > 150, "no echo: peak {peak} counts");
}

#[tokio::test(start_paused = true)]
async fn a_paced_stream_keeps_up_and_a_slow_reader_overflows() {
    let (_, w) = chirp();
    // Time scale 1: 20 ms of record in 20 ms of (paused) tokio time.
    let emu = emulator_with(running(), 1.0);
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    acquire(&mut *dev, &w).await;
    let t0 = tokio::time::Instant::now();
    let (bytes, err) = read_stream(&mut *dev, RECORD_BYTES, T).await;
    assert!(err.is_none(), "{err:?}");
    assert!(
        t0.elapsed() >= Duration::from_millis(19),
        "{:?}",
        t0.elapsed()
    );
    assert_eq!(
        read(&mut *dev, reg::INTERRUPT_STATUS).await,
        reg::STATUS_OUTPUT_DONE
    );
    let paced = stream::deinterleave(&bytes, 12).unwrap();
    let unpaced = {
        let emu = emulator_with(running(), 0.0);
        let bus = emu.bus();
        let mut dev = open(&*bus, 0x3698).await;
        acquire(&mut *dev, &w).await;
        stream::deinterleave(&read_stream(&mut *dev, RECORD_BYTES, T).await.0, 12).unwrap()
    };
    assert_eq!(paced, unpaced);

    // A FIFO of 1024 samples, and a reader that waits 5 ms (13 500 samples).
    let emu = emulator_with(
        Dt9836EmulatorConfig {
            input_fifo_samples: 1024,
            ..running()
        },
        1.0,
    );
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    acquire(&mut *dev, &w).await;
    tokio::time::sleep(Duration::from_millis(5)).await;
    let r = dev
        .bulk_in(Endpoint::AdStream, 16_384, Duration::from_millis(50))
        .await;
    assert!(matches!(r, Err(TransportError::Timeout { .. })), "{r:?}");
    let status = read(&mut *dev, reg::INTERRUPT_STATUS).await;
    assert_ne!(status & reg::STATUS_INPUT_FIFO_OVERFLOW, 0, "{status:#x}");
    assert!(reg::check_interrupt_status(status).is_err());
    // Write 1 to clear.
    write(&mut *dev, reg::INTERRUPT_STATUS, 0xFFFF).await;
    assert_eq!(read(&mut *dev, reg::INTERRUPT_STATUS).await, 0);
}

#[tokio::test]
async fn triggering_without_dac_samples_underflows() {
    let (_, w) = chirp();
    let emu = emulator_with(running(), 0.0);
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    let empty = Waveform {
        samples: vec![],
        samples_per_channel: 0,
        ..w
    };
    acquire(&mut *dev, &empty).await;
    let status = read(&mut *dev, reg::INTERRUPT_STATUS).await;
    assert_ne!(status & reg::STATUS_OUTPUT_FIFO_UNDERFLOW, 0, "{status:#x}");
    // The record still comes (silence and noise).
    let (bytes, err) = read_stream(&mut *dev, RECORD_BYTES, T).await;
    assert!(err.is_none(), "{err:?}");
    assert_eq!(bytes.len(), RECORD_BYTES);
}

#[tokio::test]
async fn separate_triggers_and_a_new_arm_discards_the_record() {
    let (_, w) = chirp();
    let emu = emulator_with(running(), 0.0);
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    acquire(&mut *dev, &w).await;
    let (part, _) = read_stream(&mut *dev, 1000, T).await;
    assert!(!part.is_empty());
    // A new arm drops the rest; separate triggers, input first, make a new record.
    for chunk in dac_bytes(&w).chunks(512) {
        dev.bulk_out(Endpoint::DaStream, chunk, T).await.unwrap();
    }
    write(&mut *dev, reg::IO_OPERATION_CONTROL, 0x0120).await;
    let r = dev
        .bulk_in(Endpoint::AdStream, 512, Duration::from_millis(10))
        .await;
    assert!(matches!(r, Err(TransportError::Timeout { .. })), "{r:?}");
    write(&mut *dev, reg::IO_OPERATION_CONTROL, 0x0008).await;
    assert_eq!(emu.sim_acquisitions(), 1, "waits for the output trigger");
    write(&mut *dev, reg::IO_OPERATION_CONTROL, 0x0080).await;
    assert_eq!(emu.sim_acquisitions(), 2);
    let (bytes, err) = read_stream(&mut *dev, RECORD_BYTES, T).await;
    assert!(err.is_none(), "{err:?}");
    assert_eq!(bytes.len(), RECORD_BYTES);
    // Stop A/D discards too.
    acquire(&mut *dev, &w).await;
    send(
        &mut *dev,
        &Command::Stop {
            subsystem: vinescan_dt9836::command::Subsystem::Ad,
            flags: 0,
        },
    )
    .await;
    let r = dev
        .bulk_in(Endpoint::AdStream, 512, Duration::from_millis(10))
        .await;
    assert!(matches!(r, Err(TransportError::Timeout { .. })), "{r:?}");
}

#[tokio::test]
async fn stall_holds_until_the_halt_is_cleared() {
    let emu = emulator_with(running(), 0.0);
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    emu.inject(Dt9836Fault::Stall {
        endpoint: 0x81,
        after_transfers: 0,
    });
    let cmd = Command::ReadRegister {
        address: reg::VERSION_ID,
    };
    send(&mut *dev, &cmd).await;
    for _ in 0..2 {
        let r = dev.bulk_in(Endpoint::Reply, 2, T).await;
        assert!(matches!(r, Err(TransportError::Stall(_))), "{r:?}");
    }
    dev.clear_halt(Endpoint::Reply).await.unwrap();
    let b = dev.bulk_in(Endpoint::Reply, 2, T).await.unwrap();
    assert_eq!(cmd.decode_reply(&b).unwrap(), Reply::Word(4));
}

#[tokio::test]
async fn babble_loses_the_answer() {
    let emu = emulator_with(running(), 0.0);
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    emu.inject(Dt9836Fault::Babble { after_transfers: 0 });
    let cmd = Command::ReadRegister {
        address: reg::VERSION_ID,
    };
    send(&mut *dev, &cmd).await;
    let r = dev.bulk_in(Endpoint::Reply, 2, T).await;
    assert!(matches!(r, Err(TransportError::Babble(_))), "{r:?}");
    assert_eq!(read(&mut *dev, reg::VERSION_ID).await, 4);
    // Asking for less than the answer is babble too.
    send(&mut *dev, &cmd).await;
    let r = dev.bulk_in(Endpoint::Reply, 1, T).await;
    assert!(matches!(r, Err(TransportError::Babble(_))), "{r:?}");
}

/// Which of 500 register reads lost their answer to a random `babble` from `seed`, how
/// many times it fired and how many transfers were made.
async fn babbled_reads(probability: f64, seed: u64) -> (Vec<bool>, u64, u64) {
    let emu = emulator_with(
        Dt9836EmulatorConfig {
            faults: vec![crate::EmulatorFault::random(
                Dt9836Fault::Babble { after_transfers: 0 },
                probability,
                seed,
            )],
            ..running()
        },
        0.0,
    );
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    let cmd = Command::ReadRegister {
        address: reg::VERSION_ID,
    };
    let mut lost = Vec::new();
    for _ in 0..500 {
        send(&mut *dev, &cmd).await;
        match dev.bulk_in(Endpoint::Reply, cmd.reply_len(), T).await {
            Ok(b) => {
                assert_eq!(cmd.decode_reply(&b).unwrap(), Reply::Word(4));
                lost.push(false);
            }
            Err(TransportError::Babble(_)) => lost.push(true),
            Err(e) => panic!("{e:?}"),
        }
    }
    (lost, emu.sim_random_faults_fired(), emu.sim_transfers())
}

#[tokio::test]
async fn random_faults_from_the_config_follow_their_seed_and_probability() {
    let (a, fired, transfers) = babbled_reads(0.05, 21).await;
    assert_eq!(babbled_reads(0.05, 21).await.0, a, "the same seed");
    assert_ne!(babbled_reads(0.05, 22).await.0, a, "another seed");
    let lost = a.iter().filter(|l| **l).count() as u64;
    // Drawn at every transfer (a command and its reply: 1000, and the open's); each
    // firing spoils one reply, but one drawn while another waits for its reply (at a
    // command and at its reply, p² a read) changes nothing.
    assert!(transfers >= 1000, "{transfers}");
    assert!(
        lost <= fired && lost as f64 >= 0.9 * fired as f64,
        "{lost} lost, {fired} fired"
    );
    let expected = 0.05 * transfers as f64;
    assert!(
        (fired as f64 - expected).abs() < 0.4 * expected,
        "{fired} fired in {transfers} transfers at p = 0.05"
    );
}

#[test]
fn a_random_fault_with_a_count_is_refused_with_its_key() {
    let c: Dt9836EmulatorConfig = toml::from_str(
        r#"faults = [{ kind = "short_read", probability = 0.2 },
                     { kind = "stall", endpoint = 0x82, after_transfers = 3, probability = 0.1 }]"#,
    )
    .unwrap();
    let clock = Arc::new(SimClock::new(START, 0.0));
    let e = Dt9836Emulator::new(c, world(), clock, SEED).unwrap_err();
    assert!(
        matches!(&e, crate::SimError::Config { key, .. } if key == "emulators.dt9836.faults[1].probability"),
        "{e}"
    );
}

#[tokio::test]
async fn a_short_transfer_ends_the_stream_early() {
    let (_, w) = chirp();
    let emu = emulator_with(running(), 0.0);
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    emu.inject(Dt9836Fault::ShortTransfer { after_transfers: 0 });
    acquire(&mut *dev, &w).await;
    let (bytes, err) = read_stream(&mut *dev, RECORD_BYTES, Duration::from_millis(20)).await;
    assert!(
        matches!(err, Some(TransportError::Timeout { .. })),
        "{err:?}"
    );
    assert_eq!(bytes.len(), RECORD_BYTES / 2);
    assert!(stream::deinterleave(&bytes, 12).is_ok());
}

#[tokio::test]
async fn an_injected_fifo_overflow_sets_the_bit_and_stops_the_stream() {
    let (_, w) = chirp();
    let emu = emulator_with(
        Dt9836EmulatorConfig {
            faults: vec![Dt9836Fault::FifoOverflow { after_transfers: 0 }.into()],
            ..running()
        },
        0.0,
    );
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    acquire(&mut *dev, &w).await;
    let r = dev
        .bulk_in(Endpoint::AdStream, 512, Duration::from_millis(10))
        .await;
    assert!(matches!(r, Err(TransportError::Timeout { .. })), "{r:?}");
    let status = read(&mut *dev, reg::INTERRUPT_STATUS).await;
    assert_ne!(status & reg::STATUS_INPUT_FIFO_OVERFLOW, 0, "{status:#x}");
}

#[tokio::test(start_paused = true)]
async fn disconnect_comes_back_pre_firmware() {
    let emu = emulator_with(running(), 0.0);
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    let before = dev.id().address;
    emu.inject(Dt9836Fault::Disconnect { after_transfers: 1 });
    // One more transfer goes through, the next finds the board gone.
    send(
        &mut *dev,
        &Command::ReadRegister {
            address: reg::VERSION_ID,
        },
    )
    .await;
    let r = dev.bulk_in(Endpoint::Reply, 2, T).await;
    assert!(matches!(r, Err(TransportError::Disconnected(_))), "{r:?}");
    let r = dev.clear_halt(Endpoint::Reply).await;
    assert!(matches!(r, Err(TransportError::Disconnected(_))), "{r:?}");
    assert!(bus.find(0x0867).await.unwrap().is_empty());
    tokio::time::sleep(Duration::from_millis(200)).await;
    let mut dev = open(&*bus, 0x9836).await;
    assert_ne!(dev.id().address, before);
    let r = dev
        .bulk_out(Endpoint::Command, &[20, 0, 0, 0, 0, 0x20], T)
        .await;
    assert!(matches!(r, Err(TransportError::Stall(_))), "{r:?}");
    assert_eq!(emu.sim_register(reg::VERSION_ID), None);
}

#[tokio::test(start_paused = true)]
async fn reenumerate_comes_back_with_the_firmware() {
    let emu = emulator_with(running(), 0.0);
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    write(&mut *dev, 0x0C0, 0x1234).await;
    let before = dev.id().address;
    emu.inject(Dt9836Fault::Reenumerate { after_transfers: 0 });
    let r = dev
        .bulk_out(Endpoint::Command, &[20, 0, 0, 0, 0, 0x20], T)
        .await;
    assert!(matches!(r, Err(TransportError::Disconnected(_))), "{r:?}");
    assert_eq!(emu.sim_product_id(), None);
    tokio::time::sleep(Duration::from_millis(250)).await;
    let mut dev = open(&*bus, 0x3698).await;
    assert_ne!(dev.id().address, before);
    assert_eq!(read(&mut *dev, 0x0C0).await, 0x1234);
}

#[test]
fn bad_configs_are_refused_with_their_key() {
    let clock = Arc::new(SimClock::new(START, 0.0));
    let e = Dt9836Emulator::new(
        Dt9836EmulatorConfig {
            input_fifo_samples: 1,
            ..Default::default()
        },
        world(),
        clock,
        SEED,
    )
    .unwrap_err();
    assert!(
        matches!(&e, crate::SimError::Config { key, .. } if key == "emulators.dt9836.input_fifo_samples"),
        "{e:?}"
    );
}

#[test]
fn handles_cross_tasks() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<Dt9836Emulator>();
    assert_send_sync::<EmulatedBus>();
    assert_send_sync::<EmulatedDevice>();
}

/// Why the comparison above strips the chirp: with it attached, SimDaq samples the
/// analytic chirp, while the emulator (which only has the D/A counts) interpolates the
/// counts linearly. Same noise, same echoes, but up to ≈ 5 % apart on the direct
/// coupling (≈ 400 of ≈ 7600 counts with the default chirp).
#[tokio::test]
async fn with_the_chirp_attached_sim_daq_differs_by_the_interpolation() {
    let (cfg, w) = chirp();
    let setup = AcquisitionSetup::from_config(&cfg.acquisition);
    let run = |w: Waveform| {
        let setup = setup.clone();
        async move {
            let clock = Arc::new(SimClock::new(START, 0.0));
            let faults = FaultInjector::from_config("daq", &[]).unwrap();
            let mut daq = SimDaq::new(world(), clock, SEED, faults);
            daq.configure(&setup).await.unwrap();
            daq.load_waveform(&w).await.unwrap();
            daq.acquire().await.unwrap().samples
        }
    };
    let analytic = run(w.clone()).await;
    let counts = run(Waveform {
        chirp: None,
        ..w.clone()
    })
    .await;
    let diff = analytic
        .iter()
        .zip(&counts)
        .map(|(a, b)| (i32::from(*a) - i32::from(*b)).unsigned_abs())
        .max()
        .unwrap();
    let peak = u32::from(analytic.iter().map(|v| v.unsigned_abs()).max().unwrap());
    assert!(diff > 0 && diff * 10 < peak, "diff {diff}, peak {peak}");
}

#[tokio::test]
async fn at_time_scale_zero_a_record_larger_than_the_fifo_does_not_overflow() {
    let (_, w) = chirp();
    let emu = emulator_with(
        Dt9836EmulatorConfig {
            input_fifo_samples: 64,
            ..running()
        },
        0.0,
    );
    let bus = emu.bus();
    let mut dev = open(&*bus, 0x3698).await;
    acquire(&mut *dev, &w).await;
    let (bytes, err) = read_stream(&mut *dev, RECORD_BYTES, T).await;
    assert!(err.is_none(), "{err:?}");
    assert_eq!(bytes.len(), RECORD_BYTES);
    let status = read(&mut *dev, reg::INTERRUPT_STATUS).await;
    assert_eq!(status, reg::STATUS_OUTPUT_DONE);
    // Active bits: none once the record is in and the output done.
    assert_eq!(read(&mut *dev, reg::IO_OPERATION_CONTROL).await & 0x0600, 0);
}
