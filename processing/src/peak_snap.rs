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
        // Summed-area tables of the kept depths and of the kept count.
        let (sw, sh) = (w + 1, h + 1);
        let mut sum = vec![0.0f64; sw * sh];
        let mut cnt = vec![0u32; sw * sh];
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let ok = keep[i] && depth[i] != 0;
                let (d, c) = if ok {
                    (f64::from(depth[i]), 1)
                } else {
                    (0.0, 0)
                };
                let j = (v + 1) * sw + u + 1;
                sum[j] = d + sum[j - 1] + sum[j - sw] - sum[j - sw - 1];
                cnt[j] = c + cnt[j - 1] + cnt[j - sw] - cnt[j - sw - 1];
            }
        }
        let mut values = vec![f32::NAN; n];
        for v in 0..h {
            for u in 0..w {
                let (u0, u1) = (u.saturating_sub(r), (u + r + 1).min(w));
                let (v0, v1) = (v.saturating_sub(r), (v + r + 1).min(h));
                let a = |x: usize, y: usize| y * sw + x;
                let c = cnt[a(u1, v1)] + cnt[a(u0, v0)] - cnt[a(u0, v1)] - cnt[a(u1, v0)];
                if c > 0 {
                    let s = sum[a(u1, v1)] + sum[a(u0, v0)] - sum[a(u0, v1)] - sum[a(u1, v0)];
                    values[v * w + u] = (s / f64::from(c)) as f32;
                }
            }
        }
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
