//! From depth peaks to berries: the mask-edge filter, back-projection, sphere centres
//! and sphere growing (thesis ch. 4 §3–5; FACTS.md "Berry detection and sizing").
//!
//! - [`edge_distance`]: the Euclidean distance of every pixel of a mask to the nearest
//!   pixel outside it (the signed distance field's inside half; outside pixels get 0).
//!   The thesis drops peaks closer than 7 px to the edge of the thresholded depth map.
//! - [`back_project`]: `X = (Z(u − c_x)/f_x, Z(v − c_y)/f_y, Z)` in the camera's optical
//!   frame (x right, y down, z forward), mm.
//! - [`grow_spheres`]: one sphere per surface point `X_i`, centred behind it along the
//!   viewing ray, `C_i = X_i + r_i·X_i/|X_i|` (eq. 9–10), grown together (eq. 11–13 as
//!   corrected in FACTS.md): with the overlap `γ_i = max_k (r_i + r_k − |C_i − C_k|)`, a
//!   sphere grows by 0.2 mm while `γ_i ≤ 0.5·r_i` and `r_i ≤ r_max`, and shrinks by
//!   `0.1·γ_i` while it overlaps more; centres are recomputed every iteration.
//!
//! Interpretations (the thesis leaves them open): a sphere with no neighbour has
//! `γ = −∞` and grows to `r_max`; a sphere that grew past `r_max` without overlapping
//! is set back to `r_max` (the printed rule would "shrink" it by a negative amount);
//! growing stops when no radius changes by more than 1 µm or after `max_iterations`
//! (default 100: 45 iterations take a sphere from 1 mm to 10 mm; touching spheres then
//! hover within a step of their balance, which the thesis's rule never settles).

/// Euclidean distance transform of `inside` (row-major, `width` × `height`): for every
/// inside pixel the distance in px to the nearest pixel that is not inside (the image
/// border counts as outside); 0 for outside pixels. Exact (Felzenszwalb–Huttenlocher's
/// lower envelope of parabolas, one pass per axis). A mask of the wrong size gives an
/// empty result.
pub fn edge_distance(inside: &[bool], width: u32, height: u32) -> Vec<f32> {
    let (w, h) = (width as usize, height as usize);
    if inside.len() != w.saturating_mul(h) || inside.is_empty() {
        return Vec::new();
    }
    // Squared distances, padded by one outside pixel on every side.
    let (pw, ph) = (w + 2, h + 2);
    let far = ((pw * pw + ph * ph) as f64) * 4.0;
    let mut g = vec![0.0f64; pw * ph];
    for v in 0..h {
        for u in 0..w {
            if inside[v * w + u] {
                g[(v + 1) * pw + u + 1] = far;
            }
        }
    }
    let mut line = Vec::new();
    let mut out = Vec::new();
    let (mut vtx, mut z) = (Vec::new(), Vec::new());
    for row in 0..ph {
        line.clear();
        line.extend_from_slice(&g[row * pw..(row + 1) * pw]);
        dt_1d(&line, &mut out, &mut vtx, &mut z);
        g[row * pw..(row + 1) * pw].copy_from_slice(&out);
    }
    for col in 0..pw {
        line.clear();
        line.extend((0..ph).map(|r| g[r * pw + col]));
        dt_1d(&line, &mut out, &mut vtx, &mut z);
        for (r, v) in out.iter().enumerate() {
            g[r * pw + col] = *v;
        }
    }
    let mut d = vec![0.0f32; w * h];
    for v in 0..h {
        for u in 0..w {
            d[v * w + u] = g[(v + 1) * pw + u + 1].sqrt() as f32;
        }
    }
    d
}

/// One-dimensional squared distance transform of `f` into `out`.
fn dt_1d(f: &[f64], out: &mut Vec<f64>, v: &mut Vec<usize>, z: &mut Vec<f64>) {
    let n = f.len();
    out.clear();
    out.resize(n, 0.0);
    v.clear();
    v.resize(n, 0);
    z.clear();
    z.resize(n + 1, 0.0);
    let mut k = 0usize;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    let sq = |q: usize| (q * q) as f64;
    for q in 1..n {
        let s_of = |p: usize| ((f[q] + sq(q)) - (f[p] + sq(p))) / (2.0 * (q as f64 - p as f64));
        let mut s = s_of(v[k]);
        // z[0] is −∞, so this stops at k = 0 at the latest.
        while s <= z[k] {
            k -= 1;
            s = s_of(v[k]);
        }
        k += 1;
        v[k] = q;
        z[k] = s;
        z[k + 1] = f64::INFINITY;
    }
    k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        *o = (q as f64 - p as f64).powi(2) + f[p];
    }
}

/// A point in the camera's optical frame, mm, from pixel `(u, v)` at depth `z_mm`.
pub fn back_project(
    u: f64,
    v: f64,
    z_mm: f64,
    k: &vinescan_protocol::capture::Intrinsics,
) -> [f64; 3] {
    [z_mm * (u - k.cx) / k.fx, z_mm * (v - k.cy) / k.fy, z_mm]
}

/// A berry as a sphere, camera frame, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    /// Centre.
    pub centre: [f64; 3],
    /// Radius.
    pub r: f64,
}

/// Settings of [`grow_spheres`] (the thesis's values by default).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Growing {
    /// Starting radius, mm.
    pub r_start: f64,
    /// Largest radius, mm (thesis: 10).
    pub r_max: f64,
    /// Growth per iteration, mm (thesis: 0.2).
    pub grow_mm: f64,
    /// Shrink per iteration as a fraction of the overlap (thesis: 0.1).
    pub shrink: f64,
    /// Overlap allowed before shrinking, as a fraction of the radius (thesis: 0.5).
    pub overlap_allowed: f64,
    /// Most iterations.
    pub max_iterations: usize,
}

impl Default for Growing {
    fn default() -> Self {
        Self {
            r_start: 1.0,
            r_max: 10.0,
            grow_mm: 0.2,
            shrink: 0.1,
            overlap_allowed: 0.5,
            max_iterations: 100,
        }
    }
}

/// The length of `x`.
pub(crate) fn norm(x: &[f64; 3]) -> f64 {
    (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt()
}

fn centre(x: &[f64; 3], r: f64) -> [f64; 3] {
    let n = norm(x);
    if n > 0.0 {
        [
            x[0] + r * x[0] / n,
            x[1] + r * x[1] / n,
            x[2] + r * x[2] / n,
        ]
    } else {
        *x
    }
}

/// Grows one sphere per surface point in `surface` (module docs); the spheres in the
/// same order.
pub fn grow_spheres(surface: &[[f64; 3]], g: &Growing) -> Vec<Sphere> {
    grow_spheres_within(surface, &[], g)
}

/// [`grow_spheres`] with a largest radius per sphere: sphere `i` grows to at most
/// `caps[i]` (but not below `g.r_start` nor above `g.r_max`) instead of `g.r_max`;
/// spheres past the end of `caps` to `g.r_max`.
pub fn grow_spheres_within(surface: &[[f64; 3]], caps: &[f64], g: &Growing) -> Vec<Sphere> {
    let n = surface.len();
    let r_max: Vec<f64> = (0..n)
        .map(|i| {
            caps.get(i)
                .map_or(g.r_max, |&c| c.max(g.r_start).min(g.r_max))
        })
        .collect();
    // Only spheres whose surface points lie within 4·r_max can ever overlap: a centre
    // sits at most r_max behind its point, and overlapping centres are at most 2·r_max
    // apart.
    let reach = 4.0 * g.r_max.max(g.r_start);
    let neighbours: Vec<Vec<usize>> = (0..n)
        .map(|i| {
            (0..n)
                .filter(|&k| k != i && dist(&surface[i], &surface[k]) < reach)
                .collect()
        })
        .collect();
    let mut r = vec![g.r_start; n];
    let mut c: Vec<[f64; 3]> = surface.iter().map(|x| centre(x, g.r_start)).collect();
    let mut next = r.clone();
    for _ in 0..g.max_iterations {
        let mut changed = false;
        for i in 0..n {
            let gamma = neighbours[i]
                .iter()
                .map(|&k| r[i] + r[k] - dist(&c[i], &c[k]))
                .fold(f64::NEG_INFINITY, f64::max);
            let ri = r[i];
            let cap = r_max[i];
            next[i] = if gamma <= g.overlap_allowed * ri && ri <= cap {
                (ri + g.grow_mm).min(cap.max(g.r_start))
            } else if gamma > g.overlap_allowed * ri {
                (ri - g.shrink * gamma).max(0.0)
            } else {
                cap
            };
            changed |= (next[i] - ri).abs() > 1e-3;
        }
        std::mem::swap(&mut r, &mut next);
        for (ci, (x, ri)) in c.iter_mut().zip(surface.iter().zip(&r)) {
            *ci = centre(x, *ri);
        }
        if !changed {
            break;
        }
    }
    c.into_iter()
        .zip(r)
        .map(|(centre, r)| Sphere { centre, r })
        .collect()
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_protocol::capture::Intrinsics;

    #[test]
    fn edge_distance_is_euclidean_to_the_nearest_outside_pixel() {
        // A 7 × 5 block inside a 9 × 7 image: brute force against the transform.
        let (w, h) = (9usize, 7usize);
        let inside: Vec<bool> = (0..w * h)
            .map(|i| (1..8).contains(&(i % w)) && (1..6).contains(&(i / w)) && i != 3 * w + 5)
            .collect();
        let d = edge_distance(&inside, w as u32, h as u32);
        for i in 0..w * h {
            let want = if inside[i] {
                // Nearest outside pixel, the border beyond the image included.
                let (u, v) = ((i % w) as f64, (i / w) as f64);
                let mut best = u.min(v).min(w as f64 - 1.0 - u).min(h as f64 - 1.0 - v) + 1.0;
                for (j, _) in inside.iter().enumerate().filter(|(_, &x)| !x) {
                    let (a, b) = ((j % w) as f64, (j / w) as f64);
                    best = best.min(((a - u).powi(2) + (b - v).powi(2)).sqrt());
                }
                best
            } else {
                0.0
            };
            assert!(
                (f64::from(d[i]) - want).abs() < 1e-5,
                "pixel {i}: {} vs {want}",
                d[i]
            );
        }
        assert!(edge_distance(&[true; 3], 2, 2).is_empty());
        // A mask that is all inside: the distance to the image border.
        let all = edge_distance(&[true; 25], 5, 5);
        assert_eq!(all[12], 3.0);
        assert_eq!(all[0], 1.0);
    }

    #[test]
    fn back_projection_inverts_the_pinhole() {
        let k = Intrinsics::from_fov(640, 480, 58.5, 46.6);
        let x = back_project(k.cx + 100.0, k.cy - 50.0, 350.0, &k);
        assert!((k.fx * x[0] / x[2] - 100.0).abs() < 1e-9);
        assert!((k.fy * x[1] / x[2] + 50.0).abs() < 1e-9);
        assert_eq!(x[2], 350.0);
    }

    #[test]
    fn two_peaks_on_one_spot_squeeze_each_other_to_nothing() {
        // The case the detector drops: spheres of (nearly) one surface point overlap
        // by more than half a radius at any radius.
        let s = grow_spheres(
            &[[0.0, 0.0, 350.0], [0.05, 0.0, 350.0]],
            &Growing::default(),
        );
        assert!(s.iter().all(|b| b.r < 0.05), "{s:?}");
    }

    #[test]
    fn a_lone_berry_grows_to_the_largest_radius() {
        let s = grow_spheres(&[[0.0, 0.0, 350.0]], &Growing::default());
        assert!((s[0].r - 10.0).abs() < 1e-9, "{}", s[0].r);
        // Its centre lies behind the surface point along the viewing ray.
        assert!((s[0].centre[2] - 360.0).abs() < 1e-9);
    }

    #[test]
    fn touching_berries_stop_growing_where_they_overlap_by_half_a_radius() {
        // Surface points of two berries 12 mm apart side by side at 350 mm: they grow
        // until they overlap by about half a radius, 2r − 12 ≈ r/2, r ≈ 8 mm.
        let s = grow_spheres(
            &[[-6.0, 0.0, 350.0], [6.0, 0.0, 350.0]],
            &Growing::default(),
        );
        for b in &s {
            assert!((7.5..8.6).contains(&b.r), "{}", b.r);
        }
        let gap = ((s[0].centre[0] - s[1].centre[0]).powi(2)
            + (s[0].centre[2] - s[1].centre[2]).powi(2))
        .sqrt();
        let overlap = s[0].r + s[1].r - gap;
        assert!((overlap / s[0].r - 0.5).abs() < 0.1, "overlap {overlap}");
        // Far apart they do not interact.
        let far = grow_spheres(
            &[[-50.0, 0.0, 350.0], [50.0, 0.0, 350.0]],
            &Growing::default(),
        );
        assert!(far.iter().all(|b| (b.r - 10.0).abs() < 1e-9));
        assert!(grow_spheres(&[], &Growing::default()).is_empty());
    }
}
