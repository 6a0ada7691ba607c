//! The reports of a TEMPerHUM (TEMPerX firmware), both ways, without I/O: the two
//! queries the driver sends, the reading reply and the firmware name. The layout and
//! what is assumed about it are in [`crate::assumptions`].
//!
//! ```
//! use vinescan_temper::report::{self, Reading};
//!
//! // 24.56 °C, 41.30 %RH.
//! let r = report::parse_reading(&[0x80, 0x80, 0x09, 0x98, 0x10, 0x22, 0x00, 0x00])?;
//! assert_eq!(r, Reading { temperature_c: 24.56, relative_humidity_pct: Some(41.3) });
//! assert!(report::parse_reading(&[0x80, 0x80, 0x09]).is_err()); // short
//! # Ok::<(), vinescan_temper::TemperError>(())
//! ```

use crate::assumptions::{
    word, ABSENT, DATA_MARKER, HUMIDITY_RANGE_PCT, KNOWN_FIRMWARE, REPORT_LEN, SCALE, SIGNEDNESS,
    TEMPERATURE_RANGE_C,
};
use crate::error::{hex, TemperError};

/// The output report asking for the firmware name.
pub const QUERY_FIRMWARE: [u8; REPORT_LEN] = [0x01, 0x86, 0xff, 0x01, 0x00, 0x00, 0x00, 0x00];

/// The output report asking for a reading.
pub const QUERY_READING: [u8; REPORT_LEN] = [0x01, 0x80, 0x33, 0x01, 0x00, 0x00, 0x00, 0x00];

/// Which of the two queries an output report is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Query {
    /// [`QUERY_FIRMWARE`].
    Firmware,
    /// [`QUERY_READING`].
    Reading,
}

impl Query {
    /// The report to send.
    pub fn report(self) -> [u8; REPORT_LEN] {
        match self {
            Query::Firmware => QUERY_FIRMWARE,
            Query::Reading => QUERY_READING,
        }
    }

    /// The query an output report is, if it is one of the two.
    pub fn from_report(report: &[u8]) -> Option<Query> {
        [Query::Firmware, Query::Reading]
            .into_iter()
            .find(|q| q.report() == report)
    }

    /// The query in words, for messages.
    pub fn name(self) -> &'static str {
        match self {
            Query::Firmware => "the firmware query (01 86 ff 01)",
            Query::Reading => "the reading query (01 80 33 01)",
        }
    }
}

/// One reading, as the sensor reports it (no calibration applied).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Air temperature, °C, to 0.01 °C.
    pub temperature_c: f64,
    /// Relative humidity, %, to 0.01 %; `None` when the firmware marks it absent.
    pub relative_humidity_pct: Option<f64>,
}

/// Parses a reading reply: at least 6 bytes (8 on the wire; more are ignored), byte 0
/// [`DATA_MARKER`], temperature in bytes 2–3 and humidity in bytes 4–5, hundredths,
/// high byte first.
///
/// Errors: [`TemperError::BadReport`] for a short report or one without the marker;
/// [`TemperError::SensorAbsent`] for a temperature marked absent;
/// [`TemperError::OutOfRange`] for a value outside the sensor's range.
pub fn parse_reading(report: &[u8]) -> Result<Reading, TemperError> {
    let bad = |reason: String| TemperError::BadReport {
        reason,
        bytes: hex(report),
    };
    let (Some(&marker), Some(t), Some(h)) = (
        report.first(),
        report.get(2..4).and_then(pair),
        report.get(4..6).and_then(pair),
    ) else {
        return Err(bad(format!(
            "{} bytes, a reading needs at least 6",
            report.len()
        )));
    };
    if marker != DATA_MARKER {
        return Err(bad(format!(
            "first byte {marker:02x}, a reading starts with {DATA_MARKER:02x}"
        )));
    }
    if t == ABSENT {
        return Err(TemperError::SensorAbsent {
            quantity: "temperature",
        });
    }
    let temperature_c = f64::from(word(t, SIGNEDNESS)) / SCALE;
    check("temperature", temperature_c, TEMPERATURE_RANGE_C, "°C")?;
    let relative_humidity_pct = if h == ABSENT {
        None
    } else {
        let rh = f64::from(word(h, SIGNEDNESS)) / SCALE;
        check("relative humidity", rh, HUMIDITY_RANGE_PCT, "%")?;
        Some(rh)
    };
    Ok(Reading {
        temperature_c,
        relative_humidity_pct,
    })
}

/// The reply a sensor would send for `reading` (for emulators and round-trip tests):
/// values rounded to hundredths; humidity `None` is sent as absent.
///
/// Errors: [`TemperError::Invalid`] for a value that is not finite or outside the
/// sensor's range (the report could not carry it).
pub fn encode_reading(reading: &Reading) -> Result<[u8; REPORT_LEN], TemperError> {
    let counts = |quantity: &'static str, v: f64, range: (f64, f64), unit: &str| {
        check(quantity, v, range, unit)
            .map_err(|e| TemperError::Invalid(format!("cannot encode: {e}")))?;
        // In range, so within i16 at a scale of 100.
        let c = (v * SCALE).round() as i16;
        Ok::<[u8; 2], TemperError>(c.to_be_bytes())
    };
    let t = counts(
        "temperature",
        reading.temperature_c,
        TEMPERATURE_RANGE_C,
        "°C",
    )?;
    let h = match reading.relative_humidity_pct {
        Some(rh) => counts("relative humidity", rh, HUMIDITY_RANGE_PCT, "%")?,
        None => ABSENT,
    };
    Ok([DATA_MARKER, 0x80, t[0], t[1], h[0], h[1], 0x00, 0x00])
}

/// The firmware name from the reports that answered [`QUERY_FIRMWARE`], concatenated:
/// printable ASCII, trailing spaces and NULs dropped.
///
/// Errors: [`TemperError::BadReport`] when nothing printable is left or a byte is not
/// printable ASCII.
pub fn parse_firmware(reports: &[u8]) -> Result<String, TemperError> {
    let bad = |reason: &str| TemperError::BadReport {
        reason: format!("firmware name {reason}"),
        bytes: hex(reports),
    };
    let end = reports
        .iter()
        .rposition(|&b| b != b' ' && b != 0)
        .map_or(0, |i| i + 1);
    let name = &reports[..end];
    if name.is_empty() {
        return Err(bad("is empty"));
    }
    if !name.iter().all(|b| (0x20..0x7f).contains(b)) {
        return Err(bad("is not printable ASCII"));
    }
    Ok(String::from_utf8_lossy(name).into_owned())
}

/// Whether the firmware's reports have the layout and scale this driver decodes.
pub fn firmware_is_known(name: &str) -> bool {
    KNOWN_FIRMWARE.iter().any(|k| name.starts_with(k))
}

/// The firmware encoded as the sensor sends it: ASCII padded with spaces to whole
/// reports (for emulators).
pub fn encode_firmware(name: &str) -> Vec<[u8; REPORT_LEN]> {
    let bytes = name.as_bytes();
    let n = bytes.len().div_ceil(REPORT_LEN).max(1);
    (0..n)
        .map(|i| {
            let mut r = [b' '; REPORT_LEN];
            for (j, slot) in r.iter_mut().enumerate() {
                if let Some(&b) = bytes.get(i * REPORT_LEN + j) {
                    *slot = b;
                }
            }
            r
        })
        .collect()
}

fn pair(b: &[u8]) -> Option<[u8; 2]> {
    <[u8; 2]>::try_from(b).ok()
}

fn check(
    quantity: &'static str,
    v: f64,
    (lo, hi): (f64, f64),
    unit: &str,
) -> Result<(), TemperError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(TemperError::OutOfRange {
            quantity,
            value: format!("{v} {unit}"),
            range: format!("{lo} to {hi} {unit}"),
        })
    }
}

#[cfg(test)]
#[path = "report_tests.rs"]
mod tests;
