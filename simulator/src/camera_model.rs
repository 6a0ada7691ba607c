//! Camera models for [`crate::SimCamera`]: the resolution, field of view and error
//! character of the depth cameras the thesis compares (ch. 2 Tables 2–3, ch. 3), applied
//! to the ideal ray-cast of [`crate::render`].
//!
//! Chosen by the sim camera's driver keys `devices.camera.model` (default `ideal`) and
//! `devices.camera.lighting` (default `indoor`), see [`SimCameraSettings`].
//!
//! From the thesis (FACTS.md, "Depth cameras"):
//! - Resolutions and fields of view of Kinect V1, Kinect V2, D415, Azure Kinect, L515
//!   (the first of the two FOVs the thesis gives where it gives two); the phone's
//!   640 × 480.
//! - Kinect V1 depth from disparity `z = f·b / ((p_off − Δp)/8)`, f = 580 px, b = 75 mm,
//!   p_off = 1090, Δp an integer: the depth step comes from this geometry alone
//!   ([`kinect_v1`]). Kinect V1 gives no depth in sunlight.
//! - ToF ≈ 1 mm quantisation (the 1 mm unit of the depth image); ≈ 8 mm depth bias on
//!   berries for ToF and LiDAR (the ray-cast knows which pixels hit a berry).
//! - Missing-scan percentages indoors / outdoors: D415 0.9 / 14, Kinect V1 20 / –,
//!   Kinect V2 14 / 12, Azure 4.2 / 4.6, L515 2.0 / 3.6.
//!
//! Assumptions (not in the thesis):
//! - `sun` uses the thesis's outdoor percentage; `shade` the mean of indoor and outdoor;
//!   Kinect V1 loses everything in `sun` and reads as indoors in `shade` (the thesis only
//!   says it fails in sunlight).
//! - The phone ToF (Samsung Note 10+): no FOV in the thesis, assumed 64 × 50°; its
//!   missing fractions assumed those of the other consumer ToF, Kinect V2 (14 / 12 %).
//! - Missing points are independent per pixel (seeded random dropout: depth 0,
//!   confidence 0), drawn among pixels that see a surface; no spatial clustering.
//! - Noise: ToF 1 mm RMS white (as the ideal camera); L515 0.5 mm RMS; Kinect V1
//!   0.1 px RMS on the disparity before it is rounded to 1/8 px; D415 the stereo law
//!   `σ = z²·s / (f·b)` with subpixel s = 0.08 px, baseline b = 55 mm (Intel's
//!   published D400 figures) and f the model's own focal length.
//! - Flying pixels (ToF only): a pixel whose depth differs from one of its 4-neighbours
//!   by more than [`FLYING_PIXEL_THRESHOLD_MM`] reads a mix `z + α·(z_n − z)`, α uniform
//!   in [0, 0.5), toward the neighbour `z_n` that differs most. Neighbours without a hit
//!   (the empty background) do not mix: there is nothing behind the vine in the scene.
//! - ToF/LiDAR confidence: the return amplitude law `ρ·cos θ / z²` relative to a
//!   reference return (ρ = 0.5 facing the camera at 1500 mm) that reads full confidence:
//!   `255·min(1, (ρ/0.5)·cos θ·(1500/z)²)`, at least 8; ρ = 0.3 for berries and 0.5 for
//!   leaves in the near infrared. Kinect V1 and D415 keep the ideal camera's `cos θ`.
//! - D415 smoothing: a 3 × 3 median over the pixels with depth (the matcher's
//!   aggregation window), which fills the valleys between berries.
//! - No berry bias for Kinect V1 and D415 (the thesis gives it for ToF and LiDAR); no
//!   extra noise in sunlight for any model, only loss; no multipath, no IR shadowing.
//!
//! - The pointed berry peak (ToF and LiDAR, [`berry_depth_bias_mm`]): a berry pixel
//!   reads `8 mm + tip·(350/z)·sin θ` deeper than its surface, θ the incidence angle
//!   (0 at the centre, 90° at the rim), tip 3 mm for ToF and 1.5 mm for LiDAR at 350 mm
//!   (assumed; the thesis gives the peak 7–8.5 mm behind the true surface at 350 mm,
//!   stronger closer, sharper with ToF). `painted = true` removes bias and peak.
//! - The infrared image (`ir = true`, [`infrared`]): the return of the camera's own
//!   illuminator by the same amplitude law, `ρ·cos θ·(1500/z)² / 0.5` of full scale
//!   (65535), clipped; 0 where nothing is hit; no noise, no sunlight, no speckle, and
//!   the same for every model (a Kinect V1's IR shows its dot pattern; not modelled).
//!
//! Not modelled: clustered holes; confidence maps of Kinect V1 and D415 (they
//! keep the ideal camera's `cos θ`); lens distortion and the colour camera's own
//! resolution and extrinsics (colour stays registered to depth). The depth image keeps
//! its 1 mm unit, so Kinect V1's 0.7 mm disparity step at 0.5 m shows as 1 mm steps
//! there (steps above 1 mm, from about 0.6 m on, show as they are).

use crate::geometry::Vec3;
use crate::render::{self, Buffers, Material, BERRY_DEPTH_BIAS_MM, MAX_RANGE_MM};
use crate::world::Snapshot;
use rand::rngs::SmallRng;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use vinescan_protocol::capture::Intrinsics;

/// Depth difference to a neighbour beyond which a ToF pixel mixes with it, mm (assumed).
pub const FLYING_PIXEL_THRESHOLD_MM: f64 = 30.0;

/// Which depth camera the simulated one imitates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CameraModel {
    /// The pinhole camera of [`crate::render`]: configured size and FOV, 1 mm noise,
    /// 8 mm berry bias, no missing points (the simulator's behaviour before models).
    #[default]
    Ideal,
    /// Microsoft Kinect V1 (structured light).
    KinectV1,
    /// Microsoft Kinect V2 (ToF).
    KinectV2,
    /// Microsoft Azure Kinect (ToF).
    AzureKinect,
    /// Intel RealSense D415 (active IR stereo).
    D415,
    /// Intel RealSense L515 (LiDAR).
    L515,
    /// A phone's ToF sensor (Samsung Note 10+).
    PhoneTof,
}

/// The light the camera works in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Lighting {
    /// Indoors (the thesis's lab figures).
    #[default]
    Indoor,
    /// Outdoors in shade (between the thesis's indoor and outdoor figures, assumed).
    Shade,
    /// Outdoors in sunlight (the thesis's outdoor figures).
    Sun,
}

/// The sim camera's driver keys in `[devices.camera]` (`kind = "sim"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimCameraSettings {
    /// `model`: which camera to imitate (default `ideal`).
    #[serde(default)]
    pub model: CameraModel,
    /// `lighting`: `indoor` (default), `shade` or `sun`.
    #[serde(default)]
    pub lighting: Lighting,
    /// `ir`: also image the camera's own active infrared, recorded on `/ir/image`
    /// (default false; [`infrared`]).
    #[serde(default)]
    pub ir: bool,
    /// `painted`: the berries are painted, as in the thesis's control experiment: no
    /// subsurface scattering, so ToF and LiDAR read their true surface, with neither
    /// the depth bias nor the pointed peak (default false).
    #[serde(default)]
    pub painted: bool,
}

/// A depth sensor's image size and fields of view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Optics {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Vertical field of view, degrees.
    pub vfov_deg: f64,
}

impl Optics {
    /// Pixel density at depth `z_mm`, px/mm² (thesis ch. 2 eq. 3–4):
    /// `Rx·Ry / (2·tan(h/2)·z · 2·tan(v/2)·z)`.
    pub fn pixel_density_per_mm2(&self, z_mm: f64) -> f64 {
        let wx = 2.0 * (self.hfov_deg.to_radians() / 2.0).tan() * z_mm;
        let wy = 2.0 * (self.vfov_deg.to_radians() / 2.0).tan() * z_mm;
        f64::from(self.width) * f64::from(self.height) / (wx * wy)
    }
}

/// How a model measures depth.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Technology {
    Ideal,
    StructuredLight,
    Stereo,
    Tof,
    Lidar,
}

impl CameraModel {
    /// Every model.
    pub const ALL: [CameraModel; 7] = [
        CameraModel::Ideal,
        CameraModel::KinectV1,
        CameraModel::KinectV2,
        CameraModel::AzureKinect,
        CameraModel::D415,
        CameraModel::L515,
        CameraModel::PhoneTof,
    ];

    /// The config name (`kinect-v1`, …).
    pub fn name(self) -> &'static str {
        match self {
            CameraModel::Ideal => "ideal",
            CameraModel::KinectV1 => "kinect-v1",
            CameraModel::KinectV2 => "kinect-v2",
            CameraModel::AzureKinect => "azure-kinect",
            CameraModel::D415 => "d415",
            CameraModel::L515 => "l515",
            CameraModel::PhoneTof => "phone-tof",
        }
    }

    /// The sensor's resolution and field of view (thesis ch. 2 Table 2; the phone's FOV
    /// assumed), or `None` for `ideal`, which takes the configured ones.
    pub fn optics(self) -> Option<Optics> {
        let o = |width, height, hfov_deg, vfov_deg| {
            Some(Optics {
                width,
                height,
                hfov_deg,
                vfov_deg,
            })
        };
        match self {
            CameraModel::Ideal => None,
            CameraModel::KinectV1 => o(640, 480, 58.5, 46.6),
            CameraModel::KinectV2 => o(512, 424, 70.6, 60.0),
            CameraModel::AzureKinect => o(1024, 1024, 120.0, 120.0),
            CameraModel::D415 => o(1280, 720, 69.4, 42.5),
            CameraModel::L515 => o(1024, 768, 70.0, 55.0),
            CameraModel::PhoneTof => o(640, 480, 64.0, 50.0),
        }
    }

    fn technology(self) -> Technology {
        match self {
            CameraModel::Ideal => Technology::Ideal,
            CameraModel::KinectV1 => Technology::StructuredLight,
            CameraModel::D415 => Technology::Stereo,
            CameraModel::KinectV2 | CameraModel::AzureKinect | CameraModel::PhoneTof => {
                Technology::Tof
            }
            CameraModel::L515 => Technology::Lidar,
        }
    }

    /// Fraction of the pixels seeing a surface that read no depth (module docs).
    pub fn missing_fraction(self, lighting: Lighting) -> f64 {
        // (indoor %, outdoor %); Kinect V1 outdoors handled below.
        let (indoor, outdoor) = match self {
            CameraModel::Ideal => (0.0, 0.0),
            CameraModel::KinectV1 => (20.0, 100.0),
            CameraModel::KinectV2 | CameraModel::PhoneTof => (14.0, 12.0),
            CameraModel::AzureKinect => (4.2, 4.6),
            CameraModel::D415 => (0.9, 14.0),
            CameraModel::L515 => (2.0, 3.6),
        };
        let pct = match (lighting, self) {
            (Lighting::Indoor, _) | (Lighting::Shade, CameraModel::KinectV1) => indoor,
            (Lighting::Shade, _) => (indoor + outdoor) / 2.0,
            (Lighting::Sun, _) => outdoor,
        };
        pct / 100.0
    }

    /// The depth bias the model adds to berries, mm: 8 mm for ToF, LiDAR and `ideal`,
    /// none for structured light and stereo (assumed).
    pub fn berry_bias_mm(self) -> f64 {
        match self.technology() {
            Technology::StructuredLight | Technology::Stereo => 0.0,
            _ => BERRY_DEPTH_BIAS_MM,
        }
    }

    /// How much deeper a berry's rim reads than its centre under the model, mm, at
    /// 350 mm (assumed: ToF 3 mm, LiDAR 1.5 mm, none for the others; the thesis says
    /// only that each berry shows a pointed peak, sharper with ToF than with LiDAR, and
    /// stronger closer). [`berry_depth_bias_mm`] applies it.
    pub fn berry_tip_mm(self) -> f64 {
        match self.technology() {
            Technology::Tof => 3.0,
            Technology::Lidar => 1.5,
            _ => 0.0,
        }
    }

    /// The smallest depth difference the model can report at `z_mm`, mm: Kinect V1's
    /// disparity step ([`kinect_v1::step_mm`]), otherwise the 1 mm unit of the image.
    pub fn depth_step_mm(self, z_mm: f64) -> f64 {
        match self.technology() {
            Technology::StructuredLight => kinect_v1::step_mm(z_mm).max(1.0),
            _ => 1.0,
        }
    }
}

/// Kinect V1 disparity geometry (thesis ch. 3): `z = f·b / ((p_off − Δp)/8)`.
pub mod kinect_v1 {
    /// Focal length, px.
    pub const FOCAL_PX: f64 = 580.0;
    /// Projector–camera baseline, mm.
    pub const BASELINE_MM: f64 = 75.0;
    /// Disparity offset, 1/8 px.
    pub const P_OFF: f64 = 1090.0;
    /// RMS disparity noise before rounding, px (assumed).
    pub const DISPARITY_NOISE_PX: f64 = 0.1;

    /// The raw disparity (1/8 px units, not rounded) that depth `z_mm` gives.
    pub fn raw_disparity(z_mm: f64) -> f64 {
        P_OFF - 8.0 * FOCAL_PX * BASELINE_MM / z_mm
    }

    /// Depth of raw disparity `dp`, mm, or `None` where `p_off − dp ≤ 0`.
    pub fn depth_mm(dp: f64) -> Option<f64> {
        let den = (P_OFF - dp) / 8.0;
        (den > 0.0).then(|| FOCAL_PX * BASELINE_MM / den)
    }

    /// Depth `z_mm` as the sensor reports it: disparity rounded to an integer raw value
    /// (1/8 px) and back. `None` where the disparity is negative (closer than
    /// `8·f·b/p_off` ≈ 319 mm, out of the sensor's range).
    pub fn quantise(z_mm: f64) -> Option<f64> {
        let dp = raw_disparity(z_mm).round();
        if dp < 0.0 {
            return None;
        }
        depth_mm(dp)
    }

    /// The depth step between the two raw disparities around `z_mm`, mm.
    pub fn step_mm(z_mm: f64) -> f64 {
        let dp = raw_disparity(z_mm).floor();
        match (depth_mm(dp), depth_mm(dp + 1.0)) {
            (Some(a), Some(b)) => b - a,
            _ => f64::INFINITY,
        }
    }
}

/// D400 subpixel accuracy, px (Intel's published typical figure; assumed).
const D415_SUBPIXEL_PX: f64 = 0.08;
/// D415 stereo baseline, mm (Intel datasheet; assumed).
const D415_BASELINE_MM: f64 = 55.0;
/// ToF white depth noise, mm RMS (assumed, as the ideal camera).
const TOF_NOISE_MM: f64 = 1.0;
/// L515 white depth noise, mm RMS (assumed).
const LIDAR_NOISE_MM: f64 = 0.5;
/// Reflectance of a berry and a leaf in the near infrared (assumed).
const BERRY_REFLECTANCE: f64 = 0.3;
const LEAF_REFLECTANCE: f64 = 0.5;
/// The reference return that reads full ToF confidence (assumed).
const REFERENCE_REFLECTANCE: f64 = 0.5;
const REFERENCE_RANGE_MM: f64 = 1500.0;

/// ToF/LiDAR confidence of a return (module docs), 8 to 255.
pub fn tof_confidence(reflectance: f64, cos: f64, z_mm: f64) -> u8 {
    let a = (reflectance / REFERENCE_REFLECTANCE) * cos * (REFERENCE_RANGE_MM / z_mm).powi(2);
    (255.0 * a.min(1.0)).round().clamp(8.0, 255.0) as u8
}

/// The depth a berry pixel reads beyond its true surface, mm: the model's bias
/// ([`CameraModel::berry_bias_mm`]) plus its pointed peak, `tip·(350/z)·sin θ` with θ
/// the angle between the surface normal and the viewing ray (0 at the berry's centre,
/// 1 at its rim; the factor 350/z, capped at 3, makes it stronger closer: assumed);
/// nothing for painted berries.
pub fn berry_depth_bias_mm(model: CameraModel, painted: bool, cos: f64, z_mm: f64) -> f64 {
    if painted {
        return 0.0;
    }
    let sin = (1.0 - cos.clamp(0.0, 1.0).powi(2)).sqrt();
    let closer = if z_mm > 0.0 {
        (350.0 / z_mm).min(3.0)
    } else {
        0.0
    };
    model.berry_bias_mm() + model.berry_tip_mm() * closer * sin
}

/// The camera's active infrared image of a ray-cast (module docs): the relative return
/// amplitude of each pixel, full scale 65535 at the reference return.
pub(crate) fn infrared(b: &Buffers) -> Vec<u16> {
    (0..b.w * b.h)
        .map(|i| {
            let rho = match b.material[i] {
                Material::None => return 0,
                Material::Berry => BERRY_REFLECTANCE,
                Material::Leaf | Material::Background => LEAF_REFLECTANCE,
            };
            let z = f64::from(b.z[i]);
            if !(z > 0.0 && z.is_finite()) {
                return 0;
            }
            let a = (rho / REFERENCE_REFLECTANCE)
                * f64::from(b.cos[i])
                * (REFERENCE_RANGE_MM / z).powi(2);
            (65535.0 * a.min(1.0)).round() as u16
        })
        .collect()
}

/// Mixes ToF pixels at depth edges (module docs): the true depth per pixel, `0` where
/// nothing was hit.
fn flying_pixels(b: &Buffers, rng: &mut SmallRng) -> Vec<f64> {
    let (w, h) = (b.w, b.h);
    let mut out = vec![0.0; w * h];
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            if b.material[i] == Material::None {
                continue;
            }
            let z = f64::from(b.z[i]);
            let mut far = 0.0f64;
            let mut target = z;
            let mut look = |j: usize| {
                if b.material[j] != Material::None {
                    let d = f64::from(b.z[j]) - z;
                    if d.abs() > far.abs() {
                        far = d;
                        target = f64::from(b.z[j]);
                    }
                }
            };
            if u > 0 {
                look(i - 1);
            }
            if u + 1 < w {
                look(i + 1);
            }
            if v > 0 {
                look(i - w);
            }
            if v + 1 < h {
                look(i + w);
            }
            out[i] = if far.abs() > FLYING_PIXEL_THRESHOLD_MM {
                let alpha: f64 = rng.random_range(0.0..0.5);
                z + alpha * (target - z)
            } else {
                z
            };
        }
    }
    out
}

/// 3 × 3 median over the pixels with depth (> 0); pixels without depth stay without.
fn median3(z: &[f64], w: usize, h: usize) -> Vec<f64> {
    let mut out = z.to_vec();
    let mut win = [0.0f64; 9];
    for v in 0..h {
        for u in 0..w {
            if z[v * w + u] <= 0.0 {
                continue;
            }
            let mut n = 0;
            for vv in v.saturating_sub(1)..(v + 2).min(h) {
                for uu in u.saturating_sub(1)..(u + 2).min(w) {
                    let d = z[vv * w + uu];
                    if d > 0.0 {
                        win[n] = d;
                        n += 1;
                    }
                }
            }
            let s = &mut win[..n];
            s.sort_unstable_by(f64::total_cmp);
            out[v * w + u] = s[n / 2];
        }
    }
    out
}

/// Renders the depth and confidence images (row-major) `settings` gives of `snap`, seen
/// from `camera_mm` (rig frame) through `k`, whatever the model's own size: the
/// [`crate::SimCamera`] pipeline without colour, for benches and offline studies.
pub fn render_depth(
    snap: &Snapshot,
    k: &Intrinsics,
    camera_mm: Vec3,
    settings: SimCameraSettings,
    rng: &mut SmallRng,
) -> (Vec<u16>, Vec<u8>) {
    let b = render::raster(snap, k, camera_mm);
    apply(settings, &b, k, rng)
}

/// Applies `settings` to the ray-cast `b` seen through `k`: depth (mm) and confidence.
pub(crate) fn apply(
    settings: SimCameraSettings,
    b: &Buffers,
    k: &Intrinsics,
    rng: &mut SmallRng,
) -> (Vec<u16>, Vec<u8>) {
    let model = settings.model;
    let tech = model.technology();
    if tech == Technology::Ideal {
        return render::ideal_depth(b, rng);
    }
    let n = b.w * b.h;
    let mut depth = vec![0u16; n];
    let mut confidence = vec![0u8; n];
    if model == CameraModel::KinectV1 && settings.lighting == Lighting::Sun {
        return (depth, confidence);
    }
    let truth: Vec<f64> = if tech == Technology::Tof {
        flying_pixels(b, rng)
    } else {
        b.z.iter()
            .zip(&b.material)
            .map(|(&z, &m)| {
                if m == Material::None {
                    0.0
                } else {
                    f64::from(z)
                }
            })
            .collect()
    };
    let mut z = vec![0.0f64; n];
    for i in 0..n {
        let m = b.material[i];
        if m == Material::None {
            continue;
        }
        let t = truth[i];
        let bias = if m == Material::Berry {
            berry_depth_bias_mm(model, settings.painted, f64::from(b.cos[i]), t)
        } else {
            0.0
        };
        let g: f64 = StandardNormal.sample(rng);
        let zi = match tech {
            Technology::StructuredLight => {
                let dp = kinect_v1::raw_disparity(t) + 8.0 * kinect_v1::DISPARITY_NOISE_PX * g;
                let dp = dp.round();
                if dp < 0.0 {
                    0.0
                } else {
                    kinect_v1::depth_mm(dp).unwrap_or(0.0)
                }
            }
            Technology::Stereo => t + t * t * D415_SUBPIXEL_PX / (k.fx * D415_BASELINE_MM) * g,
            Technology::Tof => t + bias + TOF_NOISE_MM * g,
            Technology::Lidar => t + bias + LIDAR_NOISE_MM * g,
            Technology::Ideal => t,
        };
        if zi > 0.0 && zi <= MAX_RANGE_MM {
            z[i] = zi;
        }
    }
    if tech == Technology::Stereo {
        z = median3(&z, b.w, b.h);
    }
    let loss = model.missing_fraction(settings.lighting);
    for i in 0..n {
        if z[i] <= 0.0 {
            continue;
        }
        let dropped = rng.random::<f64>() < loss;
        if dropped {
            continue;
        }
        depth[i] = z[i].round() as u16;
        confidence[i] = match tech {
            Technology::Tof | Technology::Lidar => {
                let rho = if b.material[i] == Material::Berry {
                    BERRY_REFLECTANCE
                } else {
                    LEAF_REFLECTANCE
                };
                tof_confidence(rho, f64::from(b.cos[i]), z[i])
            }
            _ => render::cos_confidence(b.cos[i]),
        };
    }
    (depth, confidence)
}

#[cfg(test)]
mod tests;
