//! Matching the configured `controls` to the device's own, by name.

use crate::device::ControlInfo;
use crate::error::V4l2Error;
use std::collections::BTreeMap;
use std::path::Path;

/// Well-known keys and the (normalised) device control names they stand for: the UVC
/// names of the kernel's `uvcvideo` (old and new spelling) and RealSense's.
pub const WELL_KNOWN: [(&str, &[&str]); 2] = [
    (
        "exposure",
        &[
            "exposure",
            "exposure_absolute",
            "exposure_time_absolute",
            "exposure_time",
        ],
    ),
    ("laser_power", &["laser_power", "laser_power_level"]),
];

/// A name in lower case with every run of other characters than letters and digits
/// made one `_`, trimmed: `Exposure (Absolute)` → `exposure_absolute`.
pub fn normalise(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    for c in name.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c.to_ascii_lowercase());
        } else if !out.ends_with('_') && !out.is_empty() {
            out.push('_');
        }
    }
    while out.ends_with('_') {
        out.pop();
    }
    out
}

/// The device control a configured name means: the one whose normalised name equals
/// the key's, else, for a well-known key, the first of its aliases the device has.
fn find(key: &str, device: &[ControlInfo]) -> Option<usize> {
    let want = normalise(key);
    let names: Vec<String> = device.iter().map(|c| normalise(&c.name)).collect();
    if let Some(i) = names.iter().position(|n| *n == want) {
        return Some(i);
    }
    let (_, aliases) = WELL_KNOWN.iter().find(|(k, _)| *k == want)?;
    aliases
        .iter()
        .find_map(|a| names.iter().position(|n| n == a))
}

/// The (index, value) pairs to set for `wanted`, checked against each control's range
/// and step. A name the device lacks is an error listing the controls it has.
pub fn resolve(
    path: &Path,
    wanted: &BTreeMap<String, i64>,
    device: &[ControlInfo],
) -> Result<Vec<(usize, i32)>, V4l2Error> {
    let mut out = Vec::with_capacity(wanted.len());
    for (name, &value) in wanted {
        let Some(i) = find(name, device) else {
            return Err(V4l2Error::UnknownControl {
                path: path.display().to_string(),
                name: name.clone(),
                available: device
                    .iter()
                    .map(|c| c.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            });
        };
        let c = &device[i];
        let out_of_range = || V4l2Error::ControlOutOfRange {
            path: path.display().to_string(),
            name: name.clone(),
            control: c.name.clone(),
            value,
            min: c.min,
            max: c.max,
            step: c.step,
        };
        if c.read_only {
            return Err(V4l2Error::ControlReadOnly {
                path: path.display().to_string(),
                name: name.clone(),
                control: c.name.clone(),
            });
        }
        let v = i32::try_from(value).map_err(|_| out_of_range())?;
        if v < c.min || v > c.max {
            return Err(out_of_range());
        }
        if c.step > 1 && (i64::from(v) - i64::from(c.min)) % i64::from(c.step) != 0 {
            return Err(out_of_range());
        }
        out.push((i, v));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ctl(name: &str, min: i32, max: i32, step: i32) -> ControlInfo {
        ControlInfo {
            name: name.into(),
            min,
            max,
            step,
            default: min,
            read_only: false,
        }
    }

    fn device() -> Vec<ControlInfo> {
        vec![
            ctl("Gain", 16, 248, 1),
            ctl("Exposure Time, Absolute", 1, 1660, 1),
            ctl("Laser Power", 0, 360, 30),
            ControlInfo {
                read_only: true,
                ..ctl("Frame Rate", 6, 90, 1)
            },
        ]
    }

    fn want(pairs: &[(&str, i64)]) -> BTreeMap<String, i64> {
        pairs.iter().map(|(k, v)| ((*k).to_owned(), *v)).collect()
    }

    #[test]
    fn names_are_compared_without_case_and_punctuation() {
        assert_eq!(normalise("Exposure (Absolute)"), "exposure_absolute");
        assert_eq!(
            normalise("  White Balance, Automatic "),
            "white_balance_automatic"
        );
        assert_eq!(normalise("--"), "");
    }

    #[test]
    fn well_known_keys_and_device_names_find_their_control() {
        let p = Path::new("/dev/video0");
        let got = resolve(
            p,
            &want(&[("exposure", 800), ("laser_power", 150), ("GAIN", 20)]),
            &device(),
        )
        .unwrap();
        // BTreeMap order: GAIN, exposure, laser_power.
        assert_eq!(got, vec![(0, 20), (1, 800), (2, 150)]);
        let got = resolve(p, &want(&[("exposure_time_absolute", 5)]), &device()).unwrap();
        assert_eq!(got, vec![(1, 5)]);
    }

    #[test]
    fn an_unknown_control_lists_the_device_s() {
        let e = resolve(
            Path::new("/dev/video4"),
            &want(&[("brightness", 1)]),
            &device(),
        )
        .unwrap_err();
        let m = e.to_string();
        assert!(m.contains("/dev/video4") && m.contains("brightness"), "{m}");
        assert!(
            m.contains("Gain, Exposure Time, Absolute, Laser Power"),
            "{m}"
        );
    }

    #[test]
    fn values_outside_range_or_step_and_read_only_controls_are_refused() {
        let p = Path::new("/dev/video0");
        for (k, v) in [
            ("gain", 15),
            ("gain", 249),
            ("laser_power", 31),
            ("laser_power", 390),
            ("gain", i64::from(i32::MAX) + 1),
        ] {
            let e = resolve(p, &want(&[(k, v)]), &device()).unwrap_err();
            assert!(
                matches!(e, V4l2Error::ControlOutOfRange { .. }),
                "{k}={v}: {e}"
            );
            assert!(e.to_string().contains(&v.to_string()), "{e}");
        }
        let e = resolve(p, &want(&[("frame_rate", 30)]), &device()).unwrap_err();
        assert!(matches!(e, V4l2Error::ControlReadOnly { .. }), "{e}");
    }
}
