//! The detector's edge filter (thesis ch. 4 §3: drop peaks within 7 px of the edge),
//! answered only where it is asked: at the peaks.
//!
//! The filter's definition: close the kept mask by a square of radius `close_px`
//! (dilation, then erosion; pixels beyond the image count as outside for both), take the
//! Euclidean distance of each pixel to the nearest pixel outside the closed mask (the
//! image border counts as outside), and keep a peak whose distance is at least
//! `edge_px`. That is [`crate::berry_sizing::edge_distance`] of the closed mask at the
//! peak, but a frame has a few hundred peaks among 300 000 pixels: [`EdgeTest`] looks
//! only at the pixels within `edge_px` of each peak, and closes the mask only there
//! (each pixel once per frame), for the same answer.

/// The edge filter of one frame, with its memo of the closed mask.
#[derive(Debug, Default)]
pub struct EdgeTest {
    w: usize,
    h: usize,
    r: usize,
    /// Per pixel: 0 not yet known, 1 outside, 2 inside; the dilated mask.
    dilated: Vec<u8>,
    /// The same for the closed mask.
    closed: Vec<u8>,
}

const UNKNOWN: u8 = 0;
const OUT: u8 = 1;
const IN: u8 = 2;

impl EdgeTest {
    /// An empty test.
    pub fn new() -> Self {
        Self::default()
    }

    /// Starts a frame of `width` × `height` whose mask is closed by radius `close_px`.
    pub fn reset(&mut self, width: usize, height: usize, close_px: usize) {
        (self.w, self.h, self.r) = (width, height, close_px);
        let n = width.saturating_mul(height);
        for memo in [&mut self.dilated, &mut self.closed] {
            memo.clear();
            memo.resize(n, UNKNOWN);
        }
    }

    /// Whether pixel (`u`, `v`) is at least `edge_px` from every pixel outside the
    /// closed `kept` mask and from the image border (module docs). `kept` must be the
    /// frame's mask, `width` × `height` as given to [`EdgeTest::reset`].
    pub fn far_from_edge(&mut self, kept: &[bool], u: usize, v: usize, edge_px: f32) -> bool {
        if kept.len() != self.w * self.h || u >= self.w || v >= self.h {
            return false;
        }
        if edge_px <= 0.0 {
            return true;
        }
        let reach = edge_px.ceil() as i64;
        let (u, v) = (u as i64, v as i64);
        for dv in -reach..=reach {
            for du in -reach..=reach {
                let d = ((du * du + dv * dv) as f64).sqrt() as f32;
                if d >= edge_px {
                    continue;
                }
                let (qu, qv) = (u + du, v + dv);
                // Beyond the image is outside (the border pixel between is as near).
                if qu < 0 || qv < 0 || qu >= self.w as i64 || qv >= self.h as i64 {
                    return false;
                }
                if !self.closed_at(kept, qu as usize, qv as usize) {
                    return false;
                }
            }
        }
        true
    }

    /// The closed mask at (`u`, `v`): inside if the square of radius `r` around it lies
    /// in the image and is all dilated.
    fn closed_at(&mut self, kept: &[bool], u: usize, v: usize) -> bool {
        let i = v * self.w + u;
        if self.closed[i] == UNKNOWN {
            let r = self.r;
            let inside = u >= r && v >= r && u + r < self.w && v + r < self.h && {
                let mut all = true;
                'square: for qv in v - r..=v + r {
                    for qu in u - r..=u + r {
                        if !self.dilated_at(kept, qu, qv) {
                            all = false;
                            break 'square;
                        }
                    }
                }
                all
            };
            self.closed[i] = if inside { IN } else { OUT };
        }
        self.closed[i] == IN
    }

    /// The dilated mask at (`u`, `v`): inside if any kept pixel lies within the square
    /// of radius `r` around it (clipped to the image).
    fn dilated_at(&mut self, kept: &[bool], u: usize, v: usize) -> bool {
        let i = v * self.w + u;
        if self.dilated[i] == UNKNOWN {
            let r = self.r;
            let (u0, u1) = (u.saturating_sub(r), (u + r).min(self.w - 1));
            let (v0, v1) = (v.saturating_sub(r), (v + r).min(self.h - 1));
            let any = (v0..=v1).any(|qv| kept[qv * self.w + u0..=qv * self.w + u1].contains(&true));
            self.dilated[i] = if any { IN } else { OUT };
        }
        self.dilated[i] == IN
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::berry_sizing::edge_distance;
    use crate::test_rng::Rng;

    /// The definition: morphological closing of `mask` by a square of radius `r`
    /// (separable: rows, then columns), pixels beyond the image outside for both.
    fn close(mask: &[bool], w: usize, h: usize, r: usize) -> Vec<bool> {
        if r == 0 {
            return mask.to_vec();
        }
        let pass = |src: &[bool], any: bool, along_rows: bool| -> Vec<bool> {
            let mut dst = vec![false; src.len()];
            for v in 0..h {
                for u in 0..w {
                    let (lo, hi, fixed) = if along_rows { (u, w, v) } else { (v, h, u) };
                    let a = lo.saturating_sub(r);
                    let b = (lo + r).min(hi - 1);
                    let at = |t: usize| {
                        if along_rows {
                            src[fixed * w + t]
                        } else {
                            src[t * w + fixed]
                        }
                    };
                    let inside_image = lo >= r && lo + r < hi;
                    dst[v * w + u] = if any {
                        (a..=b).any(at)
                    } else {
                        inside_image && (a..=b).all(at)
                    };
                }
            }
            dst
        };
        let dilated = pass(&pass(mask, true, true), true, false);
        pass(&pass(&dilated, false, true), false, false)
    }

    #[test]
    fn the_local_test_agrees_with_closing_and_the_distance_transform() {
        let mut rng = Rng(0x1234_5678_9abc_def1);
        let mut t = EdgeTest::new();
        for case in 0..300 {
            let (w, h) = (
                1 + (rng.next() % 40) as usize,
                1 + (rng.next() % 30) as usize,
            );
            // Blobs of kept pixels with scattered holes.
            let holes = 2 + rng.next() % 10;
            let (cu, cv) = (
                (rng.next() % w as u64) as i64,
                (rng.next() % h as u64) as i64,
            );
            let rad = 2 + (rng.next() % 15) as i64;
            let kept: Vec<bool> = (0..w * h)
                .map(|i| {
                    let (u, v) = ((i % w) as i64, (i / w) as i64);
                    (u - cu).pow(2) + (v - cv).pow(2) <= rad * rad && rng.next() % holes != 0
                })
                .collect();
            let r = case % 3;
            let edge_px = [0.0f32, 1.0, 2.5, 3.0, 7.0][case % 5];
            let want = edge_distance(&close(&kept, w, h, r), w as u32, h as u32);
            t.reset(w, h, r);
            for v in 0..h {
                for u in 0..w {
                    assert_eq!(
                        t.far_from_edge(&kept, u, v, edge_px),
                        want[v * w + u] >= edge_px,
                        "case {case}: {w}x{h}, close {r}, edge {edge_px}, pixel ({u}, {v})"
                    );
                }
            }
        }
        // A mask of the wrong size, or a pixel off the image, is never far from an edge.
        t.reset(4, 4, 1);
        assert!(!t.far_from_edge(&[true; 15], 1, 1, 1.0));
        assert!(!t.far_from_edge(&[true; 16], 4, 1, 0.0));
    }
}
