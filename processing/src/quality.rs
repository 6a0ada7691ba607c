//! Per-recording quality gates (issue "acoustic imaging": clipping, the echo region's
//! SNR, a dead channel, a direct coupling that changed), cheap enough to run on every
//! recording before the gantry moves on.
//!
//! All measures are on the raw counts, channel by channel, over regions of the record
//! given by range at the speed of sound:
//!
//! - **Clipping**: the fraction of samples at the converter's full scale (−32768 or
//!   32767).
//! - **Coupling**: the RMS of the mean of the channels over the direct-coupling region,
//!   the first `coupling_end_mm` of range (thesis: coupling blinds ≈ 500 mm). Its
//!   change against the scan's first recording, in dB, tells a knocked or loosened array
//!   (the coupling depends only on the array's own geometry).
//! - **SNR**: the channels' mean correlated with the transmit reference (the pipeline's
//!   matched filter, so the chirp's compression gain counts as it does in the volumes;
//!   raw echoes sit at or below the noise), its RMS over the echo region
//!   `[echo_start_mm, echo_end_mm]` against its RMS over the noise region, the record's
//!   last `noise_fraction` (less the reference's length), in dB. Assumption: the
//!   record's tail holds no echoes worth counting (at 20 ms, 225 kHz its last 20 % is
//!   beyond 2.7 m, past the gantry's scene). Only the lags of the two regions are
//!   computed (≈ 0.7 M multiply-adds for a default recording).
//! - **Dead channel**: a channel whose RMS over the whole record is below
//!   `dead_channel_ratio` of the channels' median RMS (a broken microphone ring or
//!   cable), or constant.

/// Thresholds of the gates (the config's `[processing.quality]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QualityLimits {
    /// Most clipped samples, a fraction of the record.
    pub max_clipped_fraction: f64,
    /// Lowest echo-region SNR, dB; `None` measures it without gating.
    pub min_snr_db: Option<f64>,
    /// A channel below this fraction of the median channel RMS is dead.
    pub dead_channel_ratio: f64,
    /// Largest change of the coupling level against the scan's first recording, dB.
    pub max_coupling_change_db: f64,
    /// End of the direct-coupling region, mm of range.
    pub coupling_end_mm: f64,
    /// Start of the echo region, mm.
    pub echo_start_mm: f64,
    /// End of the echo region, mm.
    pub echo_end_mm: f64,
    /// The record's tail used as the noise floor, a fraction in (0, 0.5].
    pub noise_fraction: f64,
}

/// One recording's measures and the gates it failed.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct QualityReport {
    /// Clipped samples, fraction of the record.
    pub clipped_fraction: f64,
    /// Echo-region SNR, dB (infinite for a silent noise region).
    pub snr_db: f64,
    /// Channels (from 0) that are dead.
    pub dead_channels: Vec<usize>,
    /// RMS of the coupling region, counts.
    pub coupling_rms: f64,
    /// Change of the coupling against the baseline, dB (0 without one).
    pub coupling_change_db: f64,
    /// What failed, in words; empty when the recording passed.
    pub failures: Vec<String>,
}

impl QualityReport {
    /// Whether every gate passed.
    pub fn passed(&self) -> bool {
        self.failures.is_empty()
    }
}

fn rms(x: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = x.fold((0.0, 0usize), |(s, n), v| (s + v * v, n + 1));
    if n == 0 {
        0.0
    } else {
        (s / n as f64).sqrt()
    }
}

fn db(ratio: f64) -> f64 {
    20.0 * ratio.log10()
}

/// The record being measured: `channels × n` channel-major counts at `fs` Hz, sound
/// at `c_m_s`, and the transmit reference at `fs` to correlate with.
#[derive(Debug, Clone, Copy)]
pub struct Record<'a> {
    /// Counts, channel-major.
    pub samples: &'a [i16],
    /// Channels.
    pub channels: usize,
    /// Samples per channel.
    pub n: usize,
    /// Sample rate, Hz.
    pub fs: f64,
    /// Speed of sound, m/s.
    pub c_m_s: f64,
    /// The transmit reference (`crate::transmit_reference`).
    pub reference: &'a [f64],
}

/// Measures one recording against `limits`; `baseline_coupling_rms` is the scan's first
/// recording's [`QualityReport::coupling_rms`], if there is one yet.
pub fn assess(
    rec: &Record<'_>,
    limits: &QualityLimits,
    baseline_coupling_rms: Option<f64>,
) -> QualityReport {
    let Record {
        samples,
        channels,
        n,
        fs,
        c_m_s,
        reference,
    } = *rec;
    let mut r = QualityReport::default();
    if channels == 0 || n == 0 || samples.len() != channels * n {
        r.failures.push(format!(
            "{} samples do not make {channels} channels × {n}",
            samples.len()
        ));
        return r;
    }
    let at = |mm: f64| -> usize {
        let k = (2.0 * mm / 1000.0 / c_m_s * fs).round();
        if k.is_finite() && k > 0.0 {
            (k as usize).min(n)
        } else {
            0
        }
    };
    let clipped = samples
        .iter()
        .filter(|&&s| s == i16::MIN || s == i16::MAX)
        .count();
    r.clipped_fraction = clipped as f64 / samples.len() as f64;
    if r.clipped_fraction > limits.max_clipped_fraction {
        r.failures.push(format!(
            "{:.2} % of the samples are clipped (at most {:.2} %)",
            100.0 * r.clipped_fraction,
            100.0 * limits.max_clipped_fraction
        ));
    }
    let channel = |c: usize| &samples[c * n..(c + 1) * n];
    let mean_at = |k: usize| -> f64 {
        (0..channels).map(|c| f64::from(channel(c)[k])).sum::<f64>() / channels as f64
    };
    r.coupling_rms = rms((0..at(limits.coupling_end_mm)).map(mean_at));
    if let Some(base) = baseline_coupling_rms.filter(|b| *b > 0.0) {
        r.coupling_change_db = if r.coupling_rms > 0.0 {
            db(r.coupling_rms / base)
        } else {
            f64::NEG_INFINITY
        };
        if r.coupling_change_db.abs() > limits.max_coupling_change_db {
            r.failures.push(format!(
                "the direct coupling changed by {:+.1} dB since the scan's first recording (at most ±{:.1} dB): was the array knocked?",
                r.coupling_change_db, limits.max_coupling_change_db
            ));
        }
    }
    let noise_from = n - ((n as f64 * limits.noise_fraction) as usize).clamp(1, n / 2);
    let noise_to = n.saturating_sub(reference.len()).max(noise_from + 1).min(n);
    let (e0, e1) = (
        at(limits.echo_start_mm),
        at(limits.echo_end_mm).min(noise_from),
    );
    let mean: Vec<f64> = (0..n).map(mean_at).collect();
    let correlated =
        |lag: usize| -> f64 { mean[lag..].iter().zip(reference).map(|(a, b)| a * b).sum() };
    let echo = rms((e0..e1.max(e0)).map(correlated));
    let noise = rms((noise_from..noise_to).map(correlated));
    r.snr_db = if noise > 0.0 {
        db(echo / noise)
    } else if echo > 0.0 {
        f64::INFINITY
    } else {
        f64::NEG_INFINITY
    };
    if let Some(min) = limits.min_snr_db.filter(|m| r.snr_db < *m) {
        r.failures.push(format!(
            "the echo region ({:.0}–{:.0} mm) is {:.1} dB over the noise floor (at least {min:.1} dB)",
            limits.echo_start_mm, limits.echo_end_mm, r.snr_db
        ));
    }
    let levels: Vec<f64> = (0..channels)
        .map(|c| {
            let ch = channel(c);
            let m = ch.iter().map(|&s| f64::from(s)).sum::<f64>() / n as f64;
            rms(ch.iter().map(|&s| f64::from(s) - m))
        })
        .collect();
    let mut sorted = levels.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    r.dead_channels = levels
        .iter()
        .enumerate()
        .filter(|(_, &l)| l == 0.0 || l < limits.dead_channel_ratio * median)
        .map(|(c, _)| c)
        .collect();
    if !r.dead_channels.is_empty() {
        r.failures.push(format!(
            "dead channel{} {} (RMS below {:.0} % of the channels' median)",
            if r.dead_channels.len() > 1 { "s" } else { "" },
            r.dead_channels
                .iter()
                .map(|c| c.to_string())
                .collect::<Vec<_>>()
                .join(", "),
            100.0 * limits.dead_channel_ratio
        ));
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    const FS: f64 = 225_000.0;
    const C: f64 = 343.0;
    const N: usize = 4500;
    const CH: usize = 4;

    fn limits() -> QualityLimits {
        QualityLimits {
            max_clipped_fraction: 0.001,
            min_snr_db: Some(6.0),
            dead_channel_ratio: 0.05,
            max_coupling_change_db: 6.0,
            coupling_end_mm: 500.0,
            echo_start_mm: 500.0,
            echo_end_mm: 1400.0,
            noise_fraction: 0.2,
        }
    }

    fn sample_of(mm: f64) -> usize {
        (2.0 * mm / 1000.0 / C * FS) as usize
    }

    /// A 45–60 kHz, 1.5 ms chirp at the ADC rate.
    fn reference() -> Vec<f64> {
        let m = (0.0015 * FS) as usize;
        (0..m)
            .map(|k| {
                let t = k as f64 / FS;
                let f = 45_000.0 * t + 0.5 * 15_000.0 / 0.0015 * t * t;
                (2.0 * std::f64::consts::PI * f).sin()
            })
            .collect()
    }

    /// Noise of ±`noise` counts everywhere, a 40 kHz burst of `coupling` counts over
    /// the first 300 mm and the chirp's echo of `echo` counts from 1000 mm, on every
    /// channel.
    fn record(noise: i16, coupling: f64, echo: f64) -> Vec<i16> {
        let h = reference();
        let mut seed = 1u32;
        let mut v = Vec::with_capacity(CH * N);
        for _ in 0..CH {
            for k in 0..N {
                seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                let rnd = f64::from((seed >> 16) as u16) / 65535.0 - 0.5;
                let mut x = 2.0 * rnd * f64::from(noise);
                if k < sample_of(300.0) {
                    x += coupling * (2.0 * std::f64::consts::PI * 40_000.0 * k as f64 / FS).sin();
                }
                if let Some(e) = k.checked_sub(sample_of(1000.0)).and_then(|j| h.get(j)) {
                    x += echo * e;
                }
                v.push(x.round().clamp(-32768.0, 32767.0) as i16);
            }
        }
        v
    }

    fn measure(v: &[i16], baseline: Option<f64>) -> QualityReport {
        let h = reference();
        let rec = Record {
            samples: v,
            channels: CH,
            n: N,
            fs: FS,
            c_m_s: C,
            reference: &h,
        };
        assess(&rec, &limits(), baseline)
    }

    #[test]
    fn an_echo_within_the_raw_noise_passes_after_correlation() {
        // The echo's amplitude is below the noise's peaks (±500 counts): the chirp's
        // compression lifts it over the floor.
        let r = measure(&record(500, 2000.0, 300.0), None);
        assert!(r.passed(), "{:?}", r.failures);
        assert!(r.snr_db > 6.0, "{}", r.snr_db);
        assert_eq!(r.clipped_fraction, 0.0);
        assert!(r.coupling_rms > 1000.0);
    }

    #[test]
    fn clipping_is_caught() {
        let r = measure(&record(50, 2000.0, 40_000.0), None);
        assert!(r.clipped_fraction > 0.001);
        assert!(
            r.failures.iter().any(|f| f.contains("clipped")),
            "{:?}",
            r.failures
        );
    }

    #[test]
    fn no_echo_fails_the_snr_gate() {
        let r = measure(&record(500, 2000.0, 0.0), None);
        assert!(r.snr_db.abs() < 3.0, "{}", r.snr_db);
        assert!(
            r.failures.iter().any(|f| f.contains("noise floor")),
            "{:?}",
            r.failures
        );
    }

    #[test]
    fn a_silent_channel_is_dead() {
        let mut v = record(50, 2000.0, 1000.0);
        v[2 * N..3 * N].fill(0);
        let r = measure(&v, None);
        assert_eq!(r.dead_channels, vec![2]);
        assert!(
            r.failures.iter().any(|f| f.contains("dead channel 2")),
            "{:?}",
            r.failures
        );
    }

    #[test]
    fn a_changed_coupling_says_the_array_was_knocked() {
        let base = measure(&record(50, 2000.0, 1000.0), None).coupling_rms;
        let same = measure(&record(50, 2000.0, 1000.0), Some(base));
        assert!(
            same.coupling_change_db.abs() < 0.1,
            "{}",
            same.coupling_change_db
        );
        assert!(same.passed(), "{:?}", same.failures);
        let knocked = measure(&record(50, 500.0, 1000.0), Some(base));
        assert!(
            (knocked.coupling_change_db + 12.0).abs() < 1.0,
            "{}",
            knocked.coupling_change_db
        );
        assert!(
            knocked.failures.iter().any(|f| f.contains("knocked")),
            "{:?}",
            knocked.failures
        );
    }

    #[test]
    fn a_malformed_record_is_a_failure_not_a_panic() {
        let h = reference();
        for (samples, channels, n) in [(&[0i16; 10][..], CH, N), (&[][..], 0, 0)] {
            let rec = Record {
                samples,
                channels,
                n,
                fs: FS,
                c_m_s: C,
                reference: &h,
            };
            assert!(!assess(&rec, &limits(), None).passed());
        }
    }
}
