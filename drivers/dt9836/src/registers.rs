//! The local-bus registers (16-bit) the acquisition uses, the doc's board
//! initialisation, and the arithmetic around them (clock periods, channel masks,
//! interrupt status). Pure: the writes are [`Command`]s for a transport to send.

use crate::command::Command;
use crate::error::Dt9836Error;

/// Input control 0 (trigger, clock, range, single-ended bits).
pub const INPUT_CONTROL_0: u16 = 0x000;
/// Samples per trigger, low word (high word at 0x002).
pub const SAMPLES_PER_TRIGGER_LOW: u16 = 0x001;
/// Input channel mask, low word: bit n = A/D channel n (0–11).
pub const INPUT_CHANNEL_MASK_LOW: u16 = 0x003;
/// Input channel mask, high word (quadrature decoders 1 and 2).
pub const INPUT_CHANNEL_MASK_HIGH: u16 = 0x004;
/// Output control (DAC not-clear bits, reset-all not, waveform mode, D/A select).
pub const OUTPUT_CONTROL: u16 = 0x005;
/// I/O operation control (arm, soft trigger, stop, counter/timer reset).
pub const IO_OPERATION_CONTROL: u16 = 0x006;
/// Interrupt status (see [`check_interrupt_status`]).
pub const INTERRUPT_STATUS: u16 = 0x007;
/// Interrupt mask (same bits as the status).
pub const INTERRUPT_MASK: u16 = 0x008;
/// Input sample clock period, low word (high word at 0x00A).
pub const INPUT_CLOCK_PERIOD_LOW: u16 = 0x009;
/// Output sample clock period, low word (high word at 0x00C).
pub const OUTPUT_CLOCK_PERIOD_LOW: u16 = 0x00B;
/// Misc controls (quadrature disable, DAC / ADC two's complement).
pub const MISC_CONTROLS: u16 = 0x010;
/// Version id: bits 0–2 give the model (see [`analog_inputs`]).
pub const VERSION_ID: u16 = 0x020;
/// Counter interrupt mask.
pub const COUNTER_INTERRUPT_MASK: u16 = 0x0F1;
/// Digital input interrupt mask.
pub const DIN_INTERRUPT_MASK: u16 = 0x102;
/// Digital input control/status.
pub const DIN_CONTROL_STATUS: u16 = 0x103;

/// Samples per trigger, high word.
pub const SAMPLES_PER_TRIGGER_HIGH: u16 = 0x002;
/// Input sample clock period, high word.
pub const INPUT_CLOCK_PERIOD_HIGH: u16 = 0x00A;
/// Output sample clock period, high word.
pub const OUTPUT_CLOCK_PERIOD_HIGH: u16 = 0x00C;

/// I/O operation control: arm the output.
pub const IO_OUTPUT_ARM: u16 = 0x0100;
/// I/O operation control: output soft trigger.
pub const IO_OUTPUT_SOFT_TRIGGER: u16 = 0x0080;
/// I/O operation control: arm the input scan.
pub const IO_INPUT_SCAN_ARM: u16 = 0x0020;
/// I/O operation control: stop the input scan.
pub const IO_INPUT_SCAN_STOP: u16 = 0x0010;
/// I/O operation control: input soft trigger.
pub const IO_INPUT_SOFT_TRIGGER: u16 = 0x0008;
/// Misc controls: DAC two's complement.
pub const MISC_DAC_TWOS_COMPLEMENT: u16 = 0x0002;
/// Output control: D/A channel `n` select (0..4).
pub const fn output_select(dac: u16) -> u16 {
    1 << dac
}

/// Output control: DAC 3..0 not-clear.
pub const OUTPUT_DACS_NOT_CLEAR: u16 = 0xF000;
/// Output control: reset-all not.
pub const OUTPUT_RESET_ALL_NOT: u16 = 0x0800;
/// I/O operation control: counter/timer reset.
pub const IO_COUNTER_RESET: u16 = 0x0001;
/// Misc controls: ADC two's complement.
pub const MISC_ADC_TWOS_COMPLEMENT: u16 = 0x0001;

/// Interrupt status: input FIFO overflow.
pub const STATUS_INPUT_FIFO_OVERFLOW: u16 = 0x01;
/// Interrupt status: ADC over-sample.
pub const STATUS_ADC_OVER_SAMPLE: u16 = 0x02;
/// Interrupt status: output FIFO underflow.
pub const STATUS_OUTPUT_FIFO_UNDERFLOW: u16 = 0x04;
/// Interrupt status: output done.
pub const STATUS_OUTPUT_DONE: u16 = 0x08;
/// Interrupt status: DAC over-sample.
pub const STATUS_DAC_OVER_SAMPLE: u16 = 0x10;

/// The sample clocks' base frequency: period = 36 MHz / rate.
pub const CLOCK_HZ: u32 = 36_000_000;

/// The register writes the published driver initialises the board with, in order.
pub const INIT_WRITES: [(u16, u16); 10] = [
    (OUTPUT_CONTROL, OUTPUT_DACS_NOT_CLEAR | OUTPUT_RESET_ALL_NOT),
    (INPUT_CONTROL_0, 0),
    (IO_OPERATION_CONTROL, IO_COUNTER_RESET),
    (IO_OPERATION_CONTROL, 0),
    (INTERRUPT_STATUS, 0xFFFF),
    (INTERRUPT_STATUS, 0),
    (INTERRUPT_MASK, 0),
    (COUNTER_INTERRUPT_MASK, 0),
    (DIN_CONTROL_STATUS, 0),
    (DIN_INTERRUPT_MASK, 0),
];

/// [`INIT_WRITES`] as single register writes (code 21), so that their order does not
/// depend on how the firmware applies a multi-write.
pub fn init_commands() -> Vec<Command> {
    INIT_WRITES
        .iter()
        .map(|&(address, value)| Command::WriteRegister { address, value })
        .collect()
}

/// The clock period register value for a sample rate: 36 MHz / `rate_hz`, which must
/// divide exactly (so the rate asked for is the rate made).
pub fn clock_period(rate_hz: u32) -> Result<u32, Dt9836Error> {
    let refuse = |reason: &str| Dt9836Error::Rate {
        hz: rate_hz,
        reason: reason.to_owned(),
    };
    if rate_hz == 0 || rate_hz > CLOCK_HZ {
        return Err(refuse("outside 1 Hz to 36 MHz"));
    }
    if CLOCK_HZ % rate_hz != 0 {
        return Err(refuse("36 MHz is not a whole multiple of it"));
    }
    Ok(CLOCK_HZ / rate_hz)
}

/// A 32-bit value as the (low, high) words of a register pair.
pub fn split_u32(value: u32) -> (u16, u16) {
    let [a, b, c, d] = value.to_be_bytes();
    (u16::from_be_bytes([c, d]), u16::from_be_bytes([a, b]))
}

/// The input channel mask (low word) enabling A/D channels 0..`channels`.
pub fn channel_mask(channels: usize) -> Result<u16, Dt9836Error> {
    if !(1..=crate::stream::MAX_CHANNELS).contains(&channels) {
        return Err(Dt9836Error::ChannelCount {
            given: channels,
            max: crate::stream::MAX_CHANNELS,
        });
    }
    Ok((1u16 << channels) - 1)
}

/// The number of A/D channels a version id (register 0x020) names: 12 or 6, or `None`
/// for a code the doc does not list.
pub fn analog_inputs(version: u16) -> Option<usize> {
    match version & 0x7 {
        0x4 => Some(12),
        0x6 => Some(6),
        _ => None,
    }
}

/// Fails on the status bits that spoil a recording: input FIFO overflow, ADC
/// over-sample, output FIFO underflow, DAC over-sample. Output done is not a fault.
pub fn check_interrupt_status(status: u16) -> Result<(), Dt9836Error> {
    const FAULTS: [(u16, &str); 4] = [
        (STATUS_INPUT_FIFO_OVERFLOW, "input FIFO overflow"),
        (STATUS_ADC_OVER_SAMPLE, "ADC over-sample"),
        (STATUS_OUTPUT_FIFO_UNDERFLOW, "output FIFO underflow"),
        (STATUS_DAC_OVER_SAMPLE, "DAC over-sample"),
    ];
    let faults: Vec<&str> = FAULTS
        .iter()
        .filter(|(bit, _)| status & bit != 0)
        .map(|(_, name)| *name)
        .collect();
    if faults.is_empty() {
        Ok(())
    } else {
        Err(Dt9836Error::Fault {
            status,
            faults: faults.join(", "),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_drivers::{DriverError, ErrorKind};

    #[test]
    fn the_doc_clock_periods_come_out() {
        assert_eq!(clock_period(225_000).unwrap(), 160);
        assert_eq!(clock_period(500_000).unwrap(), 72);
        assert_eq!(clock_period(36_000_000).unwrap(), 1);
        for bad in [0, 7, 36_000_001] {
            let e = clock_period(bad).unwrap_err();
            assert_eq!(e.kind(), ErrorKind::InvalidArgument, "{e}");
        }
        assert_eq!(split_u32(160), (160, 0));
        assert_eq!(split_u32(0x0001_0002), (0x0002, 0x0001));
    }

    #[test]
    fn twelve_channels_make_the_doc_mask() {
        assert_eq!(channel_mask(12).unwrap(), 0x0FFF);
        assert_eq!(channel_mask(1).unwrap(), 0x0001);
        assert!(channel_mask(0).is_err());
        assert!(channel_mask(13).is_err());
        assert_eq!(analog_inputs(0x0004), Some(12));
        assert_eq!(analog_inputs(0xFFF6), Some(6));
        assert_eq!(analog_inputs(0x0000), None);
    }

    #[test]
    fn initialisation_is_the_doc_sequence() {
        let bytes: Vec<Vec<u8>> = init_commands()
            .iter()
            .map(|c| c.encode().unwrap())
            .collect();
        // code 21 = 0x15 | filler | address | value, both big-endian
        assert_eq!(bytes[0], [0x15, 0, 0, 0, 0x00, 0x05, 0xF8, 0x00]); // output control
        assert_eq!(bytes[2], [0x15, 0, 0, 0, 0x00, 0x06, 0x00, 0x01]); // counter reset
        assert_eq!(bytes[3], [0x15, 0, 0, 0, 0x00, 0x06, 0x00, 0x00]);
        assert_eq!(bytes[4], [0x15, 0, 0, 0, 0x00, 0x07, 0xFF, 0xFF]); // clear status
        assert_eq!(bytes[9], [0x15, 0, 0, 0, 0x01, 0x02, 0x00, 0x00]); // DIN int. mask
        assert_eq!(bytes.len(), 10);
        // The same writes also fit one multi-write packet.
        let multi = Command::WriteRegisters {
            writes: INIT_WRITES.to_vec(),
        };
        assert_eq!(multi.split().len(), 1);
    }

    #[test]
    fn overflow_and_underflow_fail_a_recording() {
        assert!(check_interrupt_status(0).is_ok());
        assert!(check_interrupt_status(STATUS_OUTPUT_DONE).is_ok());
        let e = check_interrupt_status(0x0D).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::DeviceFault);
        assert_eq!(
            e.to_string(),
            "board interrupt status 0x000D: input FIFO overflow, output FIFO underflow"
        );
    }
}
