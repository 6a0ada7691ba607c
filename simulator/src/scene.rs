//! The simulated scene: one grape bunch and its leaves, generated deterministically from
//! `sim.seed` and `[sim.world]`.
//!
//! Coordinates are in the *vine frame*: x right, y up, as in the rig frame, relative to
//! the vine's reference point, and z the absolute distance from the array plane (the
//! vine hangs at `world.vine_distance_mm`). [`crate::World`] shifts x/y with the gantry.
//!
//! Assumptions (the thesis describes the real bunch only by its volumes, 580 mL of
//! berries and a 1200 mL convex hull, Table 2; the defaults of `[sim.world]` and why
//! they give those are in `protocol/src/config/sim.rs`):
//! - The bunch is a solid of revolution about a vertical axis through the reference
//!   point: radius `R_top·((y − y_tip)/H)^0.7` from the tip (`y = −H/2`) to the top
//!   (`y = +H/2`), `H = 3·R_top`, sized so the berries fill [`PACKING`] of it (defaults:
//!   140 berries of 10 mm give `R_top` ≈ 65 mm). Berry centres lie half a radius
//!   inside the envelope, placed by random sequential addition at least [`CLOSEST`] of
//!   the sum of their radii apart, then drawn towards the axis ([`settle`]) to make
//!   room for the berries that did not fit, in [`SETTLE_ROUNDS`] rounds; if the cluster
//!   is still full, fewer than `world.berries` are placed. Seed 1 places all 140: 590
//!   mL of berries in a convex hull of 1158 mL (tested; the thesis's bunch: 580 mL in
//!   1200 mL). Without the settling the same bunch held 135 berries in a 1407 mL hull.
//! - Leaves are flat discs (radius ±20 %), tilted up to 35° from facing the array. Their
//!   centres are `world.leaf_distance_min_mm` to `world.leaf_distance_max_mm` from the
//!   array (uniform; the thesis's canopy in front of the bunch), at `(ρ·cos φ,
//!   0.8·ρ·sin φ + 0.25·ρ)` from the bunch axis (upwards biased), `ρ` uniform between
//!   `ρ_min = R_top·z/z_vine + r_leaf/2` and `3.5·R_top`, pushed out to `ρ_min` from
//!   the axis when the bias brings it nearer (seen from the array's centre with the
//!   bunch on axis, at most half a leaf overlaps the bunch's widest horizontal
//!   silhouette): some hang in front of the bunch and shadow parts of it from some
//!   gantry points, none hides all of it.
//! - Each leaf sways rigidly (no rotation) along a smooth random path: per axis the sum
//!   of three sines of 0.8–3.5 Hz with random phases, normalised to unit RMS, scaled by
//!   the sway amplitude. The bunch does not sway (the thesis's berries "barely" move
//!   with the fan on; the simulator keeps them still).

use crate::geometry::{self, Vec3};
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use vinescan_protocol::config::WorldConfig;

/// One berry: a sphere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Berry {
    /// Centre in the vine frame, mm.
    pub centre_mm: Vec3,
    /// Radius, mm.
    pub radius_mm: f64,
}

/// One leaf: a flat disc that sways.
#[derive(Debug, Clone, PartialEq)]
pub struct Leaf {
    /// Rest centre in the vine frame, mm.
    pub centre_mm: Vec3,
    /// Unit normal, pointing towards the array (negative z).
    pub normal: Vec3,
    /// Radius, mm.
    pub radius_mm: f64,
    sway: Sway,
}

/// A smooth random unit-RMS path per axis: `Σ_k w_k·sin(2π f_k t + φ_k)`.
#[derive(Debug, Clone, PartialEq)]
struct Sway {
    freq_hz: [[f64; 3]; 3],
    phase: [[f64; 3]; 3],
    weight: [[f64; 3]; 3],
}

impl Sway {
    fn random(rng: &mut SmallRng) -> Self {
        let mut s = Sway {
            freq_hz: [[0.0; 3]; 3],
            phase: [[0.0; 3]; 3],
            weight: [[0.0; 3]; 3],
        };
        for axis in 0..3 {
            let mut w2 = 0.0;
            for k in 0..3 {
                s.freq_hz[axis][k] = rng.random_range(0.8..3.5);
                s.phase[axis][k] = rng.random_range(0.0..std::f64::consts::TAU);
                s.weight[axis][k] = rng.random_range(0.3..1.0);
                w2 += s.weight[axis][k] * s.weight[axis][k];
            }
            // RMS of a sum of sines of distinct frequencies is √(Σw²/2).
            let norm = (w2 / 2.0).sqrt();
            s.weight[axis].iter_mut().for_each(|w| *w /= norm);
        }
        s
    }

    fn offset(&self, t_s: f64, amplitude_mm: f64) -> Vec3 {
        let mut o = [0.0; 3];
        for (axis, v) in o.iter_mut().enumerate() {
            *v = amplitude_mm
                * (0..3)
                    .map(|k| {
                        self.weight[axis][k]
                            * (std::f64::consts::TAU * self.freq_hz[axis][k] * t_s
                                + self.phase[axis][k])
                                .sin()
                    })
                    .sum::<f64>();
        }
        o
    }
}

impl Leaf {
    /// A leaf that never sways (for tests of the echo models and berry scenes).
    pub(crate) fn still(centre_mm: Vec3, normal: Vec3, radius_mm: f64) -> Leaf {
        Leaf {
            centre_mm,
            normal: geometry::normalize(normal),
            radius_mm,
            sway: Sway {
                freq_hz: [[1.0; 3]; 3],
                phase: [[0.0; 3]; 3],
                weight: [[0.0; 3]; 3],
            },
        }
    }

    /// Displacement of the leaf from its rest position at `t_s` seconds of simulated
    /// time, for a sway amplitude (RMS per axis) of `amplitude_mm`.
    pub fn sway_offset_mm(&self, t_s: f64, amplitude_mm: f64) -> Vec3 {
        self.sway.offset(t_s, amplitude_mm)
    }

    /// Two unit vectors spanning the leaf's plane.
    pub fn plane_basis(&self) -> (Vec3, Vec3) {
        let helper = if self.normal[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let u = geometry::normalize(geometry::cross(self.normal, helper));
        let v = geometry::cross(self.normal, u);
        (u, v)
    }
}

/// The whole scene, in the vine frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// The berries of the bunch.
    pub berries: Vec<Berry>,
    /// The leaves.
    pub leaves: Vec<Leaf>,
    /// Radius of the bunch envelope at its top, mm.
    pub bunch_radius_mm: f64,
    /// Height of the bunch envelope, mm.
    pub bunch_height_mm: f64,
}

/// Fraction of the bunch envelope the berries fill (assumption; with [`CLOSEST`] and
/// the settling, the default bunch's berries fill about half of their convex hull, as
/// the thesis's 580 mL in 1200 mL).
pub const PACKING: f64 = 0.5;
/// Closest two berry centres, as a fraction of the sum of their radii (assumption:
/// berries press on each other a little; at 0.8, squeezed berries broke the depth
/// camera's berry detection).
pub const CLOSEST: f64 = 0.9;
/// Placement attempts per berry before the bunch counts as full.
const ATTEMPTS: usize = 2000;
/// Rounds of placing the berries still missing and settling the bunch.
const SETTLE_ROUNDS: usize = 3;
/// Sweeps of one settling, and a sweep's step, mm ([`settle`]).
const SETTLE_SWEEPS: usize = 60;
const SETTLE_STEP_MM: f64 = 1.0;

impl Scene {
    /// Generates the scene for `world` from `seed`; the same inputs give the same scene.
    pub fn generate(world: &WorldConfig, seed: u64) -> Scene {
        let mut rng = SmallRng::seed_from_u64(seed ^ 0x5ce9_e000_0000_0001);
        let r0 = world.berry_radius_mm;
        let berry_volume = 4.0 / 3.0 * std::f64::consts::PI * r0.powi(3);
        // Volume of the 0.7-power solid: ∫ π R_top² s^1.4 H ds = π R_top² H / 2.4, H = 3 R_top.
        let envelope_volume = f64::from(world.berries.max(1)) * berry_volume / PACKING;
        let r_top = (envelope_volume * 2.4 / (3.0 * std::f64::consts::PI)).cbrt();
        let height = 3.0 * r_top;
        let z0 = world.vine_distance_mm;
        let mut berries: Vec<Berry> = Vec::with_capacity(world.berries as usize);
        let radii: Vec<f64> = (0..world.berries)
            .map(|_| r0 * rng.random_range(0.9..1.1))
            .collect();
        let envelope = Envelope { r_top, height, z0 };
        for round in 0..SETTLE_ROUNDS {
            for &r in &radii[berries.len()..] {
                if let Some(c) = envelope.place(&berries, r, &mut rng) {
                    berries.push(Berry {
                        centre_mm: c,
                        radius_mm: r,
                    });
                }
            }
            if round + 1 < SETTLE_ROUNDS {
                settle(&mut berries, &envelope, &mut rng);
            }
        }
        let (z_near, z_far) = (world.leaf_distance_min_mm, world.leaf_distance_max_mm);
        let leaves = (0..world.leaves)
            .map(|_| {
                let z = if z_far > z_near {
                    rng.random_range(z_near..z_far)
                } else {
                    z_near
                };
                let r_leaf = world.leaf_radius_mm * rng.random_range(0.8..1.2);
                let rho_min = r_top * z / z0.max(1.0) + 0.5 * r_leaf;
                let rho_max = (3.5 * r_top).max(rho_min + 1.0);
                let rho = rng.random_range(rho_min..rho_max);
                let phi = rng.random_range(0.0..std::f64::consts::TAU);
                let (x, y) = (rho * phi.cos(), 0.8 * rho * phi.sin() + 0.25 * rho);
                // The upward bias may bring a centre nearer the axis than `rho_min`.
                let lateral = x.hypot(y);
                let push = if lateral < rho_min && lateral > 0.0 {
                    rho_min / lateral
                } else {
                    1.0
                };
                let centre = [x * push, y * push, z];
                let tilt = rng.random_range(0.0f64..35.0).to_radians();
                let az = rng.random_range(0.0..std::f64::consts::TAU);
                let normal = [tilt.sin() * az.cos(), tilt.sin() * az.sin(), -tilt.cos()];
                Leaf {
                    centre_mm: centre,
                    normal,
                    radius_mm: r_leaf,
                    sway: Sway::random(&mut rng),
                }
            })
            .collect();
        Scene {
            berries,
            leaves,
            bunch_radius_mm: r_top,
            bunch_height_mm: height,
        }
    }

    /// Smallest distance from the array plane to a berry surface, mm (vine frame z), or
    /// `None` without berries.
    pub fn bunch_nearest_surface_mm(&self) -> Option<f64> {
        self.berries
            .iter()
            .map(|b| b.centre_mm[2] - b.radius_mm)
            .min_by(f64::total_cmp)
    }

    /// Total volume of the berries, mL.
    pub fn berry_volume_ml(&self) -> f64 {
        self.berries
            .iter()
            .map(|b| 4.0 / 3.0 * std::f64::consts::PI * b.radius_mm.powi(3))
            .sum::<f64>()
            / 1000.0
    }

    /// Volume of the convex hull of the berries (spheres), mL, approximated from its
    /// support function: the points of a 2 mm grid inside every half-space
    /// `x·u ≤ max_b(c_b·u + r_b)` for 2000 directions `u` (a Fibonacci sphere);
    /// within about 1 % of the exact hull.
    pub fn bunch_hull_volume_ml(&self) -> f64 {
        if self.berries.is_empty() {
            return 0.0;
        }
        let n_dir = 2000;
        let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        let planes: Vec<(Vec3, f64)> = (0..n_dir)
            .map(|i| {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n_dir as f64;
                let r = (1.0 - z * z).sqrt();
                let a = golden * i as f64;
                let u = [r * a.cos(), r * a.sin(), z];
                let h = self
                    .berries
                    .iter()
                    .map(|b| geometry::dot(b.centre_mm, u) + b.radius_mm)
                    .fold(f64::NEG_INFINITY, f64::max);
                (u, h)
            })
            .collect();
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for b in &self.berries {
            for k in 0..3 {
                lo[k] = lo[k].min(b.centre_mm[k] - b.radius_mm);
                hi[k] = hi[k].max(b.centre_mm[k] + b.radius_mm);
            }
        }
        let step = 2.0;
        let count = |k: usize| ((hi[k] - lo[k]) / step).ceil() as usize;
        let mut inside = 0usize;
        for i in 0..count(0) {
            for j in 0..count(1) {
                for l in 0..count(2) {
                    let p = [
                        lo[0] + (i as f64 + 0.5) * step,
                        lo[1] + (j as f64 + 0.5) * step,
                        lo[2] + (l as f64 + 0.5) * step,
                    ];
                    if planes.iter().all(|(u, h)| geometry::dot(p, *u) <= *h) {
                        inside += 1;
                    }
                }
            }
        }
        inside as f64 * step.powi(3) / 1000.0
    }

    /// Mean z of the berry centres, mm, or `None` without berries.
    pub fn bunch_mean_distance_mm(&self) -> Option<f64> {
        if self.berries.is_empty() {
            return None;
        }
        Some(self.berries.iter().map(|b| b.centre_mm[2]).sum::<f64>() / self.berries.len() as f64)
    }
}

/// The bunch's envelope: a solid of revolution about the vertical axis through
/// `(0, ·, z0)`, radius `r_top·s^0.7` at height fraction `s` from the tip.
#[derive(Debug, Clone, Copy)]
struct Envelope {
    r_top: f64,
    height: f64,
    z0: f64,
}

impl Envelope {
    /// A random free centre for a berry of radius `r`, half a radius inside the
    /// envelope, or `None` after [`ATTEMPTS`] tries.
    fn place(&self, berries: &[Berry], r: f64, rng: &mut SmallRng) -> Option<Vec3> {
        (0..ATTEMPTS).find_map(|_| {
            let s: f64 = rng.random_range(0.0..1.0);
            let y = -self.height / 2.0 + s * self.height;
            let rad = (self.r_top * s.powf(0.7) - 0.5 * r).max(0.0);
            let rho = rad * rng.random_range(0.0f64..1.0).sqrt();
            let phi = rng.random_range(0.0..std::f64::consts::TAU);
            let c = [rho * phi.cos(), y, self.z0 + rho * phi.sin()];
            free(berries, None, c, r).then_some(c)
        })
    }
}

/// Whether a berry of radius `r` at `c` keeps [`CLOSEST`] from every berry but `skip`.
fn free(berries: &[Berry], skip: Option<usize>, c: Vec3, r: f64) -> bool {
    berries.iter().enumerate().all(|(j, b)| {
        Some(j) == skip
            || geometry::norm(geometry::sub(b.centre_mm, c)) >= CLOSEST * (b.radius_mm + r)
    })
}

/// The berries drawn towards the bunch's axis, as the rachis holds a real bunch
/// together (assumption): [`SETTLE_SWEEPS`] sweeps in which every berry tries a step of
/// [`SETTLE_STEP_MM`] towards the axis plus a random jitter of up to half a step per
/// axis, taken when it keeps [`CLOSEST`] from every other berry and its height inside
/// the envelope.
fn settle(berries: &mut [Berry], envelope: &Envelope, rng: &mut SmallRng) {
    let half = envelope.height / 2.0;
    for _ in 0..SETTLE_SWEEPS {
        for i in 0..berries.len() {
            let Berry {
                centre_mm: c,
                radius_mm: r,
            } = berries[i];
            let (dx, dz) = (c[0], c[2] - envelope.z0);
            let rho = dx.hypot(dz);
            let step = SETTLE_STEP_MM.min(rho);
            let (ux, uz) = if rho > 1e-9 {
                (dx / rho, dz / rho)
            } else {
                (0.0, 0.0)
            };
            let mut jitter = || rng.random_range(-0.5..0.5) * SETTLE_STEP_MM;
            let cand = [
                c[0] - step * ux + jitter(),
                (c[1] + jitter()).clamp(-half, half),
                c[2] - step * uz + jitter(),
            ];
            if free(berries, Some(i), cand, r) {
                berries[i].centre_mm = cand;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_scene_and_berries_keep_apart() {
        let w = WorldConfig::default();
        let a = Scene::generate(&w, 7);
        assert_eq!(a, Scene::generate(&w, 7));
        assert_ne!(a, Scene::generate(&w, 8));
        assert!(a.berries.len() >= 125, "placed {}", a.berries.len());
        assert_eq!(a.leaves.len(), 20);
        // The canopy hangs in front of the bunch, 500–900 mm from the array.
        for l in &a.leaves {
            assert!(
                (500.0..=900.0).contains(&l.centre_mm[2]),
                "{:?}",
                l.centre_mm
            );
        }
        for (i, p) in a.berries.iter().enumerate() {
            for q in &a.berries[i + 1..] {
                let d = geometry::norm(geometry::sub(p.centre_mm, q.centre_mm));
                assert!(d >= CLOSEST * (p.radius_mm + q.radius_mm) - 1e-9);
            }
        }
        let near = a.bunch_nearest_surface_mm().expect("berries");
        assert!(near > 1000.0 && near < 1100.0, "{near}");
    }

    #[test]
    fn the_default_bunch_volume_and_hull() {
        let s = Scene::generate(&WorldConfig::default(), 1);
        let (v, hull) = (s.berry_volume_ml(), s.bunch_hull_volume_ml());
        eprintln!(
            "default scene: {} berries, {v:.0} mL of berries, convex hull {hull:.0} mL",
            s.berries.len()
        );
        // A single berry's hull is the berry.
        let one = Scene {
            berries: vec![s.berries[0]],
            leaves: vec![],
            bunch_radius_mm: 0.0,
            bunch_height_mm: 0.0,
        };
        let (v1, h1) = (one.berry_volume_ml(), one.bunch_hull_volume_ml());
        assert!((h1 / v1 - 1.0).abs() < 0.05, "{h1} vs {v1}");
        // The thesis's bunch (Table 2): 580 mL of berries, convex hull 1200 mL; the
        // default scene mirrors it within the scatter of a random bunch.
        assert!((520.0..640.0).contains(&v), "{v} mL of berries");
        assert!((1050.0..1300.0).contains(&hull), "hull {hull} mL");
        assert_eq!(s.berries.len(), 140, "the settled bunch holds every berry");
    }

    #[test]
    fn sway_is_smooth_and_scaled() {
        let s = Scene::generate(&WorldConfig::default(), 1);
        let l = &s.leaves[0];
        let a = l.sway_offset_mm(10.0, 15.0);
        let b = l.sway_offset_mm(10.001, 15.0);
        assert!(geometry::norm(geometry::sub(a, b)) < 1.0);
        assert_eq!(l.sway_offset_mm(3.0, 0.0), [0.0; 3]);
        let rms = ((0..10_000)
            .map(|i| l.sway_offset_mm(i as f64 * 0.01, 1.0)[0].powi(2))
            .sum::<f64>()
            / 1e4)
            .sqrt();
        assert!((rms - 1.0).abs() < 0.2, "{rms}");
    }
}
