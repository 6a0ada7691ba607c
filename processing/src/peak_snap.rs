//! Snapping external 2-D berry detections (e.g. a YOLO model's, mapped into the depth
//! image) to the depth peak they sit on (thesis ch. 4 §4.4, eq. 5–8; FACTS.md).
//!
//! The depth map is masked (pixels without depth or below the confidence threshold
//! removed) and smoothed with a 5 × 5 sliding mean ([`SmoothedDepth`]); a detection at
//! `p` then descends the smoothed depth `J` (peaks point towards the camera, so lower
//! is nearer): `p ← p − α·∇J(p)`, α = 0.5, with the central differences
//! `∂J/∂x = (J(y, x+1) − J(y, x−1))/2` and `∂J/∂y = (J(y+1, x) − J(y−1, x))/2`, for 50
//! iterations. If the point ends more than 15 px from where it started, the original is
//! kept (it ran to a peak too far away).
//!
//! Conventions (the thesis leaves them open): the 5 × 5 mean averages the window's kept
//! pixels only, and a pixel whose window holds none has no value; `∇J` is taken at the
//! pixel nearest `p`, and the descent stops early where a difference would need a pixel
//! without value or outside the image (the point stays where it is), or where the
//! gradient is exactly zero (a flat top).

/// The masked depth map after the 5 × 5 sliding mean.
#[derive(Debug, Clone, PartialEq)]
pub struct SmoothedDepth {
    width: usize,
    height: usize,
    /// Smoothed depth per pixel, row-major; NaN where there is none.
    values: Vec<f32>,
}

impl SmoothedDepth {
    /// Smooths `depth` (row-major, `width` × `height`, in depth units), using only the
    /// pixels where `keep` is true and the depth is non-zero. `None` if a plane's size
    /// does not match.
    pub fn new(depth: &[u16], keep: &[bool], width: u32, height: u32) -> Option<Self> {
        Self::with_radius(depth, keep, width, height, 2)
    }

    /// As [`SmoothedDepth::new`] with a `(2r + 1)²` window instead of 5 × 5.
    pub fn with_radius(
        depth: &[u16],
        keep: &[bool],
        width: u32,
        height: u32,
        r: usize,
    ) -> Option<Self> {
        let (w, h) = (width as usize, height as usize);
        let n = w.checked_mul(h)?;
        if depth.len() != n || keep.len() != n {
            return None;
        }
        let mut values = vec![f32::NAN; n];
        BoxMean::default().each(depth, keep, w, h, r, |i, sum, count| {
            if count > 0 {
                values[i] = (sum as f64 / f64::from(count)) as f32;
            }
        });
        Some(Self {
            width: w,
            height: h,
            values,
        })
    }

    /// The smoothed depth per pixel, row-major, NaN where there is none.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// The smoothed depth at pixel `(u, v)`, if it has one.
    pub fn at(&self, u: usize, v: usize) -> Option<f64> {
        if u >= self.width || v >= self.height {
            return None;
        }
        let x = self.values[v * self.width + u];
        (!x.is_nan()).then_some(f64::from(x))
    }

    /// `(∂J/∂x, ∂J/∂y)` by central differences at `(u, v)` (eq. 6–7), if all four
    /// neighbours have a value.
    fn gradient(&self, u: usize, v: usize) -> Option<[f64; 2]> {
        if u == 0 || v == 0 {
            return None;
        }
        let dx = (self.at(u + 1, v)? - self.at(u - 1, v)?) / 2.0;
        let dy = (self.at(u, v + 1)? - self.at(u, v - 1)?) / 2.0;
        Some([dx, dy])
    }
}

/// A masked sliding mean's sums, with buffers to reuse from frame to frame: per pixel,
/// the sum and the count of the kept non-zero depths in the `(2r + 1)²` window around it
/// (clipped to the image). Integer sums, a row pass then a column pass.
#[derive(Debug, Default)]
pub struct BoxMean {
    /// Per pixel: the window's row sum and count.
    row_sum: Vec<u32>,
    row_count: Vec<u32>,
    /// Per column: the sums over the window's rows.
    col_sum: Vec<u64>,
    col_count: Vec<u32>,
}

impl BoxMean {
    /// Calls `out(index, sum, count)` for every pixel of `depth` (row-major, `w` × `h`,
    /// planes of that size), in row-major order, with the sum and count of the depths
    /// in its window that are non-zero and where `keep` is true.
    pub fn each(
        &mut self,
        depth: &[u16],
        keep: &[bool],
        w: usize,
        h: usize,
        r: usize,
        mut out: impl FnMut(usize, u64, u32),
    ) {
        let n = w.saturating_mul(h);
        if depth.len() != n || keep.len() != n || n == 0 {
            return;
        }
        // A window wider than the image is the whole image; up to 65 535 depths of at
        // most 65 535 sum in a u32 (a window of more than that is not a smoothing).
        let r = r.min(w.max(h)).min(32_767);
        self.row_sum.clear();
        self.row_sum.resize(n, 0);
        self.row_count.clear();
        self.row_count.resize(n, 0);
        for v in 0..h {
            let (line, kept) = (&depth[v * w..(v + 1) * w], &keep[v * w..(v + 1) * w]);
            let value = |u: usize| {
                if kept[u] && line[u] != 0 {
                    (u32::from(line[u]), 1u32)
                } else {
                    (0, 0)
                }
            };
            let (mut s, mut c) = (0u32, 0u32);
            for u in 0..r.min(w) {
                let (d, k) = value(u);
                (s, c) = (s + d, c + k);
            }
            for u in 0..w {
                if u + r < w {
                    let (d, k) = value(u + r);
                    (s, c) = (s + d, c + k);
                }
                if u > r {
                    let (d, k) = value(u - r - 1);
                    (s, c) = (s - d, c - k);
                }
                self.row_sum[v * w + u] = s;
                self.row_count[v * w + u] = c;
            }
        }
        self.col_sum.clear();
        self.col_sum.resize(w, 0);
        self.col_count.clear();
        self.col_count.resize(w, 0);
        let add = |me: &mut Self, row: usize, sign: bool| {
            let (sums, counts) = (
                &me.row_sum[row * w..(row + 1) * w],
                &me.row_count[row * w..(row + 1) * w],
            );
            for (((cs, cc), &s), &c) in me
                .col_sum
                .iter_mut()
                .zip(me.col_count.iter_mut())
                .zip(sums)
                .zip(counts)
            {
                if sign {
                    (*cs, *cc) = (*cs + u64::from(s), *cc + c);
                } else {
                    (*cs, *cc) = (*cs - u64::from(s), *cc - c);
                }
            }
        };
        for v in 0..r.min(h) {
            add(self, v, true);
        }
        for v in 0..h {
            if v + r < h {
                add(self, v + r, true);
            }
            if v > r {
                add(self, v - r - 1, false);
            }
            for (u, (&s, &c)) in self.col_sum.iter().zip(&self.col_count).enumerate() {
                out(v * w + u, s, c);
            }
        }
    }
}

/// Settings of [`snap_to_peak`] (the thesis's values by default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnapSettings {
    /// Step α per unit of gradient (thesis: 0.5).
    pub rate: f64,
    /// Iterations (thesis: 50).
    pub iterations: usize,
    /// Largest distance travelled before the original is kept, px (thesis: 15).
    pub max_travel_px: f64,
}

impl Default for SnapSettings {
    fn default() -> Self {
        Self {
            rate: 0.5,
            iterations: 50,
            max_travel_px: 15.0,
        }
    }
}

/// Where a detection ended after [`snap_to_peak`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Snapped {
    /// Column, px (sub-pixel).
    pub u: f64,
    /// Row, px (sub-pixel).
    pub v: f64,
    /// Whether the descent ran further than the limit and the original was kept.
    pub kept_original: bool,
}

/// Moves the detection at `(u, v)` (px) to the top of its depth peak in `j` (module
/// docs).
pub fn snap_to_peak(j: &SmoothedDepth, u: f64, v: f64, s: &SnapSettings) -> Snapped {
    let (mut pu, mut pv) = (u, v);
    for _ in 0..s.iterations {
        let (ru, rv) = (pu.round(), pv.round());
        if ru < 0.0 || rv < 0.0 {
            break;
        }
        let Some(g) = j.gradient(ru as usize, rv as usize) else {
            break;
        };
        if g == [0.0, 0.0] {
            break;
        }
        let (nu, nv) = (pu - s.rate * g[0], pv - s.rate * g[1]);
        if !(nu.is_finite() && nv.is_finite()) {
            break;
        }
        pu = nu;
        pv = nv;
    }
    if (pu - u).hypot(pv - v) > s.max_travel_px {
        Snapped {
            u,
            v,
            kept_original: true,
        }
    } else {
        Snapped {
            u: pu,
            v: pv,
            kept_original: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 100 × 80 map: a plane at 400 with round berries (centre, radius px, height mm):
    /// the depth falls towards each centre like a cone.
    fn peaks(berries: &[(f64, f64, f64, f64)]) -> Vec<u16> {
        let mut d = vec![400u16; 100 * 80];
        for v in 0..80 {
            for u in 0..100 {
                for &(cu, cv, r, hgt) in berries {
                    let rho = (u as f64 - cu).hypot(v as f64 - cv);
                    if rho < r {
                        let z = 400.0 - hgt * (1.0 - rho / r);
                        let i = v * 100 + u;
                        d[i] = d[i].min(z.round() as u16);
                    }
                }
            }
        }
        d
    }

    #[test]
    fn the_box_sums_agree_with_summing_every_window() {
        let mut rng = crate::test_rng::Rng(0x5eed_1234_abcd_0001);
        let mut sums = BoxMean::default();
        for case in 0..200 {
            let (w, h) = (
                1 + (rng.next() % 12) as usize,
                1 + (rng.next() % 12) as usize,
            );
            let r = (rng.next() % 5) as usize;
            let depth: Vec<u16> = (0..w * h)
                .map(|_| {
                    if rng.next() % 5 == 0 {
                        0
                    } else {
                        (rng.next() % 65536) as u16
                    }
                })
                .collect();
            let keep: Vec<bool> = (0..w * h).map(|_| rng.next() % 4 != 0).collect();
            let mut got = Vec::new();
            sums.each(&depth, &keep, w, h, r, |i, s, c| got.push((i, s, c)));
            let mut want = Vec::new();
            for v in 0..h {
                for u in 0..w {
                    let (mut s, mut c) = (0u64, 0u32);
                    for qv in v.saturating_sub(r)..(v + r + 1).min(h) {
                        for qu in u.saturating_sub(r)..(u + r + 1).min(w) {
                            let q = qv * w + qu;
                            if keep[q] && depth[q] != 0 {
                                (s, c) = (s + u64::from(depth[q]), c + 1);
                            }
                        }
                    }
                    want.push((v * w + u, s, c));
                }
            }
            assert_eq!(got, want, "case {case}: {w}x{h} r {r}");
        }
    }

    #[test]
    fn the_mean_uses_kept_pixels_only() {
        let mut d = vec![100u16; 25];
        d[12] = 200;
        let mut keep = vec![true; 25];
        keep[0] = false;
        d[0] = 60000;
        let j = SmoothedDepth::new(&d, &keep, 5, 5).expect("sizes match");
        // Centre window: 24 kept pixels, one of them 200.
        let want = (23.0 * 100.0 + 200.0) / 24.0;
        assert!((j.at(2, 2).expect("value") - want).abs() < 1e-3);
        let none = SmoothedDepth::new(&d, &[false; 25], 5, 5).expect("sizes match");
        assert_eq!(none.at(2, 2), None);
        assert!(SmoothedDepth::new(&d, &keep, 4, 5).is_none());
    }

    #[test]
    fn a_detection_off_centre_climbs_to_its_peak() {
        let d = peaks(&[(40.0, 40.0, 12.0, 10.0), (70.0, 35.0, 12.0, 10.0)]);
        let j = SmoothedDepth::new(&d, &vec![true; d.len()], 100, 80).expect("sizes match");
        let s = SnapSettings::default();
        for (u, v, want) in [(35.0, 44.0, (40.0, 40.0)), (74.0, 31.0, (70.0, 35.0))] {
            let p = snap_to_peak(&j, u, v, &s);
            assert!(!p.kept_original);
            let off = (p.u - want.0).hypot(p.v - want.1);
            assert!(
                off <= 1.5,
                "from ({u}, {v}) to ({}, {}), {off} px off",
                p.u,
                p.v
            );
        }
        // On the flat plane nothing moves.
        let p = snap_to_peak(&j, 10.0, 10.0, &s);
        assert_eq!((p.u, p.v), (10.0, 10.0));
    }

    #[test]
    fn a_long_descent_keeps_the_original() {
        // A wide, tall cone: from 30 px away the descent travels more than 15 px.
        let d = peaks(&[(50.0, 40.0, 45.0, 200.0)]);
        let j = SmoothedDepth::new(&d, &vec![true; d.len()], 100, 80).expect("sizes match");
        let p = snap_to_peak(&j, 20.0, 40.0, &SnapSettings::default());
        assert!(p.kept_original);
        assert_eq!((p.u, p.v), (20.0, 40.0));
        // The same from 5 px away is followed.
        let q = snap_to_peak(&j, 45.0, 40.0, &SnapSettings::default());
        assert!(!q.kept_original && (q.u - 50.0).abs() < 2.0, "{q:?}");
    }
}
