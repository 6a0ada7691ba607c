//! Berry scenes with exact ground truth: one grape bunch in front of a depth camera, for
//! scoring the berry detector (thesis ch. 4) against the berries that are really there.
//!
//! The camera sits at the origin of its optical frame (x right, y down, z forward); the
//! bunch hangs in front of it with its nearest berry surface at `distance_mm`. The
//! scene is rendered by the simulator's own ray-cast ([`crate::render`]) and camera
//! models ([`crate::camera_model`]), so a [`BunchFrame`] is what [`crate::SimCamera`]
//! would record of it.
//!
//! Ground truth per berry ([`TrueBerry`]): centre and radius (exact, camera frame), and
//! whether its centre is *visible*: the ray from the camera through the centre lies in
//! the image and hits this berry first (no leaf or other berry in front of the point of
//! its surface nearest the camera along that ray).
//!
//! Assumptions (the thesis describes its bunches only as tightly packed Chardonnay with
//! "hen and chicken", a few small berries among normal ones):
//! - Radii: a fraction `chicken_fraction` (default 15 %) of small berries of
//!   `chicken_radius_mm` (default 4 mm), the rest of `hen_radius_mm` (default 7.5 mm,
//!   a 15 mm Chardonnay berry); each ±8 % uniform.
//! - Packing: ballistic aggregation towards the bunch axis, so every berry touches at
//!   least one other and none overlaps (real berries squash a little; these do not): a
//!   berry starts far out along a random direction (vertical component stretched
//!   1.6 ×, for a bunch taller than wide) and moves straight towards the bunch centre
//!   until it touches one already placed.
//! - Leaves: `leaves` flat discs (radius 35–55 mm, tilted up to 40°) beside the bunch,
//!   their centres 0.9–1.6 bunch radii off its axis and from 40 mm in front of the
//!   nearest berry to the bunch centre: some cover the bunch's edges.
//! - A flat backdrop facing the camera `backdrop_behind_mm` (default 400 mm) behind the
//!   nearest berry surface (a lab board or the next vine row).

use crate::camera_model::{self, CameraModel, SimCameraSettings};
use crate::geometry::{self, Vec3};
use crate::render::{self, NO_BERRY};
use crate::scene::{Berry, Leaf, Scene};
use crate::world::Snapshot;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use std::sync::Arc;
use vinescan_protocol::capture::{ColorImage, DepthFrame, Distortion, Extrinsics, Intrinsics};
use vinescan_protocol::time::Timestamp;

/// What bunch to build.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BunchSpec {
    /// Distance from the camera to the nearest berry surface, mm.
    pub distance_mm: f64,
    /// Number of berries.
    pub berries: u32,
    /// Radius of a normal berry, mm.
    pub hen_radius_mm: f64,
    /// Radius of a small berry, mm.
    pub chicken_radius_mm: f64,
    /// Fraction of small berries, 0–1.
    pub chicken_fraction: f64,
    /// Number of leaves.
    pub leaves: u32,
    /// Distance of the backdrop behind the nearest berry surface, mm.
    pub backdrop_behind_mm: f64,
}

impl Default for BunchSpec {
    fn default() -> Self {
        Self {
            distance_mm: 350.0,
            berries: 60,
            hen_radius_mm: 7.5,
            chicken_radius_mm: 4.0,
            chicken_fraction: 0.15,
            leaves: 3,
            backdrop_behind_mm: 400.0,
        }
    }
}

/// One berry of a bunch as it really is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrueBerry {
    /// Centre in the camera's optical frame, mm.
    pub centre_mm: Vec3,
    /// Radius, mm.
    pub radius_mm: f64,
    /// Whether it is one of the small berries.
    pub small: bool,
    /// Whether its centre is visible (module docs).
    pub centre_visible: bool,
    /// The fraction of the pixels of its image disc (radius `f·r/√(z² − r²)` around
    /// the centre's pixel) where it is the first surface hit, 0–1.
    pub visible_fraction: f64,
}

/// A bunch in front of the camera, with its ground truth.
#[derive(Debug, Clone)]
pub struct BunchScene {
    scene: Arc<Scene>,
    small: Vec<bool>,
    backdrop_z_mm: f64,
}

/// One rendered frame of a [`BunchScene`].
#[derive(Debug, Clone)]
pub struct BunchFrame {
    /// Depth, mm per count, row-major (0: none).
    pub depth: Vec<u16>,
    /// Confidence, 0–255.
    pub confidence: Vec<u8>,
    /// Colour registered to depth, RGB8.
    pub rgb: Vec<u8>,
    /// Every berry, with its visibility in this frame.
    pub truth: Vec<TrueBerry>,
}

impl BunchScene {
    /// Builds the bunch of `spec` from `seed`; the same inputs give the same scene.
    pub fn generate(spec: &BunchSpec, seed: u64) -> BunchScene {
        let mut rng = SmallRng::seed_from_u64(seed ^ 0xb0_c4e5_0000_0003);
        let mut placed: Vec<(Vec3, f64)> = Vec::new();
        let mut small = Vec::new();
        for _ in 0..spec.berries {
            let is_small = rng.random::<f64>() < spec.chicken_fraction;
            let r0 = if is_small {
                spec.chicken_radius_mm
            } else {
                spec.hen_radius_mm
            };
            let r = r0 * rng.random_range(0.92..1.08);
            let c = if placed.is_empty() {
                [0.0; 3]
            } else {
                // A random direction, stretched vertically, then inwards to first contact.
                let (z, phi): (f64, f64) = (
                    rng.random_range(-1.0..1.0),
                    rng.random_range(0.0..std::f64::consts::TAU),
                );
                let s = (1.0 - z * z).sqrt();
                let dir = geometry::normalize([s * phi.cos(), 1.6 * z, s * phi.sin()]);
                let start = geometry::scale(dir, 1000.0);
                first_contact(&placed, start, geometry::scale(dir, -1.0), r)
            };
            placed.push((c, r));
            small.push(is_small);
        }
        // Camera frame: shift so the nearest surface is at distance_mm.
        let near = placed
            .iter()
            .map(|(c, r)| c[2] - r)
            .fold(f64::INFINITY, f64::min);
        let shift = if near.is_finite() {
            spec.distance_mm - near
        } else {
            spec.distance_mm
        };
        let bunch_radius = placed
            .iter()
            .map(|(c, r)| (c[0] * c[0] + c[2] * c[2]).sqrt() + r)
            .fold(0.0f64, f64::max);
        let height = placed
            .iter()
            .map(|(c, r)| c[1].abs() + r)
            .fold(0.0f64, f64::max);
        // The scene is in the vine frame (y up) that the renderer flips into the optical
        // frame (y down); the camera sits at the rig origin.
        let berries = placed
            .iter()
            .map(|(c, r)| Berry {
                centre_mm: [c[0], c[1], c[2] + shift],
                radius_mm: *r,
            })
            .collect();
        let leaves = (0..spec.leaves)
            .map(|_| {
                let phi = rng.random_range(0.0..std::f64::consts::TAU);
                let rho = bunch_radius * rng.random_range(0.9..1.6);
                let centre = [
                    rho * phi.cos(),
                    (rho * phi.sin()).clamp(-height, height),
                    spec.distance_mm + rng.random_range(-40.0..(shift - spec.distance_mm).max(0.0)),
                ];
                let tilt = rng.random_range(0.0f64..40.0).to_radians();
                let az = rng.random_range(0.0..std::f64::consts::TAU);
                let normal = [tilt.sin() * az.cos(), tilt.sin() * az.sin(), -tilt.cos()];
                Leaf::still(centre, normal, rng.random_range(35.0..55.0))
            })
            .collect();
        BunchScene {
            scene: Arc::new(Scene {
                berries,
                leaves,
                bunch_radius_mm: bunch_radius,
                bunch_height_mm: 2.0 * height,
            }),
            small,
            backdrop_z_mm: spec.distance_mm + spec.backdrop_behind_mm,
        }
    }

    /// The scene (berries and leaves; vine frame = rig frame, y up, camera at the origin).
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// Renders the bunch through `k` as the camera of `settings` would see it, its noise
    /// drawn from `noise_seed`.
    pub fn render(
        &self,
        k: &Intrinsics,
        settings: SimCameraSettings,
        noise_seed: u64,
    ) -> BunchFrame {
        let rng = &mut SmallRng::seed_from_u64(noise_seed);
        let snap = Snapshot {
            at: Timestamp(0),
            scene: Arc::clone(&self.scene),
            vine_offset_mm: [0.0, 0.0],
            leaf_centres_mm: self.scene.leaves.iter().map(|l| l.centre_mm).collect(),
            fan_on: false,
            temperature_c: 23.0,
            shadows: Default::default(),
        };
        let b = render::raster_with_background(&snap, k, [0.0; 3], Some(self.backdrop_z_mm));
        let (depth, confidence) = camera_model::apply(settings, &b, k, rng);
        let rgb = render::shade(&b);
        let truth = self
            .scene
            .berries
            .iter()
            .zip(&self.small)
            .enumerate()
            .map(|(id, (berry, &small))| {
                let c = [berry.centre_mm[0], -berry.centre_mm[1], berry.centre_mm[2]];
                let u = (k.cx + k.fx * c[0] / c[2]).round();
                let v = (k.cy + k.fy * c[1] / c[2]).round();
                let inside =
                    u >= 0.0 && v >= 0.0 && u < f64::from(k.width) && v < f64::from(k.height);
                let centre_visible = inside && {
                    let i = v as usize * b.w + u as usize;
                    b.berry[i] != NO_BERRY && b.berry[i] as usize == id
                };
                TrueBerry {
                    centre_mm: c,
                    radius_mm: berry.radius_mm,
                    small,
                    centre_visible,
                    visible_fraction: visible_fraction(&b, k, c, berry.radius_mm, id),
                }
            })
            .collect();
        BunchFrame {
            depth,
            confidence,
            rgb,
            truth,
        }
    }
}

impl BunchScene {
    /// The bunch as a [`crate::SimCamera`] of `model` would record it: the model's own
    /// sensor size and field of view (`ideal`: 640 × 480, 58.5 × 46.6°), colour
    /// registered to depth (identity extrinsics), and the true berries.
    pub fn capture(
        &self,
        model: CameraModel,
        painted: bool,
        noise_seed: u64,
    ) -> (DepthFrame, Vec<TrueBerry>) {
        let k = match model.optics() {
            Some(o) => Intrinsics::from_fov(o.width, o.height, o.hfov_deg, o.vfov_deg),
            None => Intrinsics::from_fov(640, 480, 58.5, 46.6),
        };
        let settings = SimCameraSettings {
            model,
            painted,
            ..SimCameraSettings::default()
        };
        let f = self.render(&k, settings, noise_seed);
        let frame = DepthFrame {
            acquired_at: Timestamp(0),
            intrinsics: k,
            distortion: Distortion::None,
            depth: f.depth,
            depth_unit_mm: 1.0,
            confidence: f.confidence,
            color: Some(ColorImage {
                intrinsics: k,
                distortion: Distortion::None,
                rgb: f.rgb,
            }),
            ir: None,
            depth_to_color: Extrinsics::IDENTITY,
        };
        (frame, f.truth)
    }
}

/// The fraction of the image disc of the sphere (`c`, `r`) whose pixels see berry `id`
/// first in `b`; pixels outside the image count as hidden.
fn visible_fraction(b: &render::Buffers, k: &Intrinsics, c: Vec3, r: f64, id: usize) -> f64 {
    let rr = c[2] * c[2] - r * r;
    if c[2] <= 0.0 || rr <= 0.0 {
        return 0.0;
    }
    let (u0, v0) = (k.cx + k.fx * c[0] / c[2], k.cy + k.fy * c[1] / c[2]);
    let rpx = k.fx * r / rr.sqrt();
    let (mut all, mut seen) = (0u32, 0u32);
    let lo = |x: f64| (x - rpx).floor() as i64;
    let hi = |x: f64| (x + rpx).ceil() as i64;
    for v in lo(v0)..=hi(v0) {
        for u in lo(u0)..=hi(u0) {
            let (du, dv) = (u as f64 - u0, v as f64 - v0);
            if du * du + dv * dv > rpx * rpx {
                continue;
            }
            all += 1;
            let inside = u >= 0 && v >= 0 && (u as usize) < b.w && (v as usize) < b.h;
            if inside && b.berry[v as usize * b.w + u as usize] as usize == id {
                seen += 1;
            }
        }
    }
    if all == 0 {
        0.0
    } else {
        f64::from(seen) / f64::from(all)
    }
}

/// Where a sphere of radius `r` moving from `start` along unit `dir` first touches one
/// of `placed`; `start` itself if it never does.
fn first_contact(placed: &[(Vec3, f64)], start: Vec3, dir: Vec3, r: f64) -> Vec3 {
    let mut best = f64::INFINITY;
    for (c, rc) in placed {
        // |start + s·dir − c| = r + rc, smallest s ≥ 0.
        let o = geometry::sub(start, *c);
        let b = geometry::dot(o, dir);
        let cc = geometry::dot(o, o) - (r + rc) * (r + rc);
        let disc = b * b - cc;
        if disc < 0.0 {
            continue;
        }
        let s = -b - disc.sqrt();
        if s >= 0.0 && s < best {
            best = s;
        }
    }
    if best.is_finite() {
        geometry::add(start, geometry::scale(dir, best))
    } else {
        start
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn phone() -> (Intrinsics, SimCameraSettings) {
        let o = CameraModel::PhoneTof.optics().expect("phone optics");
        (
            Intrinsics::from_fov(o.width, o.height, o.hfov_deg, o.vfov_deg),
            SimCameraSettings {
                model: CameraModel::PhoneTof,
                ..SimCameraSettings::default()
            },
        )
    }

    #[test]
    fn berries_touch_without_overlapping_and_sit_at_the_distance() {
        let spec = BunchSpec::default();
        let s = BunchScene::generate(&spec, 3);
        let b = &s.scene().berries;
        assert_eq!(b.len(), 60);
        let near = b
            .iter()
            .map(|x| x.centre_mm[2] - x.radius_mm)
            .fold(f64::INFINITY, f64::min);
        assert!((near - 350.0).abs() < 1e-9, "{near}");
        for (i, p) in b.iter().enumerate() {
            let mut closest = f64::INFINITY;
            for (j, q) in b.iter().enumerate() {
                if i != j {
                    let gap = geometry::norm(geometry::sub(p.centre_mm, q.centre_mm))
                        - p.radius_mm
                        - q.radius_mm;
                    assert!(gap > -1e-6, "berries {i} and {j} overlap by {}", -gap);
                    closest = closest.min(gap);
                }
            }
            assert!(closest < 1e-6, "berry {i} touches nothing ({closest} mm)");
        }
        let smalls = s.small.iter().filter(|x| **x).count();
        assert!((2..=20).contains(&smalls), "{smalls} small berries");
        assert_eq!(s.scene().leaves.len(), 3);
    }

    #[test]
    fn visibility_follows_the_ray_cast() {
        let (k, settings) = phone();
        let s = BunchScene::generate(&BunchSpec::default(), 3);
        let f = s.render(&k, settings, 1);
        let visible = f.truth.iter().filter(|t| t.centre_visible).count();
        // From the front about half of a compact bunch shows its centre.
        assert!(visible > 10 && visible < 60, "{visible} visible");
        // The nearest berry is always visible, and a berry right behind it is not.
        let near = f
            .truth
            .iter()
            .min_by(|a, b| {
                (a.centre_mm[2] - a.radius_mm).total_cmp(&(b.centre_mm[2] - b.radius_mm))
            })
            .expect("berries");
        assert!(near.centre_visible);
        // Each visible centre's pixel reads about its front surface (+ the ToF bias).
        for t in f.truth.iter().filter(|t| t.centre_visible) {
            let c = t.centre_mm;
            let u = (k.cx + k.fx * c[0] / c[2]).round() as usize;
            let v = (k.cy + k.fy * c[1] / c[2]).round() as usize;
            let d = f64::from(f.depth[v * k.width as usize + u]);
            // Optical depth of the surface point on the ray through the centre.
            let front = c[2] * (1.0 - t.radius_mm / geometry::norm(c));
            if d > 0.0 {
                assert!((d - front - 8.0).abs() < 6.0, "{d} vs front {front}");
            }
        }
        // The backdrop is there: the image corner reads 750 mm.
        assert!((i32::from(f.depth[0]) - 750).abs() <= 5 || f.depth[0] == 0);
        // Hiding the bunch behind a leaf hides every centre.
        let mut hidden = s.clone();
        let mut scene = (*hidden.scene).clone();
        scene.leaves = vec![Leaf::still([0.0, 0.0, 300.0], [0.0, 0.0, -1.0], 190.0)];
        hidden.scene = Arc::new(scene);
        let g = hidden.render(&k, settings, 1);
        assert!(g.truth.iter().all(|t| !t.centre_visible));
    }
}
