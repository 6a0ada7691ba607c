//! Turning buffers into images (pure, no I/O): `Z16`/`Y16` depth honouring the stride,
//! confidence from depth, and `Y8`/`Y16` IR.

use crate::error::V4l2Error;
use crate::format::FourCc;
use vinescan_protocol::capture::IrImage;

/// The layout of one buffer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Layout {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Bytes from one row's start to the next.
    pub bytes_per_line: u32,
}

/// The rows of `data`, each `row_bytes` long, `layout.bytes_per_line` apart; checks the
/// stride can hold a row and the buffer every row (the last may lack its padding).
fn rows<'a>(
    data: &'a [u8],
    layout: &Layout,
    bytes_per_pixel: u32,
) -> Result<impl Iterator<Item = &'a [u8]> + 'a, V4l2Error> {
    let row_bytes = layout.width as usize * bytes_per_pixel as usize;
    let stride = layout.bytes_per_line as usize;
    if stride < row_bytes {
        return Err(V4l2Error::BadStride {
            width: layout.width,
            bytes_per_line: layout.bytes_per_line,
            bytes_per_pixel,
        });
    }
    let h = layout.height as usize;
    let needed = if h == 0 {
        0
    } else {
        stride * (h - 1) + row_bytes
    };
    if data.len() < needed {
        return Err(V4l2Error::ShortBuffer {
            needed,
            got: data.len(),
        });
    }
    Ok((0..h).map(move |y| &data[y * stride..y * stride + row_bytes]))
}

/// Decodes 16-bit little-endian depth counts (`Z16`, `Y16`) into a row-major image,
/// dropping each row's padding.
pub fn decode_depth(data: &[u8], layout: &Layout) -> Result<Vec<u16>, V4l2Error> {
    let mut out = Vec::with_capacity(layout.width as usize * layout.height as usize);
    for row in rows(data, layout, 2)? {
        out.extend(
            row.chunks_exact(2)
                .map(|p| u16::from_le_bytes([p[0], p[1]])),
        );
    }
    Ok(out)
}

/// Confidence of a camera without a confidence stream: 255 where there is depth, 0
/// where there is none (V4L2 depth nodes mark no measurement with 0).
pub fn confidence_from_depth(depth: &[u16]) -> Vec<u8> {
    depth.iter().map(|&d| if d > 0 { 255 } else { 0 }).collect()
}

/// Decodes an IR buffer of `Y8` (`GREY`, widened × 257 so that full scale stays full
/// scale, as [`IrImage`] wants) or `Y16` (little-endian).
pub fn decode_ir(data: &[u8], fourcc: FourCc, layout: &Layout) -> Result<IrImage, V4l2Error> {
    let mut mono16 = Vec::with_capacity(layout.width as usize * layout.height as usize);
    match fourcc {
        FourCc::Y16 => {
            for row in rows(data, layout, 2)? {
                mono16.extend(
                    row.chunks_exact(2)
                        .map(|p| u16::from_le_bytes([p[0], p[1]])),
                );
            }
        }
        FourCc::Y8 | FourCc::Y8_ALT => {
            for row in rows(data, layout, 1)? {
                mono16.extend(row.iter().map(|&v| u16::from(v) * 257));
            }
        }
        other => return Err(V4l2Error::UndecodableFormat { fourcc: other }),
    }
    Ok(IrImage {
        width: layout.width,
        height: layout.height,
        mono16,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A buffer of `w × h` 16-bit pixels `f(x, y)` with `pad` bytes after each row.
    fn z16(w: u32, h: u32, pad: u32, f: impl Fn(u32, u32) -> u16) -> (Vec<u8>, Layout) {
        let mut b = Vec::new();
        for y in 0..h {
            for x in 0..w {
                b.extend_from_slice(&f(x, y).to_le_bytes());
            }
            b.extend(std::iter::repeat_n(0xAB, pad as usize));
        }
        let layout = Layout {
            width: w,
            height: h,
            bytes_per_line: 2 * w + pad,
        };
        (b, layout)
    }

    #[test]
    fn depth_rows_drop_their_padding() {
        let f = |x: u32, y: u32| (1000 + 10 * y + x) as u16;
        for (w, h, pad) in [(4, 3, 0), (5, 3, 6), (7, 1, 2), (1, 5, 62), (3, 3, 1)] {
            let (b, l) = z16(w, h, pad, f);
            let d = decode_depth(&b, &l).unwrap();
            assert_eq!(d.len(), (w * h) as usize);
            for y in 0..h {
                for x in 0..w {
                    assert_eq!(d[(y * w + x) as usize], f(x, y), "{w}x{h}+{pad} at {x},{y}");
                }
            }
        }
    }

    #[test]
    fn high_bytes_and_zero_depth_survive() {
        let (b, l) = z16(2, 1, 0, |x, _| if x == 0 { 0 } else { 0xFFEE });
        assert_eq!(decode_depth(&b, &l).unwrap(), vec![0, 0xFFEE]);
        assert_eq!(confidence_from_depth(&[0, 0xFFEE, 1]), vec![0, 255, 255]);
    }

    #[test]
    fn the_last_row_may_lack_its_padding() {
        let (mut b, l) = z16(3, 2, 4, |x, y| (x + y) as u16);
        b.truncate(b.len() - 4);
        assert_eq!(decode_depth(&b, &l).unwrap(), vec![0, 1, 2, 1, 2, 3]);
    }

    #[test]
    fn a_short_buffer_is_an_error_not_a_panic() {
        let (b, l) = z16(4, 4, 2, |_, _| 7);
        for cut in [1, 2, 10, b.len() - 2] {
            let e = decode_depth(&b[..b.len() - cut - 2], &l).unwrap_err();
            assert!(matches!(e, V4l2Error::ShortBuffer { .. }), "{e}");
        }
        let e = decode_depth(&[], &l).unwrap_err();
        assert_eq!(e.to_string(), "the frame is 0 bytes, its format needs 38");
        let e = decode_ir(
            &b[..3],
            FourCc::Y8,
            &Layout {
                bytes_per_line: 4,
                ..l
            },
        )
        .unwrap_err();
        assert!(matches!(e, V4l2Error::ShortBuffer { .. }), "{e}");
    }

    #[test]
    fn a_stride_narrower_than_a_row_is_an_error() {
        let l = Layout {
            width: 4,
            height: 2,
            bytes_per_line: 7,
        };
        let e = decode_depth(&[0; 64], &l).unwrap_err();
        assert!(matches!(e, V4l2Error::BadStride { .. }), "{e}");
        assert!(decode_ir(&[0; 64], FourCc::Y8, &l).is_ok());
    }

    #[test]
    fn ir_y8_is_widened_and_y16_read_little_endian() {
        let y8 = [0u8, 1, 255, 9, 9, 128, 7, 9];
        let l = Layout {
            width: 3,
            height: 2,
            bytes_per_line: 4,
        };
        let ir = decode_ir(&y8, FourCc::Y8, &l).unwrap();
        assert_eq!(ir.mono16, vec![0, 257, 65535, 9 * 257, 128 * 257, 7 * 257]);
        assert_eq!((ir.width, ir.height), (3, 2));
        let ir = decode_ir(&y8, FourCc::Y8_ALT, &l).unwrap();
        assert_eq!(ir.mono16[2], 65535);
        let (b, l) = z16(3, 2, 2, |x, y| (x * 300 + y) as u16);
        let ir = decode_ir(&b, FourCc::Y16, &l).unwrap();
        assert_eq!(ir.mono16, vec![0, 300, 600, 1, 301, 601]);
        let e = decode_ir(&b, FourCc::Z16, &l).unwrap_err();
        assert!(e.to_string().contains("Z16"), "{e}");
    }
}
