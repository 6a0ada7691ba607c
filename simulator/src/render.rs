//! Ray-casting of the scene into a depth camera's image, for [`crate::SimCamera`].
//!
//! Each berry (sphere) and leaf (disc) is projected to its screen bounding box and only
//! the pixels inside are ray-cast, keeping the nearest hit per pixel (z-buffer).
//!
//! Camera frame: the camera sits at `devices.camera.mount_mm` in the rig frame looking
//! along +z, optical x right, optical y *down* (rig y up). Depth is the optical z.
//!
//! Assumptions:
//! - Depth noise: white Gaussian, 1 mm RMS (ToF-like, cf. Kinect V2 ≈ 1 mm, thesis ch. 3).
//! - ToF-like berry bias: berries read [`BERRY_DEPTH_BIAS_MM`] (8 mm) deeper than their
//!   surface (light scattering inside the berry, thesis ch. 3); leaves read true.
//! - Confidence: `255·cos θ` of the angle between the surface normal and the viewing ray
//!   (at least 8), so it falls at grazing angles and berry edges; 0 where there is no
//!   depth. Returns beyond [`MAX_RANGE_MM`] are dropped (0), like a camera's range limit.
//! - Colour is registered to depth (same pixels, identity extrinsics) and Lambert-shaded:
//!   berries dark purple, leaves green, background dark grey (a berry scene's backdrop,
//!   [`raster_with_background`], light grey; it reflects like a leaf in the infrared).

use crate::geometry::{self, Vec3};
use crate::world::Snapshot;
use rand::rngs::SmallRng;
use rand_distr::{Distribution, StandardNormal};
use vinescan_protocol::capture::Intrinsics;

/// Depth bias of berries, mm (ToF/LiDAR on grapes, thesis ch. 3).
pub const BERRY_DEPTH_BIAS_MM: f64 = 8.0;
/// Farthest depth the camera reports, mm.
pub const MAX_RANGE_MM: f64 = 3000.0;
/// RMS depth noise, mm.
pub const DEPTH_NOISE_MM: f64 = 1.0;
/// Closest a surface may be to be rendered, mm.
const NEAR_MM: f64 = 100.0;

const BERRY_RGB: [f64; 3] = [70.0, 25.0, 85.0];
const LEAF_RGB: [f64; 3] = [45.0, 125.0, 35.0];
const BACKGROUND_RGB: [u8; 3] = [40, 40, 40];
/// The backdrop of a berry scene: light grey board.
const BACKDROP_RGB: [f64; 3] = [170.0, 170.0, 165.0];

/// What a pixel's ray hit first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Material {
    /// Nothing within range.
    None,
    /// The flat background behind a berry scene ([`raster_with_background`]).
    Background,
    /// A berry (sphere).
    Berry,
    /// A leaf (disc).
    Leaf,
}

/// One rendered frame (the pre-model renderer's output, kept for the regression test).
#[cfg(test)]
pub(crate) struct Rendered {
    pub(crate) depth: Vec<u16>,
    pub(crate) confidence: Vec<u8>,
    pub(crate) rgb: Option<Vec<u8>>,
}

/// The ideal ray-cast of one frame, before any camera's error character: true optical
/// depth, cosine of incidence and material per pixel (row-major).
#[derive(Debug, Clone)]
pub(crate) struct Buffers {
    pub(crate) w: usize,
    pub(crate) h: usize,
    /// Optical z of the nearest hit, mm (`INFINITY` where nothing was hit).
    pub(crate) z: Vec<f32>,
    /// Cosine of the angle between the surface normal and the viewing ray.
    pub(crate) cos: Vec<f32>,
    pub(crate) material: Vec<Material>,
    /// Index of the berry hit first (in `scene.berries`), [`NO_BERRY`] elsewhere.
    pub(crate) berry: Vec<u32>,
}

/// The [`Buffers::berry`] of a pixel whose first hit is not a berry.
pub(crate) const NO_BERRY: u32 = u32::MAX;

/// Pixel bounding box `(u0, u1, v0, v1)` (inclusive) of a sphere of radius `r` centred at
/// camera-frame `c`, or `None` if it is behind the near plane or off the image.
fn bbox(k: &Intrinsics, c: Vec3, r: f64) -> Option<(usize, usize, usize, usize)> {
    if c[2] - r < NEAR_MM {
        return None;
    }
    let span = |x: f64| -> (f64, f64) {
        let cands = [
            (x - r) / (c[2] - r),
            (x - r) / (c[2] + r),
            (x + r) / (c[2] - r),
            (x + r) / (c[2] + r),
        ];
        let lo = cands.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = cands.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo, hi)
    };
    let (xl, xh) = span(c[0]);
    let (yl, yh) = span(c[1]);
    let (u0, u1) = ((k.cx + k.fx * xl).floor(), (k.cx + k.fx * xh).ceil());
    let (v0, v1) = ((k.cy + k.fy * yl).floor(), (k.cy + k.fy * yh).ceil());
    let (w, h) = (f64::from(k.width), f64::from(k.height));
    if u1 < 0.0 || v1 < 0.0 || u0 >= w || v0 >= h {
        return None;
    }
    Some((
        u0.max(0.0) as usize,
        u1.min(w - 1.0) as usize,
        v0.max(0.0) as usize,
        v1.min(h - 1.0) as usize,
    ))
}

impl Buffers {
    fn ray(k: &Intrinsics, u: usize, v: usize) -> Vec3 {
        [(u as f64 - k.cx) / k.fx, (v as f64 - k.cy) / k.fy, 1.0]
    }

    fn put(&mut self, i: usize, z: f64, cos: f64, m: Material, berry: u32) {
        if (z as f32) < self.z[i] {
            self.z[i] = z as f32;
            self.cos[i] = cos as f32;
            self.material[i] = m;
            self.berry[i] = berry;
        }
    }

    fn sphere(&mut self, k: &Intrinsics, c: Vec3, r: f64, id: u32) {
        let Some((u0, u1, v0, v1)) = bbox(k, c, r) else {
            return;
        };
        let cc = geometry::dot(c, c) - r * r;
        for v in v0..=v1 {
            for u in u0..=u1 {
                let d = Self::ray(k, u, v);
                let a = geometry::dot(d, d);
                let b = geometry::dot(d, c);
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    continue;
                }
                let t = (b - disc.sqrt()) / a;
                if t <= 0.0 {
                    continue;
                }
                let n = geometry::scale(geometry::sub(geometry::scale(d, t), c), 1.0 / r);
                let cos = (-geometry::dot(n, d) / a.sqrt()).clamp(0.0, 1.0);
                self.put(v * self.w + u, t, cos, Material::Berry, id);
            }
        }
    }

    fn disc(&mut self, k: &Intrinsics, c: Vec3, normal: Vec3, r: f64) {
        let Some((u0, u1, v0, v1)) = bbox(k, c, r) else {
            return;
        };
        let nc = geometry::dot(normal, c);
        for v in v0..=v1 {
            for u in u0..=u1 {
                let d = Self::ray(k, u, v);
                let denom = geometry::dot(normal, d);
                if denom.abs() < 1e-9 {
                    continue;
                }
                let t = nc / denom;
                if t <= 0.0 {
                    continue;
                }
                let p = geometry::scale(d, t);
                let off = geometry::sub(p, c);
                if geometry::dot(off, off) > r * r {
                    continue;
                }
                let cos = denom.abs() / geometry::norm(d);
                self.put(v * self.w + u, t, cos, Material::Leaf, NO_BERRY);
            }
        }
    }
}

/// Rig frame to camera optical frame.
fn to_camera(p: Vec3, cam: Vec3) -> Vec3 {
    [p[0] - cam[0], -(p[1] - cam[1]), p[2] - cam[2]]
}

/// Ray-casts `snap` seen from `camera_mm` (rig frame) through `k`: no noise, no bias.
pub(crate) fn raster(snap: &Snapshot, k: &Intrinsics, camera_mm: Vec3) -> Buffers {
    raster_with_background(snap, k, camera_mm, None)
}

/// [`raster`], plus, if `background_z_mm` is given, a flat background facing the
/// camera at that optical depth behind everything (the backdrop of a berry scene).
pub(crate) fn raster_with_background(
    snap: &Snapshot,
    k: &Intrinsics,
    camera_mm: Vec3,
    background_z_mm: Option<f64>,
) -> Buffers {
    let (w, h) = (k.width as usize, k.height as usize);
    let mut b = Buffers {
        w,
        h,
        z: vec![f32::INFINITY; w * h],
        cos: vec![0.0; w * h],
        material: vec![Material::None; w * h],
        berry: vec![NO_BERRY; w * h],
    };
    for (id, berry) in snap.scene.berries.iter().enumerate() {
        b.sphere(
            k,
            to_camera(snap.to_rig(berry.centre_mm), camera_mm),
            berry.radius_mm,
            u32::try_from(id).unwrap_or(NO_BERRY),
        );
    }
    for (leaf, centre) in snap.scene.leaves.iter().zip(&snap.leaf_centres_mm) {
        let n = [leaf.normal[0], -leaf.normal[1], leaf.normal[2]];
        b.disc(k, to_camera(*centre, camera_mm), n, leaf.radius_mm);
    }
    if let Some(zb) = background_z_mm.filter(|z| *z > NEAR_MM) {
        for v in 0..h {
            for u in 0..w {
                let d = Buffers::ray(k, u, v);
                b.put(
                    v * w + u,
                    zb,
                    1.0 / geometry::norm(d),
                    Material::Background,
                    NO_BERRY,
                );
            }
        }
    }
    b
}

/// The confidence of the ideal camera: `255·cos θ`, at least 8.
pub(crate) fn cos_confidence(cos: f32) -> u8 {
    (255.0 * f64::from(cos)).round().clamp(8.0, 255.0) as u8
}

/// The ideal camera's depth and confidence (the module's assumptions: white 1 mm noise,
/// 8 mm berry bias, `cos θ` confidence, range limit).
pub(crate) fn ideal_depth(b: &Buffers, rng: &mut SmallRng) -> (Vec<u16>, Vec<u8>) {
    let mut depth = vec![0u16; b.w * b.h];
    let mut confidence = vec![0u8; b.w * b.h];
    for i in 0..b.w * b.h {
        let m = b.material[i];
        if m != Material::None {
            let bias = if m == Material::Berry {
                BERRY_DEPTH_BIAS_MM
            } else {
                0.0
            };
            let noise: f64 = StandardNormal.sample(rng);
            let z = f64::from(b.z[i]) + bias + DEPTH_NOISE_MM * noise;
            if z > 0.0 && z <= MAX_RANGE_MM {
                depth[i] = z.round() as u16;
                confidence[i] = cos_confidence(b.cos[i]);
            }
        }
    }
    (depth, confidence)
}

/// The registered colour image, Lambert-shaded.
pub(crate) fn shade(b: &Buffers) -> Vec<u8> {
    let mut rgb = vec![0u8; 3 * b.w * b.h];
    for i in 0..b.w * b.h {
        let m = b.material[i];
        let base = match m {
            Material::None => None,
            Material::Berry => Some(BERRY_RGB),
            Material::Leaf => Some(LEAF_RGB),
            Material::Background => Some(BACKDROP_RGB),
        };
        let shade_rgb = base.map_or(BACKGROUND_RGB, |base| {
            let s = 0.35 + 0.65 * f64::from(b.cos[i]);
            base.map(|c| (c * s).round().clamp(0.0, 255.0) as u8)
        });
        rgb[3 * i..3 * i + 3].copy_from_slice(&shade_rgb);
    }
    rgb
}

/// Renders `snap` seen from `camera_mm` (rig frame) through `k` as the ideal camera.
#[cfg(test)]
pub(crate) fn render(
    snap: &Snapshot,
    k: &Intrinsics,
    camera_mm: Vec3,
    color: bool,
    rng: &mut SmallRng,
) -> Rendered {
    let b = raster(snap, k, camera_mm);
    let (depth, confidence) = ideal_depth(&b, rng);
    Rendered {
        depth,
        confidence,
        rgb: color.then(|| shade(&b)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::World;
    use rand::SeedableRng;
    use vinescan_protocol::capture::Position;
    use vinescan_protocol::config::WorldConfig;
    use vinescan_protocol::time::Timestamp;

    /// The renderer as it was before camera models (commit 0d2925d), kept verbatim to
    /// prove the `ideal` model still draws the same frames bit for bit.
    fn legacy_render(
        snap: &Snapshot,
        k: &Intrinsics,
        camera_mm: Vec3,
        color: bool,
        rng: &mut SmallRng,
    ) -> Rendered {
        let (w, h) = (k.width as usize, k.height as usize);
        let mut b = Buffers {
            w,
            h,
            z: vec![f32::INFINITY; w * h],
            cos: vec![0.0; w * h],
            material: vec![Material::None; w * h],
            berry: vec![NO_BERRY; w * h],
        };
        for berry in &snap.scene.berries {
            b.sphere(
                k,
                to_camera(snap.to_rig(berry.centre_mm), camera_mm),
                berry.radius_mm,
                0,
            );
        }
        for (leaf, centre) in snap.scene.leaves.iter().zip(&snap.leaf_centres_mm) {
            let n = [leaf.normal[0], -leaf.normal[1], leaf.normal[2]];
            b.disc(k, to_camera(*centre, camera_mm), n, leaf.radius_mm);
        }
        let mut depth = vec![0u16; w * h];
        let mut confidence = vec![0u8; w * h];
        let mut rgb = color.then(|| vec![0u8; 3 * w * h]);
        for i in 0..b.w * b.h {
            let m = b.material[i];
            let mut shade_rgb = BACKGROUND_RGB;
            if m != Material::None {
                let bias = if m == Material::Berry {
                    BERRY_DEPTH_BIAS_MM
                } else {
                    0.0
                };
                let noise: f64 = StandardNormal.sample(rng);
                let z = f64::from(b.z[i]) + bias + DEPTH_NOISE_MM * noise;
                if z > 0.0 && z <= MAX_RANGE_MM {
                    depth[i] = z.round() as u16;
                    confidence[i] = (255.0 * f64::from(b.cos[i])).round().clamp(8.0, 255.0) as u8;
                }
                let base = if m == Material::Berry {
                    BERRY_RGB
                } else {
                    LEAF_RGB
                };
                let s = 0.35 + 0.65 * f64::from(b.cos[i]);
                shade_rgb = base.map(|c| (c * s).round().clamp(0.0, 255.0) as u8);
            }
            if let Some(rgb) = rgb.as_mut() {
                rgb[3 * i..3 * i + 3].copy_from_slice(&shade_rgb);
            }
        }
        Rendered {
            depth,
            confidence,
            rgb,
        }
    }

    pub(crate) fn test_snapshot() -> Snapshot {
        let mut w = World::new(&WorldConfig::default(), 7, Timestamp(0));
        w.set_gantry_position(Position::new(700.0, 700.0));
        w.snapshot(Timestamp(0))
    }

    #[test]
    fn refactored_render_is_bit_identical_to_the_legacy_one() {
        let snap = test_snapshot();
        let k = Intrinsics::from_fov(640, 480, 58.5, 46.6);
        let cam = [0.0, 150.0, 0.0];
        let mut a = SmallRng::seed_from_u64(11);
        let mut b = SmallRng::seed_from_u64(11);
        for _ in 0..3 {
            let new = render(&snap, &k, cam, true, &mut a);
            let old = legacy_render(&snap, &k, cam, true, &mut b);
            assert!(new.depth.iter().any(|&d| d > 0));
            assert_eq!(new.depth, old.depth);
            assert_eq!(new.confidence, old.confidence);
            assert_eq!(new.rgb, old.rgb);
        }
    }
}
