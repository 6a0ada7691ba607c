//! How far a peak's own surface reaches in the image (not in the thesis): the seen
//! outline of a berry, which bounds the sphere that sizes it.
//!
//! The thesis grows each sphere until it meets its neighbours' (eq. 11–13), so a
//! berry with no found neighbour close by grows to `r_max` whatever its size: a small
//! berry among normal ones ("hen and chicken") gets a sphere twice too big, whose
//! centre lies several millimetres too deep. The depth map shows where the berry ends:
//! its surface drops away to something deeper (a berry behind it, a leaf, the
//! background) or leaves the kept region (beyond the range, no depth).
//!
//! [`outline_radius_px`] walks [`RAYS`] straight rays out from the peak's pixel over
//! the depth map, one pixel (the nearest to the ray) at each pixel's step, and stops
//! each one where the surface ends (distances are those of the pixels sampled):
//!
//! - a **drop**: the next sample is more than `jump` deeper than the last one on the
//!   surface; the outline lies halfway between them;
//! - a **gap**: more than one sample in a row outside the kept region (a single one is
//!   a missing pixel, which ToF cameras drop here and there, as the edge filter's
//!   closing assumes); the outline lies halfway between the last sample on the surface
//!   and the gap's first;
//! - a **step up** to a nearer surface: a berry in front hides the rest, so the ray
//!   says nothing of the outline and is left out, as is a ray that runs off the image;
//! - `max_px` reached: the outline is at least that far.
//!
//! The outline's radius is the median of the rays that found it (or reached
//! `max_px`), which is robust to the peak sitting a pixel or two off the berry's
//! centre and to rays that leak onto a neighbour at nearly the same depth; fewer
//! than [`MIN_RAYS`] such rays give none. It is known to about [`TOLERANCE_PX`]. [`sphere_radius`] turns an image radius
//! into the radius of a sphere whose nearest point is a given distance away.

use std::f64::consts::TAU;

/// The number of rays walked from each peak.
pub const RAYS: usize = 16;

/// The least number of rays that must find the outline (or reach `max_px`) for it to
/// give a radius: half the directions. A berry mostly hidden behind nearer ones shows
/// only a part of its outline, seen from a peak that is not at its centre, and gives
/// none.
pub const MIN_RAYS: usize = RAYS / 2;

/// How well the outline's radius is known, px: the pixel grid, and a ToF camera's
/// mixed pixel at a depth edge, which reads partway to the surface behind and can end
/// the surface a pixel early. A cap from the outline allows this much more.
pub const TOLERANCE_PX: f64 = 1.0;

/// The image radius of the surface around (`u`, `v`) of `depth` (module docs), px;
/// `None` if fewer than [`MIN_RAYS`] rays find its outline. `depth` and `kept` are
/// `w` × `h` planes (others, or a pixel off the image, give `None`); `jump` is in
/// the map's units.
pub fn outline_radius_px(
    depth: &[u16],
    kept: &[bool],
    (w, h): (usize, usize),
    (u, v): (usize, usize),
    jump: u16,
    max_px: f32,
) -> Option<f32> {
    let n = w.saturating_mul(h);
    if depth.len() != n || kept.len() != n || u >= w || v >= h || !kept[v * w + u] {
        return None;
    }
    let mut found = [0f32; RAYS];
    let mut count = 0;
    let planes = Planes { depth, kept, w, h };
    for ray in 0..RAYS {
        let angle = TAU * ray as f64 / RAYS as f64;
        if let Some(d) = planes.walk((u, v), (angle.cos(), angle.sin()), jump, max_px) {
            found[count] = d;
            count += 1;
        }
    }
    if count < MIN_RAYS {
        return None;
    }
    let found = &mut found[..count];
    found.sort_by(f32::total_cmp);
    Some(if count % 2 == 1 {
        found[count / 2]
    } else {
        (found[count / 2 - 1] + found[count / 2]) / 2.0
    })
}

/// The planes [`outline_radius_px`] walks over, of checked sizes.
struct Planes<'a> {
    depth: &'a [u16],
    kept: &'a [bool],
    w: usize,
    h: usize,
}

impl Planes<'_> {
    /// One ray of [`outline_radius_px`] from (`u`, `v`) along (`cos`, `sin`): where
    /// the surface ends along it, px from the start; `None` where a nearer surface or
    /// the image border cuts it.
    fn walk(
        &self,
        (u, v): (usize, usize),
        (cos, sin): (f64, f64),
        jump: u16,
        max_px: f32,
    ) -> Option<f32> {
        let Planes { depth, kept, w, h } = *self;
        let mut last = depth[v * w + u];
        // Distances of the last sample on the surface and of the first of a gap, px.
        let (mut last_d, mut gap_d) = (0.0f64, 0.0f64);
        let mut gap = 0;
        let mut at = (u as i64, v as i64);
        let mut t = 0.0f64;
        while t < f64::from(max_px) {
            t += 1.0;
            let (x, y) = (
                (u as f64 + t * cos).round() as i64,
                (v as f64 + t * sin).round() as i64,
            );
            if (x, y) == at {
                continue;
            }
            at = (x, y);
            if x < 0 || y < 0 || x >= w as i64 || y >= h as i64 {
                return None;
            }
            let d_px = ((x - u as i64).pow(2) as f64 + (y - v as i64).pow(2) as f64).sqrt();
            let i = y as usize * w + x as usize;
            if !kept[i] || depth[i] == 0 {
                gap += 1;
                if gap == 1 {
                    gap_d = d_px;
                } else {
                    return Some(((last_d + gap_d) / 2.0) as f32);
                }
                continue;
            }
            gap = 0;
            let d = depth[i];
            if d > last.saturating_add(jump) {
                return Some(((last_d + d_px) / 2.0) as f32);
            }
            if d.saturating_add(jump) < last {
                return None;
            }
            last = d;
            last_d = d_px;
        }
        Some(max_px)
    }
}

/// The radius of a sphere whose nearest point is `distance_mm` from the camera and
/// whose outline is seen `angle` (radians) off the ray to that point: the limb of a
/// sphere of radius `r` whose centre is `distance + r` away lies `asin(r / (distance +
/// r))` off its centre's ray, so `r = distance·sin a / (1 − sin a)`. `None` for an
/// angle not in (0, 90°).
pub fn sphere_radius(distance_mm: f64, angle: f64) -> Option<f64> {
    let s = angle.sin();
    (angle > 0.0 && angle < std::f64::consts::FRAC_PI_2).then(|| distance_mm * s / (1.0 - s))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_maps::map;

    fn disc(c: (f64, f64), r: f64) -> impl Fn(usize, usize) -> bool {
        move |u, v| (u as f64 - c.0).powi(2) + (v as f64 - c.1).powi(2) <= r * r
    }

    #[test]
    fn a_disc_over_a_deeper_surface_gives_its_radius() {
        let (w, h) = (60, 60);
        let kept = vec![true; w * h];
        let inside = disc((30.0, 30.0), 8.0);
        let m = map(w, h, 400, |u, v| inside(u, v).then_some(350));
        let r = outline_radius_px(&m, &kept, (w, h), (30, 30), 5, 20.0).unwrap();
        assert!((r - 8.5).abs() <= 0.75, "{r}");
        // From a pixel two off the centre the median is still about the radius.
        let off = outline_radius_px(&m, &kept, (w, h), (32, 30), 5, 20.0).unwrap();
        assert!((off - 8.5).abs() <= 1.0, "{off}");
        // A drop within `jump` is the same surface: the outline is beyond `max_px`.
        let gentle = map(w, h, 353, |u, v| inside(u, v).then_some(350));
        assert_eq!(
            outline_radius_px(&gentle, &kept, (w, h), (30, 30), 5, 20.0),
            Some(20.0)
        );
    }

    #[test]
    fn the_kept_region_ends_the_surface_but_a_single_missing_pixel_does_not() {
        let (w, h) = (60, 60);
        let inside = disc((30.0, 30.0), 6.0);
        let m = vec![350u16; w * h];
        let mut kept: Vec<bool> = (0..w * h).map(|i| inside(i % w, i / w)).collect();
        let r = outline_radius_px(&m, &kept, (w, h), (30, 30), 5, 20.0).unwrap();
        assert!((r - 6.5).abs() <= 0.75, "{r}");
        // Missing pixels scattered on every other ray's second sample change nothing.
        for (x, y) in [(32, 30), (28, 30), (30, 32), (30, 28)] {
            kept[y * w + x] = false;
        }
        let holes = outline_radius_px(&m, &kept, (w, h), (30, 30), 5, 20.0).unwrap();
        assert_eq!(holes, r);
    }

    #[test]
    fn a_nearer_surface_hides_the_outline_and_too_few_rays_give_none() {
        let (w, h) = (60, 60);
        let kept = vec![true; w * h];
        // A berry of radius 8 with a nearer one covering everything left of u = 25:
        // the rays into it say nothing, the others find the outline.
        let inside = disc((30.0, 30.0), 8.0);
        let m = map(w, h, 400, |u, v| {
            if u < 25 {
                Some(300)
            } else {
                inside(u, v).then_some(350)
            }
        });
        let r = outline_radius_px(&m, &kept, (w, h), (30, 30), 5, 20.0).unwrap();
        assert!((r - 8.5).abs() <= 1.0, "{r}");
        // Nearer surfaces all round but a sliver: no outline.
        let pit = map(w, h, 300, |u, v| {
            ((u as i64 - 30).abs() <= 2 && (v as i64 - 30).abs() <= 20).then_some(350)
        });
        assert_eq!(
            outline_radius_px(&pit, &kept, (w, h), (30, 30), 5, 20.0),
            None
        );
        // Bad sizes, pixels off the image or outside the kept region give none.
        assert_eq!(
            outline_radius_px(&m[1..], &kept, (w, h), (30, 30), 5, 20.0),
            None
        );
        assert_eq!(
            outline_radius_px(&m, &kept, (w, h), (60, 30), 5, 20.0),
            None
        );
        let mut cut = kept.clone();
        cut[30 * w + 30] = false;
        assert_eq!(outline_radius_px(&m, &cut, (w, h), (30, 30), 5, 20.0), None);
    }

    #[test]
    fn a_sphere_is_sized_by_its_limb() {
        // A 4 mm sphere whose nearest point is 350 mm away: its centre at 354 mm, its
        // limb asin(4 / 354) off the centre's ray.
        let a = (4.0f64 / 354.0).asin();
        assert!((sphere_radius(350.0, a).unwrap() - 4.0).abs() < 1e-9);
        assert_eq!(sphere_radius(350.0, 0.0), None);
        assert_eq!(sphere_radius(350.0, std::f64::consts::FRAC_PI_2), None);
    }
}
