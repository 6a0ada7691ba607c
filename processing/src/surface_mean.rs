//! An edge-preserving sliding mean of a depth map (not in the thesis): each kept pixel
//! becomes the mean of the kept pixels in its `(2r + 1)²` window whose depth lies
//! within `max_diff` of its own, so that a berry's pixels next to the edge of a nearer
//! berry are not pulled towards it. The plain masked mean ([`crate::peak_snap::BoxMean`])
//! blurs every depth step over the window: the pixels of a berry partly hidden behind
//! another then slope up towards the nearer berry's edge, and its own peak can vanish.
//!
//! One row of centres at a time, one window offset at a time over the row, so that the
//! loops vectorise and the row's sums stay in the L1 cache; only from the row's first
//! kept pixel to its last (a range mask leaves most of a frame out).

/// Reusable sums for [`SurfaceMean::each`].
#[derive(Debug, Default)]
pub struct SurfaceMean {
    sum: Vec<u32>,
    count: Vec<u32>,
}

impl SurfaceMean {
    /// Calls `out(index, sum, count)` for every pixel of `depth` (row-major, `w` × `h`)
    /// where `keep` is true and the depth non-zero, in row-major order: the sum and the
    /// count of the depths of its window (radius `r`, clipped to the image) that are
    /// kept, non-zero and within `max_diff` of its own (the pixel itself is always
    /// among them). Planes of another size give no calls.
    pub fn each(
        &mut self,
        depth: &[u16],
        keep: &[bool],
        (w, h): (usize, usize),
        r: usize,
        max_diff: u16,
        mut out: impl FnMut(usize, u32, u32),
    ) {
        let n = w.saturating_mul(h);
        if depth.len() != n || keep.len() != n || n == 0 {
            return;
        }
        // At most 65 535 depths of at most 65 535 sum in a u32.
        let r = r.min(w.max(h)).min(127);
        // One row of centres at a time, so that its sums stay in the L1 cache while
        // every offset of the window adds to them.
        self.sum.clear();
        self.sum.resize(w, 0);
        self.count.clear();
        self.count.resize(w, 0);
        let max_diff = i32::from(max_diff);
        let r = r as isize;
        for v in 0..h {
            let c = v * w;
            let here_row = &depth[c..c + w];
            let kept_row = &keep[c..c + w];
            // Only the centres from the row's first kept pixel to its last give calls.
            let on = |u: &usize| kept_row[*u] && here_row[*u] != 0;
            let Some(lo) = (0..w).find(on) else {
                continue;
            };
            let hi = (lo..w).rfind(on).map_or(lo, |u| u + 1);
            self.sum[lo..hi].fill(0);
            self.count[lo..hi].fill(0);
            for dv in -r..=r {
                let qv = v as isize + dv;
                if qv < 0 || qv >= h as isize {
                    continue;
                }
                let q = qv as usize * w;
                for du in -r..=r {
                    // The centres whose neighbour at (du, dv) is in the image.
                    let u0 = du.min(0).unsigned_abs().max(lo);
                    let u1 = ((w as isize - du.max(0)).max(0) as usize).min(hi);
                    if u0 >= u1 {
                        continue;
                    }
                    let q0 = q + (u0 as isize + du) as usize;
                    let qs = q0..q0 + (u1 - u0);
                    for ((((s, k), &d), &dq), &kq) in self.sum[u0..u1]
                        .iter_mut()
                        .zip(&mut self.count[u0..u1])
                        .zip(&here_row[u0..u1])
                        .zip(&depth[qs.clone()])
                        .zip(&keep[qs])
                    {
                        let on = kq && dq != 0 && (i32::from(dq) - i32::from(d)).abs() <= max_diff;
                        *s += if on { u32::from(dq) } else { 0 };
                        *k += u32::from(on);
                    }
                }
            }
            for (u, ((&s, &k), (&d, &kept))) in self.sum[lo..hi]
                .iter()
                .zip(&self.count[lo..hi])
                .zip(here_row[lo..hi].iter().zip(&kept_row[lo..hi]))
                .enumerate()
            {
                if kept && d != 0 {
                    out(c + lo + u, s, k);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::Rng;

    #[test]
    fn the_sums_agree_with_summing_every_window() {
        let mut rng = Rng(0x0bad_cafe_1234_5678);
        let mut mean = SurfaceMean::default();
        for case in 0..300 {
            let (w, h) = (
                1 + (rng.next() % 11) as usize,
                1 + (rng.next() % 11) as usize,
            );
            let r = (rng.next() % 4) as usize;
            let max_diff = (rng.next() % 30) as u16;
            let depth: Vec<u16> = (0..w * h)
                .map(|_| {
                    if rng.next() % 6 == 0 {
                        0
                    } else {
                        500 + (rng.next() % 40) as u16
                    }
                })
                .collect();
            let keep: Vec<bool> = (0..w * h).map(|_| rng.next() % 5 != 0).collect();
            let mut got = Vec::new();
            mean.each(&depth, &keep, (w, h), r, max_diff, |i, s, c| {
                got.push((i, s, c))
            });
            let mut want = Vec::new();
            for v in 0..h {
                for u in 0..w {
                    let i = v * w + u;
                    if !keep[i] || depth[i] == 0 {
                        continue;
                    }
                    let (mut s, mut c) = (0u32, 0u32);
                    for qv in v.saturating_sub(r)..(v + r + 1).min(h) {
                        for qu in u.saturating_sub(r)..(u + r + 1).min(w) {
                            let q = qv * w + qu;
                            if keep[q] && depth[q] != 0 && depth[q].abs_diff(depth[i]) <= max_diff {
                                s += u32::from(depth[q]);
                                c += 1;
                            }
                        }
                    }
                    want.push((i, s, c));
                }
            }
            assert_eq!(got, want, "case {case}: {w}x{h} r {r} diff {max_diff}");
        }
    }

    #[test]
    fn a_step_is_not_blurred() {
        // A row at 500 then 510: the plain mean would put 503 and 507 at the step.
        let depth = [500u16, 500, 500, 510, 510, 510];
        let keep = [true; 6];
        let mut means = Vec::new();
        SurfaceMean::default().each(&depth, &keep, (6, 1), 1, 2, |_, s, c| means.push(s / c));
        assert_eq!(means, vec![500, 500, 500, 510, 510, 510]);
    }
}
