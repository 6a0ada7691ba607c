//! Frames from OpenNI2's pixel buffers into the daemon's images, checked against
//! their mode. Pure functions: tested on constructed buffers.

use crate::error::Openni2Error;

/// `width * height`, or an error if it overflows.
fn count(stream: &'static str, width: u32, height: u32) -> Result<usize, Openni2Error> {
    usize::try_from(u64::from(width) * u64::from(height)).map_err(|_| Openni2Error::BadFrame {
        stream,
        reason: format!("{width}x{height} does not fit in memory"),
    })
}

fn check_len(
    stream: &'static str,
    got: usize,
    width: u32,
    height: u32,
) -> Result<(), Openni2Error> {
    let want = count(stream, width, height)?;
    if got != want {
        return Err(Openni2Error::BadFrame {
            stream,
            reason: format!("{got} pixels, expected {width}x{height} = {want}"),
        });
    }
    Ok(())
}

/// Depth counts and their confidence: OpenNI2 has no confidence, so it is 255 where
/// the device measured depth (non-zero) and 0 where it did not (an assumption:
/// `crate::assumptions::CONFIDENCE`).
pub fn depth(px: &[u16], width: u32, height: u32) -> Result<(Vec<u16>, Vec<u8>), Openni2Error> {
    check_len("depth", px.len(), width, height)?;
    let confidence = px.iter().map(|&d| if d == 0 { 0 } else { 255 }).collect();
    Ok((px.to_vec(), confidence))
}

/// RGB triplets to bytes, straight from the device's pixels.
pub fn rgb(
    px: impl ExactSizeIterator<Item = [u8; 3]>,
    width: u32,
    height: u32,
) -> Result<Vec<u8>, Openni2Error> {
    check_len("colour", px.len(), width, height)?;
    Ok(px.flatten().collect())
}

/// 16-bit infrared as it is.
pub fn ir16(px: &[u16], width: u32, height: u32) -> Result<Vec<u16>, Openni2Error> {
    check_len("infrared", px.len(), width, height)?;
    Ok(px.to_vec())
}

/// 8-bit infrared widened to 16 bits (× 257: 255 becomes 65535).
pub fn ir8(px: &[u8], width: u32, height: u32) -> Result<Vec<u16>, Openni2Error> {
    check_len("infrared", px.len(), width, height)?;
    Ok(px.iter().map(|&v| u16::from(v) * 257).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_has_full_confidence_where_measured() {
        let (d, c) = depth(&[0, 700, 1500, 0, 65535, 1], 3, 2).unwrap();
        assert_eq!(d, [0, 700, 1500, 0, 65535, 1]);
        assert_eq!(c, [0, 255, 255, 0, 255, 255]);
    }

    #[test]
    fn a_buffer_of_the_wrong_size_is_an_error_not_a_panic() {
        let e = depth(&[1, 2, 3], 2, 2).unwrap_err();
        assert_eq!(
            e.to_string(),
            "a depth frame does not match its mode: 3 pixels, expected 2x2 = 4"
        );
        assert!(rgb([[1, 2, 3]].into_iter(), 1, 2).is_err());
        assert!(ir16(&[], 1, 1).is_err());
        assert!(ir8(&[0; 5], 2, 2).is_err());
    }

    #[test]
    fn colour_and_infrared_convert() {
        assert_eq!(
            rgb([[1, 2, 3], [4, 5, 6]].into_iter(), 2, 1).unwrap(),
            [1, 2, 3, 4, 5, 6]
        );
        assert_eq!(
            ir8(&[0, 1, 128, 255], 2, 2).unwrap(),
            [0, 257, 32896, 65535]
        );
        assert_eq!(ir16(&[9, 65535], 1, 2).unwrap(), [9, 65535]);
    }
}
