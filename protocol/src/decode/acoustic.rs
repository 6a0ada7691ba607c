//! `vinescan.v1.AcousticRecording` and `vinescan.v1.Waveform` back to domain types.

use super::{capture_context, finite, positive, required, samples, timestamp, DecodeError};
use crate::capture::AcousticFrame;
use crate::convert::CaptureContext;
use crate::plan::ScanPlan;
use crate::proto::v1;
use crate::waveform::{Chirp, Waveform, Window};

const RECORDING: &str = "vinescan.v1.AcousticRecording";
const WAVEFORM: &str = "vinescan.v1.Waveform";

/// How far the recorded speed of sound may be from the one its temperature gives, m/s.
const SPEED_OF_SOUND_TOLERANCE_M_S: f64 = 1e-6;

/// One decoded acoustic recording: what [`crate::convert::acoustic_recording`] was given.
#[derive(Debug, Clone, PartialEq)]
pub struct AcousticRecord {
    /// The DAQ's acquisition.
    pub frame: AcousticFrame,
    /// Where it was taken.
    pub context: CaptureContext,
    /// Index of the recording at its point, from 0.
    pub recording_index: u32,
    /// Air temperature read for the point, °C.
    pub temperature_c: f64,
    /// Relative humidity read for the point, percent, when the sensor has it.
    pub relative_humidity_pct: Option<f64>,
    /// Air absorption at the chirp's centre frequency, dB/m (ISO 9613-1).
    pub air_absorption_db_m: f64,
    /// The waveform the DAC fired.
    pub waveform: Waveform,
}

/// Decodes an acoustic recording; `plan` as in [`super::capture_context`].
///
/// Checks the timestamp, the context, the shape against the sample bytes (even count,
/// `channel_count × samples_per_channel` samples), positive rate and scale, that the
/// speed of sound is the one the temperature gives, the humidity's range, that the air
/// absorption is the one temperature and humidity give, and the waveform.
pub fn acoustic_recording(
    m: &v1::AcousticRecording,
    plan: Option<&ScanPlan>,
) -> Result<AcousticRecord, DecodeError> {
    let acquired_at = timestamp(RECORDING, "timestamp", m.timestamp.as_ref())?;
    let context = capture_context(RECORDING, m.context.as_ref(), plan)?;
    let temperature_c = finite(RECORDING, "temperature_c", m.temperature_c)?;
    let expected_c = crate::acoustics::speed_of_sound_m_s(temperature_c);
    if (m.speed_of_sound_m_s - expected_c).abs() > SPEED_OF_SOUND_TOLERANCE_M_S
        || !m.speed_of_sound_m_s.is_finite()
    {
        return Err(DecodeError::invalid(
            RECORDING,
            "speed_of_sound_m_s",
            format!("{expected_c} m/s (from {temperature_c} °C)"),
            m.speed_of_sound_m_s,
        ));
    }
    let frame = AcousticFrame {
        acquired_at,
        sample_rate_hz: positive(RECORDING, "sample_rate_hz", m.sample_rate_hz)?,
        channel_count: count(RECORDING, "channel_count", m.channel_count)?,
        samples_per_channel: count(RECORDING, "samples_per_channel", m.samples_per_channel)?,
        volts_per_count: positive(RECORDING, "volts_per_count", m.volts_per_count)?,
        samples: samples(
            RECORDING,
            "samples",
            &m.samples,
            m.channel_count,
            m.samples_per_channel,
        )?,
    };
    let fired = required(RECORDING, "waveform", m.waveform.as_ref())?;
    let waveform = waveform(fired)?;
    let relative_humidity_pct = match m.relative_humidity_pct {
        Some(h) if h.is_finite() && (0.0..=100.0).contains(&h) => Some(h),
        Some(h) => {
            return Err(DecodeError::invalid(
                RECORDING,
                "relative_humidity_pct",
                "0 to 100 %",
                h,
            ))
        }
        None => None,
    };
    let air = crate::convert::Air {
        temperature_c,
        relative_humidity_pct,
    };
    let expected = air.absorption_db_m(fired);
    let close = (m.air_absorption_db_m - expected).abs() <= 1e-6 * expected.abs().max(1.0);
    if !close {
        return Err(DecodeError::invalid(
            RECORDING,
            "air_absorption_db_m",
            format!("{expected} dB/m (ISO 9613-1 from the temperature and humidity)"),
            m.air_absorption_db_m,
        ));
    }
    Ok(AcousticRecord {
        frame,
        context,
        recording_index: m.recording_index,
        temperature_c,
        relative_humidity_pct,
        air_absorption_db_m: m.air_absorption_db_m,
        waveform,
    })
}

/// Decodes a DAC waveform: shape against sample bytes, positive rate and scale, and the
/// chirp parameters (known window, amplitude in (0, 1], positive frequencies and
/// duration) when present; the chirp's rate is the waveform's.
pub fn waveform(w: &v1::Waveform) -> Result<Waveform, DecodeError> {
    let sample_rate_hz = positive(WAVEFORM, "sample_rate_hz", w.sample_rate_hz)?;
    let chirp = match &w.chirp {
        None => None,
        Some(c) => {
            let amplitude = positive(WAVEFORM, "chirp.amplitude", c.amplitude)?;
            if amplitude > 1.0 {
                return Err(DecodeError::invalid(
                    WAVEFORM,
                    "chirp.amplitude",
                    "a fraction of full scale in (0, 1]",
                    amplitude,
                ));
            }
            Some(Chirp {
                start_hz: positive(WAVEFORM, "chirp.start_hz", c.start_hz)?,
                end_hz: positive(WAVEFORM, "chirp.end_hz", c.end_hz)?,
                duration_s: positive(WAVEFORM, "chirp.duration_s", c.duration_s)?,
                sample_rate_hz,
                window: window(&c.window)?,
                amplitude,
            })
        }
    };
    Ok(Waveform {
        sample_rate_hz,
        channel_count: count(WAVEFORM, "channel_count", w.channel_count)?,
        samples_per_channel: count(WAVEFORM, "samples_per_channel", w.samples_per_channel)?,
        volts_per_count: positive(WAVEFORM, "volts_per_count", w.volts_per_count)?,
        samples: samples(
            WAVEFORM,
            "samples",
            &w.samples,
            w.channel_count,
            w.samples_per_channel,
        )?,
        chirp,
    })
}

fn window(name: &str) -> Result<Window, DecodeError> {
    [Window::Hamming, Window::Hann, Window::Rectangular]
        .into_iter()
        .find(|w| w.name() == name)
        .ok_or_else(|| {
            DecodeError::invalid(
                WAVEFORM,
                "chirp.window",
                "`hamming`, `hann` or `rectangular`",
                format!("`{}`", name.escape_debug()),
            )
        })
}

/// A count of at least one.
fn count(message: &'static str, field: &'static str, n: u32) -> Result<usize, DecodeError> {
    match usize::try_from(n) {
        Ok(n) if n > 0 => Ok(n),
        _ => Err(DecodeError::invalid(message, field, "at least 1", n)),
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_support::{context, plan};
    use super::*;
    use crate::convert;
    use crate::time::Timestamp;
    use bytes::Bytes;
    use prost::Message;

    fn frame() -> AcousticFrame {
        AcousticFrame {
            acquired_at: Timestamp(5_000_000_007),
            sample_rate_hz: 225_000.0,
            channel_count: 2,
            samples_per_channel: 3,
            volts_per_count: 10.0 / 32768.0,
            samples: vec![1, 2, 3, -4, i16::MIN, i16::MAX],
        }
    }

    fn fired() -> Waveform {
        Chirp {
            window: Window::Hann,
            ..Chirp::default()
        }
        .to_waveform(2, 1.0 / 3276.8)
    }

    fn message() -> v1::AcousticRecording {
        convert::acoustic_recording(
            &frame(),
            &context(2),
            3,
            convert::Air {
                temperature_c: 23.5,
                relative_humidity_pct: Some(40.0),
            },
            &convert::waveform(&fired()),
        )
    }

    #[test]
    fn recording_round_trips() {
        let bytes = message().encode_to_vec();
        let m: v1::AcousticRecording = super::super::protobuf(RECORDING, &bytes).unwrap();
        let back = acoustic_recording(&m, Some(&plan())).unwrap();
        assert_eq!(
            back,
            AcousticRecord {
                frame: frame(),
                context: context(2),
                recording_index: 3,
                temperature_c: 23.5,
                relative_humidity_pct: Some(40.0),
                air_absorption_db_m: m.air_absorption_db_m,
                waveform: fired(),
            }
        );
        // ISO 9613-1 at the chirp's centre, from the recorded temperature and humidity.
        let centre = convert::centre_frequency_hz(m.waveform.as_ref().unwrap());
        let expected = crate::acoustics::air_absorption_db_m(centre, 23.5, 40.0);
        assert_eq!(m.air_absorption_db_m, expected);
        assert!(expected > 0.5 && expected < 5.0, "{expected} dB/m");
    }

    #[test]
    fn an_absorption_or_humidity_that_cannot_be_is_refused() {
        let mut m = message();
        m.air_absorption_db_m *= 2.0;
        let e = acoustic_recording(&m, None).unwrap_err();
        assert!(e.to_string().contains("air_absorption_db_m"), "{e}");
        let mut m = message();
        m.relative_humidity_pct = Some(140.0);
        let e = acoustic_recording(&m, None).unwrap_err();
        assert!(e.to_string().contains("relative_humidity_pct"), "{e}");
    }

    #[test]
    fn waveform_round_trips_with_and_without_chirp() {
        let w = fired();
        assert_eq!(waveform(&convert::waveform(&w)).unwrap(), w);
        let plain = Waveform {
            chirp: None,
            ..w.clone()
        };
        assert_eq!(waveform(&convert::waveform(&plain)).unwrap(), plain);
    }

    #[test]
    fn odd_byte_counts_and_shape_mismatches_are_refused() {
        let mut m = message();
        m.samples = Bytes::from_static(&[1, 2, 3]);
        let e = acoustic_recording(&m, None).unwrap_err();
        assert_eq!(
            e.to_string(),
            "vinescan.v1.AcousticRecording.samples: expected an even number of bytes \
             (i16 little-endian), got 3 bytes"
        );
        let mut m = message();
        m.samples_per_channel = 4;
        let e = acoustic_recording(&m, None).unwrap_err();
        assert_eq!(
            e,
            DecodeError::Invalid {
                message: RECORDING,
                field: "samples",
                expected: "2 channels × 4 samples = 8 samples".into(),
                got: "6 samples".into(),
            }
        );
        let mut m = message();
        m.channel_count = 0;
        m.samples = Bytes::new();
        assert!(acoustic_recording(&m, None)
            .unwrap_err()
            .to_string()
            .contains("channel_count: expected at least 1"));
        let mut m = message();
        if let Some(w) = m.waveform.as_mut() {
            w.samples = Bytes::from_static(&[0, 0]);
        }
        let e = acoustic_recording(&m, None).unwrap_err();
        assert!(
            e.to_string().starts_with("vinescan.v1.Waveform.samples"),
            "{e}"
        );
    }

    #[test]
    fn missing_parts_and_bad_numbers_are_refused() {
        let mut m = message();
        m.context = None;
        assert_eq!(
            acoustic_recording(&m, None),
            Err(DecodeError::Missing {
                message: RECORDING,
                field: "context"
            })
        );
        let mut m = message();
        m.waveform = None;
        assert!(acoustic_recording(&m, None).is_err());
        let mut m = message();
        m.timestamp = None;
        assert!(acoustic_recording(&m, None).is_err());
        let mut m = message();
        m.sample_rate_hz = f64::NAN;
        assert!(acoustic_recording(&m, None).is_err());
        let mut m = message();
        m.speed_of_sound_m_s = 343.0;
        let e = acoustic_recording(&m, None).unwrap_err();
        assert!(e.to_string().contains("speed_of_sound_m_s"), "{e}");
        let mut m = message();
        if let Some(c) = m.waveform.as_mut().and_then(|w| w.chirp.as_mut()) {
            c.window = "kaiser".into();
        }
        let e = acoustic_recording(&m, None).unwrap_err();
        assert!(e.to_string().contains("`kaiser`"), "{e}");
    }
}
