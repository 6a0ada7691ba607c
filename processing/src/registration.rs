//! Depth to colour: points of the depth camera's optical frame into the colour image
//! with the stereo calibration (thesis ch. 4 eq. 1–4; FACTS.md).
//!
//! A depth-frame point `X_d` (mm) goes to the colour frame as `X_c = R·X_d + T`
//! (`depth_to_color`, rotation row-major, translation mm) and to the colour pixel
//! `(f_x·x/z + c_x, f_y·y/z + c_y)` of the colour intrinsics (no distortion: vinescan's
//! cameras report theirs as none or correct for it before recording; an assumption).
//! Where several points land on one colour pixel the nearest is kept.

use vinescan_protocol::capture::{Extrinsics, Intrinsics};

/// `X_d` in the colour camera's frame.
pub fn to_color_frame(x: [f64; 3], e: &Extrinsics) -> [f64; 3] {
    let r = &e.rotation;
    let t = &e.translation_mm;
    [
        r[0] * x[0] + r[1] * x[1] + r[2] * x[2] + t[0],
        r[3] * x[0] + r[4] * x[1] + r[5] * x[2] + t[1],
        r[6] * x[0] + r[7] * x[1] + r[8] * x[2] + t[2],
    ]
}

/// The colour pixel `(u, v)` (sub-pixel) of depth-frame point `x` and its colour-frame
/// depth, or `None` if it lies behind the colour camera or outside its image.
pub fn project_to_color(x: [f64; 3], e: &Extrinsics, k: &Intrinsics) -> Option<([f64; 2], f64)> {
    let c = to_color_frame(x, e);
    if c[2].is_nan() || c[2] <= 0.0 {
        return None;
    }
    let u = k.fx * c[0] / c[2] + k.cx;
    let v = k.fy * c[1] / c[2] + k.cy;
    let inside =
        u >= -0.5 && v >= -0.5 && u < f64::from(k.width) - 0.5 && v < f64::from(k.height) - 0.5;
    inside.then_some(([u, v], c[2]))
}

/// Maps every point of `points` (depth frame, mm) into the colour image: its pixel, or
/// `None` if it falls outside or another point lands on the same (rounded) colour pixel
/// nearer the colour camera.
pub fn map_points_to_color(
    points: &[[f64; 3]],
    e: &Extrinsics,
    k: &Intrinsics,
) -> Vec<Option<[f64; 2]>> {
    let projected: Vec<_> = points.iter().map(|p| project_to_color(*p, e, k)).collect();
    let key = |p: &[f64; 2]| (p[0].round() as i64, p[1].round() as i64);
    projected
        .iter()
        .enumerate()
        .map(|(i, pi)| {
            let (p, z) = (*pi)?;
            let hidden = projected.iter().enumerate().any(|(j, pj)| {
                pj.is_some_and(|(q, zq)| {
                    j != i && key(&q) == key(&p) && (zq < z || (zq == z && j < i))
                })
            });
            (!hidden).then_some(p)
        })
        .collect()
}

/// The depth image registered to the colour image: for each colour pixel the colour-frame
/// depth (mm, rounded) of the nearest depth pixel that lands on it, 0 where none does.
/// `depth` is row-major in the depth intrinsics `kd`, `unit_mm` per count. `None` if its
/// size does not match `kd`.
pub fn register_depth_to_color(
    depth: &[u16],
    unit_mm: f64,
    kd: &Intrinsics,
    e: &Extrinsics,
    kc: &Intrinsics,
) -> Option<Vec<u16>> {
    let (w, h) = (kd.width as usize, kd.height as usize);
    if depth.len() != w.checked_mul(h)? {
        return None;
    }
    let (cw, ch) = (kc.width as usize, kc.height as usize);
    let mut out = vec![0u16; cw.checked_mul(ch)?];
    for v in 0..h {
        for u in 0..w {
            let d = depth[v * w + u];
            if d == 0 {
                continue;
            }
            let z = f64::from(d) * unit_mm;
            let x = [
                z * (u as f64 - kd.cx) / kd.fx,
                z * (v as f64 - kd.cy) / kd.fy,
                z,
            ];
            if let Some((p, zc)) = project_to_color(x, e, kc) {
                let i = p[1].round() as usize * cw + p[0].round() as usize;
                let zc = zc.round().clamp(1.0, f64::from(u16::MAX)) as u16;
                if out[i] == 0 || zc < out[i] {
                    out[i] = zc;
                }
            }
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shifted(tx: f64) -> Extrinsics {
        Extrinsics {
            rotation: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            translation_mm: [tx, 0.0, 0.0],
        }
    }

    #[test]
    fn identity_maps_a_point_to_its_own_pixel_and_a_baseline_shifts_it() {
        let k = Intrinsics::from_fov(640, 480, 60.0, 45.0);
        let x = [20.0, -10.0, 400.0];
        let (p, z) = project_to_color(x, &Extrinsics::IDENTITY, &k).expect("in view");
        assert!((p[0] - (k.cx + k.fx * 0.05)).abs() < 1e-9 && z == 400.0);
        // A colour camera 25 mm to the left sees the point 25 mm further right.
        let (q, _) = project_to_color(x, &shifted(25.0), &k).expect("in view");
        assert!((q[0] - p[0] - k.fx * 25.0 / 400.0).abs() < 1e-9);
        assert!(project_to_color([0.0, 0.0, -5.0], &Extrinsics::IDENTITY, &k).is_none());
        assert!(project_to_color([1e4, 0.0, 10.0], &Extrinsics::IDENTITY, &k).is_none());
    }

    #[test]
    fn on_a_collision_the_nearest_point_is_kept() {
        let k = Intrinsics::from_fov(64, 48, 60.0, 45.0);
        // Two points on one ray: the same pixel, the nearer one wins.
        let pts = [[10.0, 5.0, 500.0], [5.0, 2.5, 250.0], [-30.0, 0.0, 300.0]];
        let m = map_points_to_color(&pts, &Extrinsics::IDENTITY, &k);
        assert!(m[0].is_none());
        assert!(m[1].is_some() && m[2].is_some());
        // The registered image keeps the nearest depth per colour pixel.
        let mut depth = vec![0u16; 64 * 48];
        depth[24 * 64 + 32] = 500;
        depth[24 * 64 + 31] = 300;
        // Identity keeps each pixel's own depth.
        let reg = register_depth_to_color(&depth, 1.0, &k, &Extrinsics::IDENTITY, &k)
            .expect("sizes match");
        assert_eq!(reg[24 * 64 + 32], 500);
        assert_eq!(reg[24 * 64 + 31], 300);
        assert!(register_depth_to_color(&depth[1..], 1.0, &k, &Extrinsics::IDENTITY, &k).is_none());
        // Half the focal length in colour: two neighbouring depth pixels share a colour
        // pixel and the nearer depth wins.
        let kc = Intrinsics {
            width: 32,
            height: 24,
            fx: k.fx / 2.0,
            fy: k.fy / 2.0,
            cx: k.cx / 2.0,
            cy: k.cy / 2.0,
        };
        let reg = register_depth_to_color(&depth, 1.0, &k, &Extrinsics::IDENTITY, &kc)
            .expect("sizes match");
        let landed: Vec<u16> = reg.iter().copied().filter(|&d| d > 0).collect();
        assert_eq!(landed, vec![300]);
    }
}
