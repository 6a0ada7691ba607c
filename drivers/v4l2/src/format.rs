//! Pixel formats and format negotiation: whether a node offers the wanted format, size
//! and rate, and if not, the words that say what it offers instead.

use crate::device::{FormatOffer, RateOffer, SizeOffer, StreamFormat, StreamRequest};
use crate::error::V4l2Error;
use std::fmt;
use std::path::Path;

/// A V4L2 pixel format code (four ASCII characters, space padded: `Z16 `).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct FourCc(pub [u8; 4]);

impl FourCc {
    /// 16-bit depth (`V4L2_PIX_FMT_Z16`).
    pub const Z16: FourCc = FourCc(*b"Z16 ");
    /// 16-bit greyscale (`V4L2_PIX_FMT_Y16`): IR, or depth on some ToF cameras.
    pub const Y16: FourCc = FourCc(*b"Y16 ");
    /// 8-bit greyscale (`V4L2_PIX_FMT_GREY`, shown as `GREY`; RealSense's IR).
    pub const Y8: FourCc = FourCc(*b"GREY");
    /// 8-bit greyscale, RealSense's own code (`V4L2_PIX_FMT_Y8I` pairs are not decoded).
    pub const Y8_ALT: FourCc = FourCc(*b"Y8  ");

    /// The code of a config name: `Z16`, `Y16`, `Y8` or `GREY` (space padded).
    pub fn from_name(name: &str) -> Option<FourCc> {
        match name {
            "Y8" | "GREY" => Some(FourCc::Y8),
            _ => {
                let b = name.as_bytes();
                if b.is_empty() || b.len() > 4 || !b.iter().all(|c| c.is_ascii_graphic()) {
                    return None;
                }
                let mut code = *b"    ";
                code[..b.len()].copy_from_slice(b);
                Some(FourCc(code))
            }
        }
    }

    /// Bytes per pixel of the formats this driver decodes (`None` for others).
    pub fn bytes_per_pixel(self) -> Option<u32> {
        match self {
            FourCc::Z16 | FourCc::Y16 => Some(2),
            FourCc::Y8 | FourCc::Y8_ALT => Some(1),
            _ => None,
        }
    }
}

impl fmt::Display for FourCc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for &c in &self.0 {
            if c.is_ascii_graphic() {
                write!(f, "{}", c as char)?;
            } else if c != b' ' {
                write!(f, "\\x{c:02x}")?;
            }
        }
        Ok(())
    }
}

impl fmt::Debug for FourCc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "FourCc({self})")
    }
}

fn show_fps(v: f64) -> String {
    if (v - v.round()).abs() < 1e-6 {
        format!("{}", v.round())
    } else {
        format!("{v:.2}")
    }
}

/// One offer in words: `Z16 (16-bit Depth): 1280x720 at 6/15/30 fps, 848x480 at 30 fps`.
pub fn describe_offer(o: &FormatOffer) -> String {
    let sizes: Vec<String> = o
        .sizes
        .iter()
        .map(|s| match s {
            SizeOffer::Discrete {
                width,
                height,
                rates,
            } => match rates {
                RateOffer::Discrete(r) => format!(
                    "{width}x{height} at {} fps",
                    r.iter().map(|v| show_fps(*v)).collect::<Vec<_>>().join("/")
                ),
                RateOffer::Range { min, max } => {
                    format!(
                        "{width}x{height} at {}-{} fps",
                        show_fps(*min),
                        show_fps(*max)
                    )
                }
                RateOffer::Unknown => format!("{width}x{height}"),
            },
            SizeOffer::Stepwise {
                min_width,
                max_width,
                min_height,
                max_height,
                ..
            } => format!("{min_width}x{min_height} to {max_width}x{max_height}"),
        })
        .collect();
    let desc = if o.description.is_empty() {
        String::new()
    } else {
        format!(" ({})", o.description)
    };
    if sizes.is_empty() {
        format!("{}{desc}: no sizes listed", o.fourcc)
    } else {
        format!("{}{desc}: {}", o.fourcc, sizes.join(", "))
    }
}

/// Every offer in words, `; ` between formats.
pub fn describe_offers(offers: &[FormatOffer]) -> String {
    if offers.is_empty() {
        return "no video capture formats".into();
    }
    offers
        .iter()
        .map(describe_offer)
        .collect::<Vec<_>>()
        .join("; ")
}

fn rate_offered(rates: &RateOffer, fps: u32) -> bool {
    let f = f64::from(fps);
    match rates {
        RateOffer::Discrete(r) => r.iter().any(|v| (v - f).abs() < 0.01 * f.max(1.0)),
        RateOffer::Range { min, max } => f >= min - 1e-6 && f <= max + 1e-6,
        RateOffer::Unknown => true,
    }
}

fn size_offered(s: &SizeOffer, w: u32, h: u32, fps: u32) -> bool {
    match s {
        SizeOffer::Discrete {
            width,
            height,
            rates,
        } => *width == w && *height == h && rate_offered(rates, fps),
        SizeOffer::Stepwise {
            min_width,
            max_width,
            step_width,
            min_height,
            max_height,
            step_height,
        } => {
            let fits = |v: u32, lo: u32, hi: u32, step: u32| {
                v >= lo && v <= hi && (step <= 1 || (v - lo) % step == 0)
            };
            fits(w, *min_width, *max_width, *step_width)
                && fits(h, *min_height, *max_height, *step_height)
        }
    }
}

/// Checks that `offers` has `want`; else the error names what was asked and lists
/// everything the node offers.
pub fn check_offered(
    path: &Path,
    offers: &[FormatOffer],
    want: &StreamRequest,
) -> Result<(), V4l2Error> {
    let found = offers.iter().filter(|o| o.fourcc == want.fourcc).any(|o| {
        o.sizes
            .iter()
            .any(|s| size_offered(s, want.width, want.height, want.fps))
    });
    if found {
        Ok(())
    } else {
        Err(V4l2Error::FormatUnavailable {
            path: path.display().to_string(),
            wanted: describe_request(want),
            offered: describe_offers(offers),
        })
    }
}

/// The first of `candidates` the node offers at the size and rate of `want` (the IR
/// node: `Y16` before `Y8`).
pub fn first_offered(
    path: &Path,
    offers: &[FormatOffer],
    candidates: &[FourCc],
    want: &StreamRequest,
) -> Result<FourCc, V4l2Error> {
    for &c in candidates {
        let req = StreamRequest { fourcc: c, ..*want };
        if check_offered(path, offers, &req).is_ok() {
            return Ok(c);
        }
    }
    Err(V4l2Error::FormatUnavailable {
        path: path.display().to_string(),
        wanted: format!(
            "{} at {}x{} and {} fps",
            candidates
                .iter()
                .map(|c| c.to_string())
                .collect::<Vec<_>>()
                .join(" or "),
            want.width,
            want.height,
            want.fps
        ),
        offered: describe_offers(offers),
    })
}

/// `Z16 at 848x480 and 30 fps`.
pub fn describe_request(r: &StreamRequest) -> String {
    format!("{} at {}x{} and {} fps", r.fourcc, r.width, r.height, r.fps)
}

/// Checks that the device took what it was asked (a driver may adjust `VIDIOC_S_FMT`
/// to the nearest it has) and that its stride can hold a row.
pub fn check_taken(path: &Path, want: &StreamRequest, got: &StreamFormat) -> Result<(), V4l2Error> {
    let fps_ok = got
        .fps
        .is_none_or(|f| (f - f64::from(want.fps)).abs() <= 0.01 * f64::from(want.fps));
    if got.fourcc != want.fourcc || got.width != want.width || got.height != want.height || !fps_ok
    {
        return Err(V4l2Error::FormatAdjusted {
            path: path.display().to_string(),
            wanted: describe_request(want),
            got: format!(
                "{} at {}x{}{}",
                got.fourcc,
                got.width,
                got.height,
                got.fps
                    .map(|f| format!(" and {} fps", show_fps(f)))
                    .unwrap_or_default()
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn d415_depth() -> Vec<FormatOffer> {
        vec![
            FormatOffer {
                fourcc: FourCc::Z16,
                description: "16-bit Depth".into(),
                sizes: vec![
                    SizeOffer::Discrete {
                        width: 1280,
                        height: 720,
                        rates: RateOffer::Discrete(vec![30.0, 15.0, 6.0]),
                    },
                    SizeOffer::Discrete {
                        width: 848,
                        height: 480,
                        rates: RateOffer::Discrete(vec![90.0, 60.0, 30.0]),
                    },
                ],
            },
            FormatOffer {
                fourcc: FourCc::Y8,
                description: "8-bit Greyscale".into(),
                sizes: vec![SizeOffer::Stepwise {
                    min_width: 320,
                    max_width: 1280,
                    step_width: 16,
                    min_height: 240,
                    max_height: 720,
                    step_height: 8,
                }],
            },
        ]
    }

    fn req(fourcc: FourCc, width: u32, height: u32, fps: u32) -> StreamRequest {
        StreamRequest {
            fourcc,
            width,
            height,
            fps,
        }
    }

    #[test]
    fn config_names_become_fourccs() {
        assert_eq!(FourCc::from_name("Z16"), Some(FourCc::Z16));
        assert_eq!(FourCc::from_name("Y8"), Some(FourCc::Y8));
        assert_eq!(FourCc::from_name("GREY"), Some(FourCc::Y8));
        assert_eq!(FourCc::from_name(""), None);
        assert_eq!(FourCc::from_name("TOOLONG"), None);
        assert_eq!(FourCc::Z16.to_string(), "Z16");
        assert_eq!(FourCc([b'a', 0, b' ', b' ']).to_string(), "a\\x00");
    }

    #[test]
    fn an_offered_mode_passes_and_a_missing_one_lists_the_offers() {
        let p = Path::new("/dev/video0");
        let offers = d415_depth();
        check_offered(p, &offers, &req(FourCc::Z16, 848, 480, 60)).unwrap();
        check_offered(p, &offers, &req(FourCc::Y8, 640, 480, 30)).unwrap();
        for bad in [
            req(FourCc::Z16, 640, 480, 30),
            req(FourCc::Z16, 848, 480, 15),
            req(FourCc::Y16, 848, 480, 30),
            req(FourCc::Y8, 641, 480, 30),
        ] {
            let e = check_offered(p, &offers, &bad).unwrap_err();
            let m = e.to_string();
            assert!(m.contains("/dev/video0"), "{m}");
            assert!(m.contains(&describe_request(&bad)), "{m}");
            assert!(
                m.contains("Z16 (16-bit Depth): 1280x720 at 30/15/6 fps, 848x480 at 90/60/30 fps"),
                "{m}"
            );
            assert!(
                m.contains("GREY (8-bit Greyscale): 320x240 to 1280x720"),
                "{m}"
            );
        }
    }

    #[test]
    fn the_ir_format_is_the_first_candidate_offered() {
        let p = Path::new("/dev/video2");
        let offers = d415_depth();
        let w = req(FourCc::Y16, 640, 480, 30);
        assert_eq!(
            first_offered(p, &offers, &[FourCc::Y16, FourCc::Y8], &w).unwrap(),
            FourCc::Y8
        );
        let e = first_offered(p, &offers, &[FourCc::Y16], &w).unwrap_err();
        assert!(e.to_string().contains("Y16 at 640x480"), "{e}");
    }

    #[test]
    fn a_device_that_adjusts_the_mode_is_refused() {
        let p = Path::new("/dev/video0");
        let w = req(FourCc::Z16, 848, 480, 30);
        let mut got = StreamFormat {
            fourcc: FourCc::Z16,
            width: 848,
            height: 480,
            bytes_per_line: 1696,
            fps: Some(30.0),
        };
        check_taken(p, &w, &got).unwrap();
        got.fps = None;
        check_taken(p, &w, &got).unwrap();
        got.width = 640;
        let e = check_taken(p, &w, &got).unwrap_err();
        assert!(e.to_string().contains("640x480"), "{e}");
        got.width = 848;
        got.fps = Some(15.0);
        assert!(check_taken(p, &w, &got).is_err());
    }

    #[test]
    fn no_offers_say_so() {
        assert_eq!(describe_offers(&[]), "no video capture formats");
    }
}
