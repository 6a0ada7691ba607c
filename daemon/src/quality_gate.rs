//! The per-recording quality gates of a scan (`[processing.quality]`; the measures are
//! `vinescan_processing::quality`): every acoustic recording is measured as it is taken,
//! before the gantry moves on, and its `vinescan.v1.RecordingQuality` recorded on
//! `/acoustic/quality`.
//!
//! A recording that fails is recorded and its point flagged (in the status, the summary
//! and a warning event); with `recapture = true` it is first discarded and taken once
//! more, and only a second failure is recorded and flagged. The coupling baseline is the
//! scan's first recording.

use vinescan_processing::quality::{self, QualityLimits, QualityReport, Record};
use vinescan_processing::transmit_reference;
use vinescan_protocol::acoustics::speed_of_sound_m_s;
use vinescan_protocol::capture::AcousticFrame;
use vinescan_protocol::config::ProcessingConfig;
use vinescan_protocol::convert::CaptureContext;
use vinescan_protocol::proto::v1;
use vinescan_protocol::waveform::Waveform;

/// The gates of one scan, from its config.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QualityGates {
    /// The thresholds and regions.
    pub limits: QualityLimits,
    /// Whether a failing recording is taken once more.
    pub recapture: bool,
}

impl QualityGates {
    /// The gates of `cfg`, or none when `[processing.quality] enabled = false`. The echo
    /// region is the processing's depth range.
    pub fn from_config(cfg: &ProcessingConfig) -> Option<Self> {
        let q = &cfg.quality;
        q.enabled.then_some(Self {
            limits: QualityLimits {
                max_clipped_fraction: q.max_clipped_fraction,
                min_snr_db: q.min_snr_db,
                dead_channel_ratio: q.dead_channel_ratio,
                max_coupling_change_db: q.max_coupling_change_db,
                coupling_end_mm: q.coupling_end_mm,
                echo_start_mm: cfg.range_min_mm,
                echo_end_mm: cfg.range_max_mm,
                noise_fraction: q.noise_fraction,
            },
            recapture: q.recapture,
        })
    }
}

/// One measured acquisition.
#[derive(Debug, Clone)]
pub struct Verdict {
    /// The measures.
    pub report: QualityReport,
    /// Whether to discard it and take it again.
    pub retake: bool,
}

/// The gates' state over a scan: the transmit reference, the coupling baseline and the
/// counts.
#[derive(Debug)]
pub struct QualityTracker {
    waveform: Waveform,
    /// The reference at the rate it was made for (bits of the rate).
    reference: Option<(u64, Vec<f64>)>,
    baseline_coupling_rms: Option<f64>,
    /// Points with a recorded acquisition that failed.
    pub points_flagged: u64,
    /// Acquisitions discarded and taken again.
    pub recaptured: u64,
}

impl QualityTracker {
    /// The gates' state for a scan firing `waveform`.
    pub fn new(waveform: Waveform) -> Self {
        Self {
            waveform,
            reference: None,
            baseline_coupling_rms: None,
            points_flagged: 0,
            recaptured: 0,
        }
    }

    /// Measures `frame` (attempt 0 or 1) at `temperature_c`.
    pub fn assess(
        &mut self,
        gates: &QualityGates,
        frame: &AcousticFrame,
        temperature_c: f64,
        attempt: u32,
    ) -> Verdict {
        let fs = frame.sample_rate_hz;
        if self
            .reference
            .as_ref()
            .is_none_or(|(bits, _)| *bits != fs.to_bits())
        {
            // The notch is part of the volumes' processing, not of the echo's SNR.
            self.reference = Some((fs.to_bits(), transmit_reference(&self.waveform, fs, false)));
        }
        let reference = self
            .reference
            .as_ref()
            .map_or(&[][..], |(_, r)| r.as_slice());
        let report = quality::assess(
            &Record {
                samples: &frame.samples,
                channels: frame.channel_count,
                n: frame.samples_per_channel,
                fs,
                c_m_s: speed_of_sound_m_s(temperature_c),
                reference,
            },
            &gates.limits,
            self.baseline_coupling_rms,
        );
        if self.baseline_coupling_rms.is_none() && report.coupling_rms > 0.0 {
            self.baseline_coupling_rms = Some(report.coupling_rms);
        }
        let retake = !report.passed() && gates.recapture && attempt == 0;
        if retake {
            self.recaptured += 1;
        }
        Verdict { report, retake }
    }
}

/// The message of one measured acquisition.
pub fn message(
    frame: &AcousticFrame,
    ctx: &CaptureContext,
    index: u32,
    attempt: u32,
    v: &Verdict,
) -> v1::RecordingQuality {
    let r = &v.report;
    v1::RecordingQuality {
        timestamp: Some(frame.acquired_at.to_proto()),
        context: Some(ctx.to_proto()),
        recording_index: index,
        attempt,
        passed: r.passed(),
        recorded: !v.retake,
        clipped_fraction: r.clipped_fraction,
        snr_db: r.snr_db,
        dead_channels: r
            .dead_channels
            .iter()
            .map(|&c| u32::try_from(c).unwrap_or(u32::MAX))
            .collect(),
        coupling_change_db: r.coupling_change_db,
        failures: r.failures.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_protocol::time::Timestamp;

    fn frame(samples: Vec<i16>) -> AcousticFrame {
        AcousticFrame {
            acquired_at: Timestamp(3),
            sample_rate_hz: 225_000.0,
            channel_count: 2,
            samples_per_channel: samples.len() / 2,
            volts_per_count: 1.0,
            samples,
        }
    }

    #[test]
    fn a_failure_is_retaken_once_only_when_asked() {
        let mut cfg = ProcessingConfig::default();
        assert!(QualityGates::from_config(&cfg).is_some());
        cfg.quality.recapture = true;
        let gates = QualityGates::from_config(&cfg).unwrap();
        let dead = frame(vec![0; 2 * 4500]);
        let mut t = QualityTracker::new(crate::engine::waveform_of(
            &vinescan_protocol::config::AcquisitionConfig::default(),
        ));
        let first = t.assess(&gates, &dead, 20.0, 0);
        assert!(!first.report.passed());
        assert!(first.retake);
        let second = t.assess(&gates, &dead, 20.0, 1);
        assert!(!second.retake, "never a third time");
        assert_eq!(t.recaptured, 1);
        cfg.quality.recapture = false;
        let gates = QualityGates::from_config(&cfg).unwrap();
        assert!(!t.assess(&gates, &dead, 20.0, 0).retake);
        cfg.quality.enabled = false;
        assert!(QualityGates::from_config(&cfg).is_none());
    }
}
