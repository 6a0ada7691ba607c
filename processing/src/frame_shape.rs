//! The shape every recording of a scan must share with the scan's first before the
//! pipeline may average them: channels, samples per channel, sample rate and scale.
//! The live processing and `vinescan process` check a point with the same words.

use vinescan_protocol::capture::AcousticFrame;

/// The shape of one recording; a scan's first one sets it for the rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameShape {
    /// ADC sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Channels recorded.
    pub channel_count: usize,
    /// Samples per channel.
    pub samples_per_channel: usize,
    /// Volts per ADC count.
    pub volts_per_count: f64,
}

impl FrameShape {
    /// The shape of `f`.
    pub fn of(f: &AcousticFrame) -> Self {
        Self {
            sample_rate_hz: f.sample_rate_hz,
            channel_count: f.channel_count,
            samples_per_channel: f.samples_per_channel,
            volts_per_count: f.volts_per_count,
        }
    }

    /// Why recording `index`, `f`, does not fit this shape (or holds another number of
    /// samples than its own shape says), naming the recording; `None` when it fits.
    /// Rates and scales must be equal to the bit.
    pub fn mismatch(&self, index: u32, f: &AcousticFrame) -> Option<String> {
        if f.samples.len() != f.channel_count * f.samples_per_channel {
            return Some(format!(
                "recording {index}: {} samples for {} × {}",
                f.samples.len(),
                f.channel_count,
                f.samples_per_channel
            ));
        }
        let other = Self::of(f);
        if (other.channel_count, other.samples_per_channel)
            != (self.channel_count, self.samples_per_channel)
        {
            return Some(format!(
                "recording {index}: {} channels × {} samples, the scan's first has {} × {}",
                other.channel_count,
                other.samples_per_channel,
                self.channel_count,
                self.samples_per_channel
            ));
        }
        if other.sample_rate_hz.to_bits() != self.sample_rate_hz.to_bits() {
            return Some(format!(
                "recording {index}: {} Hz, the scan's first {} Hz",
                other.sample_rate_hz, self.sample_rate_hz
            ));
        }
        if other.volts_per_count.to_bits() != self.volts_per_count.to_bits() {
            return Some(format!(
                "recording {index}: {} V per count, the scan's first {}",
                other.volts_per_count, self.volts_per_count
            ));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_protocol::time::Timestamp;

    fn frame(channels: usize, samples: usize, rate: f64, scale: f64) -> AcousticFrame {
        AcousticFrame {
            acquired_at: Timestamp(0),
            sample_rate_hz: rate,
            channel_count: channels,
            samples_per_channel: samples,
            volts_per_count: scale,
            samples: vec![0; channels * samples],
        }
    }

    #[test]
    fn each_difference_is_named_and_a_matching_frame_passes() {
        let first = frame(12, 100, 225e3, 1e-3);
        let shape = FrameShape::of(&first);
        assert_eq!(shape.mismatch(0, &first), None);
        let mut short = first.clone();
        short.samples.pop();
        let said = |f: &AcousticFrame| shape.mismatch(3, f).unwrap_or_default();
        assert_eq!(said(&short), "recording 3: 1199 samples for 12 × 100");
        assert!(said(&frame(11, 100, 225e3, 1e-3)).contains("11 channels × 100 samples"));
        assert!(said(&frame(12, 100, 200e3, 1e-3)).contains("200000 Hz"));
        assert!(said(&frame(12, 100, 225e3, 2e-3)).contains("0.002 V per count"));
    }
}
