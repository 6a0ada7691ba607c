//! The acquisition's data: the D/A samples into a [`Waveform`], a record synthesized as
//! [`crate::SimDaq`] does, and the A/D stream the host reads on 0x82, produced at the
//! sample rate in scaled real time through a FIFO of bounded depth.

use crate::clock::SimClock;
use crate::daq::RANGE_V;
use crate::echo::Echo;
use crate::world::{self, SharedWorld};
use std::sync::Arc;
use std::time::Duration;
use tokio::time::Instant;
use vinescan_drivers::Clock;
use vinescan_dt9836::assumptions::{
    sample, sample_bytes, DAC_SAMPLE_BYTE_ORDER, DAC_SAMPLE_CODING, SAMPLE_BYTE_ORDER,
    SAMPLE_CODING, SCAN_ORDER,
};
use vinescan_protocol::waveform::Waveform;

/// Later than any deadline a transfer has in practice (a day).
pub(crate) const FAR: Duration = Duration::from_secs(86_400);

/// One A/D sample in wire order, under the assumptions of
/// [`vinescan_dt9836::assumptions`] (the exact inverse of what the driver decodes).
pub(crate) fn wire_bytes(count: i16) -> [u8; 2] {
    sample_bytes(count, SAMPLE_BYTE_ORDER, SAMPLE_CODING)
}

/// The D/A stream's whole frames (`channels` samples each, interleaved) as a waveform:
/// channel-major counts, volts = counts × 10 V / 32768, no chirp attached (so the echo
/// model interpolates the counts, as it does for any waveform without one).
pub(crate) fn waveform_from_dac(bytes: &[u8], channels: usize, rate_hz: f64) -> Waveform {
    let channels = channels.max(1);
    let counts: Vec<i16> = bytes
        .chunks_exact(2)
        .map(|b| sample([b[0], b[1]], DAC_SAMPLE_BYTE_ORDER, DAC_SAMPLE_CODING))
        .collect();
    let frames = counts.len() / channels;
    let mut samples = vec![0i16; frames * channels];
    for f in 0..frames {
        for c in 0..channels {
            samples[c * frames + f] = counts[f * channels + c];
        }
    }
    Waveform {
        sample_rate_hz: rate_hz,
        channel_count: channels,
        samples_per_channel: frames,
        volts_per_count: RANGE_V / 32768.0,
        samples,
        chirp: None,
    }
}

/// One silent sample: what the echo model gets when nothing is transmitted.
pub(crate) fn silence(rate_hz: f64) -> Waveform {
    Waveform {
        sample_rate_hz: rate_hz,
        channel_count: 1,
        samples_per_channel: 1,
        volts_per_count: RANGE_V / 32768.0,
        samples: vec![0],
        chirp: None,
    }
}

/// Channel-major counts of channels `0..top` into the A/D stream of the channels of
/// `mask`: scan by scan, each in ascending channel order (the assumed
/// [`SCAN_ORDER`]).
pub(crate) fn interleave(counts: &[i16], samples: usize, mask: u16) -> Vec<u8> {
    match SCAN_ORDER {
        vinescan_dt9836::assumptions::ScanOrder::InterleavedAscending => {}
    }
    let channels: Vec<usize> = (0..16).filter(|c| mask & (1 << c) != 0).collect();
    let mut out = Vec::with_capacity(samples * channels.len() * 2);
    for s in 0..samples {
        for &c in &channels {
            let v = counts.get(c * samples + s).copied().unwrap_or(0);
            out.extend(wire_bytes(v));
        }
    }
    out
}

/// The echo synthesis of [`crate::SimDaq`], kept across records: one echo model
/// per (rate, samples, channels), made again when one of them changes (SimDaq makes it
/// at `configure`), seeded with the emulator's seed.
#[derive(Debug)]
pub(crate) struct Synth {
    world: SharedWorld,
    clock: Arc<SimClock>,
    seed: u64,
    noise_counts: f64,
    kind: vinescan_protocol::config::EchoModelKind,
    model: Option<((u64, usize, usize), Echo)>,
}

impl Synth {
    pub(crate) fn new(world: SharedWorld, clock: Arc<SimClock>, seed: u64) -> Self {
        let (noise_counts, kind) = {
            let w = world::lock(&world);
            (w.config().adc_noise_counts, w.config().echo_model)
        };
        Self {
            world,
            clock,
            seed,
            noise_counts,
            kind,
            model: None,
        }
    }

    /// The clock the records are stamped with.
    pub(crate) fn clock(&self) -> &SimClock {
        &self.clock
    }

    /// One record of channels `0..channels`, channel-major counts, from the world at
    /// `clock.now()`; the clock then advances by the record's duration (as SimDaq).
    pub(crate) fn record(
        &mut self,
        rate_hz: f64,
        samples: usize,
        channels: usize,
        waveform: &Waveform,
    ) -> Vec<i16> {
        let key = (rate_hz.to_bits(), samples, channels);
        let model = match &mut self.model {
            Some((k, m)) if *k == key => m,
            slot => {
                let m = Echo::new(
                    self.kind,
                    rate_hz,
                    samples,
                    channels,
                    self.noise_counts,
                    self.seed,
                );
                &mut slot.insert((key, m)).1
            }
        };
        let at = self.clock.now();
        let snapshot = world::lock(&self.world).snapshot(at);
        let counts = model.synthesize(&snapshot, waveform);
        let record =
            Duration::try_from_secs_f64(samples as f64 / rate_hz).unwrap_or(Duration::ZERO);
        self.clock.sim_advance_now(record);
        counts
    }
}

/// The A/D stream of one record as the board produces it.
#[derive(Debug)]
pub(crate) struct Stream {
    /// The whole record, wire format.
    bytes: Vec<u8>,
    /// Bytes the board will produce (less than `bytes.len()` under a fault).
    limit: usize,
    /// Bytes the host has read.
    consumed: usize,
    /// When the first conversion happened (tokio time).
    started: Instant,
    /// Real seconds per scan; 0 = the whole record is there at once (time scale 0).
    scan_period_s: f64,
    /// Bytes of one scan.
    scan_bytes: usize,
    /// FIFO depth, bytes.
    fifo_bytes: usize,
    /// Overflowed or discarded: no more data.
    stopped: bool,
}

impl Stream {
    pub(crate) fn new(
        bytes: Vec<u8>,
        limit: usize,
        started: Instant,
        scan_period_s: f64,
        scan_bytes: usize,
        fifo_samples: usize,
    ) -> Self {
        Self {
            limit: limit.min(bytes.len()),
            bytes,
            consumed: 0,
            started,
            scan_period_s,
            scan_bytes: scan_bytes.max(2),
            fifo_bytes: 2 * fifo_samples,
            stopped: false,
        }
    }

    /// Bytes converted by `now`.
    pub(crate) fn produced(&self, now: Instant) -> usize {
        if self.scan_period_s <= 0.0 {
            return self.limit;
        }
        let scans = (now.saturating_duration_since(self.started).as_secs_f64()
            / self.scan_period_s)
            .floor();
        let bytes = scans * self.scan_bytes as f64;
        if bytes >= self.limit as f64 {
            self.limit
        } else {
            bytes as usize
        }
    }

    /// When at least `bytes` bytes have been converted.
    pub(crate) fn ready_at(&self, bytes: usize) -> Instant {
        let scans = bytes.div_ceil(self.scan_bytes) as f64;
        // A microsecond late, so that `produced` (which rounds down) has them.
        let s = Duration::try_from_secs_f64(scans * self.scan_period_s).unwrap_or(FAR);
        self.started
            .checked_add(s + Duration::from_micros(1))
            .unwrap_or(self.started + FAR)
    }

    /// When `more` bytes past those read have been converted.
    pub(crate) fn ready_for(&self, more: usize) -> Instant {
        self.ready_at(self.consumed + more)
    }

    /// Whether the host lags the conversions by more than the FIFO holds at `now`; if
    /// so the stream stops (true is returned once).
    pub(crate) fn overflows(&mut self, now: Instant) -> bool {
        // At time scale 0 the record is there at once: the FIFO is not modelled.
        if self.stopped || self.scan_period_s <= 0.0 {
            return false;
        }
        if self.produced(now).saturating_sub(self.consumed) > self.fifo_bytes {
            self.stopped = true;
            return true;
        }
        false
    }

    /// Whether conversions are still going on (input active).
    pub(crate) fn converting(&self, now: Instant) -> bool {
        !self.stopped && self.produced(now) < self.limit
    }

    /// Whether nothing more will come.
    pub(crate) fn exhausted(&self) -> bool {
        self.stopped || self.consumed >= self.limit
    }

    /// Bytes the host may read now.
    pub(crate) fn available(&self, now: Instant) -> usize {
        if self.stopped {
            0
        } else {
            self.produced(now).saturating_sub(self.consumed)
        }
    }

    /// Bytes still to come, read or not.
    pub(crate) fn remaining(&self) -> usize {
        if self.stopped {
            0
        } else {
            self.limit - self.consumed
        }
    }

    /// Bytes already converted so far, at most `max`.
    pub(crate) fn take(&mut self, now: Instant, max: usize) -> Vec<u8> {
        let n = self.available(now).min(max);
        let out = self.bytes[self.consumed..self.consumed + n].to_vec();
        self.consumed += n;
        out
    }
}
