//! Berries in one depth frame: the thesis's detection and sizing chain (ch. 4 §3–5)
//! assembled from [`crate::depth_peaks`] and [`crate::berry_sizing`].
//!
//! 1. Keep pixels with confidence ≥ `min_confidence` (thesis: 50 %, 128 of 255) and,
//!    if set, depth ≤ `max_range_mm` (thesis, lab: 300 mm).
//! 2. Peaks of the kept depth map with persistence ≥ `min_persistence_mm` (the thesis
//!    gives no value; default 3 mm, an assumption), optionally after a masked sliding
//!    mean of radius `smooth_px` (default 0: none, as the thesis), and optionally with
//!    neighbours more than `max_step_mm` apart in depth not joined (not in the thesis;
//!    default: all joined), and optionally with the mean taken only over pixels within
//!    `smooth_max_diff_mm` of the centre's depth (not in the thesis). The step cut keeps a berry partly hidden behind another
//!    from dying where its surface meets the nearer one's edge; persistence then counts
//!    only the smooth part of each surface, up to where it steepens past the step.
//! 3. Drop peaks closer than `edge_px` to the kept region's edge (thesis: 7 px). The
//!    edge is that of the kept region after a morphological closing of radius
//!    `close_px` (default 1: a 3 × 3 dilation, then erosion), so that isolated missing
//!    pixels inside a berry, which ToF cameras drop here and there, do not count as
//!    edges (an assumption: without it a few percent of scattered dropout puts an
//!    "edge" within 7 px of every peak). With `edge_radius_fraction` (not in the
//!    thesis; default: none) a peak needs only `min(edge_px, fraction · r_px)`, its
//!    grown sphere's image radius: 7 px is wider than a 4 mm berry at 350 mm (5.8 px),
//!    so every small berry at the bunch's outline is lost without it. With
//!    `drop_off_mm` (not in the thesis; default: none) the same distance is also asked
//!    from where the peak's own surface drops by more than that to a deeper one
//!    ([`crate::drop_off`]): a leaf in front of the bunch peaks on its own outline.
//! 4. Back-project each peak (its depth less `berry_bias_mm`, the camera's known depth
//!    bias on berries, if set), grow one sphere per peak together (with
//!    `edge_radius_fraction`, before step 3, among all the peaks); a sphere squeezed
//!    to nothing is dropped.
//! 5. With `outline_drop_mm` (not in the thesis; default: none), grow the spheres of
//!    the berries kept again, each no bigger than its seen outline gives
//!    ([`crate::outline`]): a small berry with no found neighbour close by otherwise
//!    grows to `r_max`. This changes sizes and centres, not which peaks are berries.
//!
//! [`BerrySettings::default`] is the thesis's chain; [`BerrySettings::recommended`]
//! the one `docs/VALIDATION.md` measured best on simulated ToF bunches.

use crate::berry_sizing::{back_project, grow_spheres, grow_spheres_within, norm, Growing};
use crate::depth_peaks::PeakFinder;
use crate::drop_off::DropOff;
use crate::edge_test::EdgeTest;
use crate::outline::{outline_radius_px, sphere_radius, TOLERANCE_PX};
use crate::peak_snap::BoxMean;
use crate::surface_mean::SurfaceMean;
use vinescan_protocol::capture::DepthFrame;
use vinescan_protocol::config::{BerriesConfig, DetectorChain};

/// Settings of [`BerryDetector`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BerrySettings {
    /// Least confidence kept, 0–255 (thesis: 50 %).
    pub min_confidence: u8,
    /// Farthest depth kept, mm (thesis, lab: 300); `None` keeps every depth.
    pub max_range_mm: Option<f64>,
    /// Least persistence of a peak, mm (an assumption: the thesis gives none).
    pub min_persistence_mm: f64,
    /// Least distance of a peak from the kept region's edge, px (thesis: 7).
    pub edge_px: f32,
    /// The edge filter asks a peak for at most this fraction of its berry's image
    /// radius (the grown sphere's radius in px at its centre's depth): a peak is kept
    /// if its distance from the edge is at least `min(edge_px, fraction · r_px)`, so
    /// that a small berry at the bunch's outline is not lost to a filter wider than it
    /// (not in the thesis; spheres are then grown among all the peaks, before the
    /// filter). `None`: `edge_px` for every peak, as the thesis.
    pub edge_radius_fraction: Option<f64>,
    /// The edge filter also asks a peak to be as far from where its own surface drops
    /// by more than this to a deeper one, mm ([`crate::drop_off`]; not in the thesis):
    /// a leaf in front of the bunch peaks on its own outline. `None`: only the kept
    /// region's edge counts, as the thesis.
    pub drop_off_mm: Option<f64>,
    /// Sphere growing stops each berry at the radius its seen outline gives, the
    /// outline being where its surface drops by more than this to a deeper one, mm, or
    /// leaves the kept region ([`crate::outline`]; not in the thesis): a small berry
    /// with no found neighbour close by no longer grows to `r_max`. `None`: spheres
    /// grow as the thesis's.
    pub outline_drop_mm: Option<f64>,
    /// Radius of the closing that fills small holes before the edge is found, px
    /// (0: none).
    pub close_px: u32,
    /// Depth bias of the camera on berries, mm, subtracted from each peak's depth before
    /// back-projection (thesis ch. 3: ToF and LiDAR read grapes ≈ 8 mm too deep; 0 for
    /// painted berries and other cameras; default 0: no correction).
    pub berry_bias_mm: f64,
    /// Radius of a masked sliding mean applied to the depth before the peak search, px
    /// (0: none, the thesis's raw map; 1: 3 × 3; 2: 5 × 5, the window the thesis smooths
    /// with before snapping detections to peaks). Only kept pixels are averaged.
    pub smooth_px: u32,
    /// With `smooth_px`: the mean averages only the window's pixels whose depth is
    /// within this of the centre pixel's, mm ([`crate::surface_mean`]; not in the
    /// thesis), so that it does not blur the edge where one berry hides another; `None`
    /// averages every kept pixel of the window.
    pub smooth_max_diff_mm: Option<f64>,
    /// Largest depth step between neighbouring pixels that still connects them in the
    /// peak search, mm ([`crate::depth_peaks`]; not in the thesis); `None` connects
    /// every pair of neighbours, as the thesis.
    pub max_step_mm: Option<f64>,
    /// Sphere growing.
    pub growing: Growing,
}

impl Default for BerrySettings {
    fn default() -> Self {
        Self {
            min_confidence: 128,
            max_range_mm: None,
            min_persistence_mm: 3.0,
            edge_px: 7.0,
            edge_radius_fraction: None,
            drop_off_mm: None,
            outline_drop_mm: None,
            close_px: 1,
            berry_bias_mm: 0.0,
            smooth_px: 0,
            smooth_max_diff_mm: None,
            max_step_mm: None,
            growing: Growing::default(),
        }
    }
}

impl BerrySettings {
    /// The settings of a detector chain: [`BerrySettings::default`] for the thesis's,
    /// [`BerrySettings::recommended`].
    pub fn of_chain(chain: DetectorChain) -> Self {
        match chain {
            DetectorChain::Thesis => Self::default(),
            DetectorChain::Recommended => Self::recommended(),
        }
    }

    /// The detector settings of a `[berries]` table: its chain's, with every key set
    /// over them (`vinescan berries` builds one from its flags). The table's numbers
    /// are taken as they are: check them with [`BerriesConfig::validate`] first.
    pub fn from_config(cfg: &BerriesConfig) -> Self {
        let chain = Self::of_chain(cfg.chain);
        Self {
            min_confidence: cfg.min_confidence,
            max_range_mm: cfg.max_range_mm,
            min_persistence_mm: cfg.min_persistence_mm.unwrap_or(chain.min_persistence_mm),
            edge_px: cfg.edge_px.map_or(chain.edge_px, |px| px as f32),
            edge_radius_fraction: cfg.edge_radius_fraction.or(chain.edge_radius_fraction),
            drop_off_mm: cfg.drop_off_mm.or(chain.drop_off_mm),
            outline_drop_mm: cfg.outline_drop_mm.or(chain.outline_drop_mm),
            smooth_px: cfg.smooth_px.unwrap_or(chain.smooth_px),
            max_step_mm: cfg.max_step_mm.or(chain.max_step_mm),
            smooth_max_diff_mm: cfg.smooth_max_diff_mm.or(chain.smooth_max_diff_mm),
            berry_bias_mm: cfg.berry_bias_mm,
            growing: Growing {
                overlap_allowed: cfg.overlap_allowed.unwrap_or(chain.growing.overlap_allowed),
                ..chain.growing
            },
            ..chain
        }
    }

    /// The chain `docs/VALIDATION.md` recommends for a ToF camera at lab distance,
    /// every option measured there on simulated bunches (the range mask and the
    /// camera's berry bias depend on the scene and the camera, and stay unset here):
    /// a 3 × 3 mean over pixels within 2 mm of the centre's depth, a 3 mm persistence
    /// threshold, neighbours more than 1 mm apart not joined, the edge filter at 0.2
    /// of the berry's image radius from the kept region's edge and from drops over
    /// 5 mm, spheres no bigger than their outline (drops over 5 mm), no sphere overlap
    /// (rigid round berries that only touch; the thesis's 0.5 is for squashed ones).
    pub fn recommended() -> Self {
        Self {
            smooth_px: 1,
            smooth_max_diff_mm: Some(2.0),
            min_persistence_mm: 3.0,
            max_step_mm: Some(1.0),
            edge_radius_fraction: Some(0.2),
            drop_off_mm: Some(5.0),
            outline_drop_mm: Some(5.0),
            growing: Growing {
                overlap_allowed: 0.0,
                ..Growing::default()
            },
            ..Self::default()
        }
    }
}

/// One berry found in a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Berry {
    /// Peak column, px.
    pub u: u32,
    /// Peak row, px.
    pub v: u32,
    /// Sphere centre in the depth camera's optical frame (x right, y down, z forward),
    /// mm.
    pub centre_mm: [f64; 3],
    /// Sphere radius, mm.
    pub r_mm: f64,
    /// The peak's persistence, mm.
    pub persistence_mm: f64,
}

/// Finds berries frame after frame, reusing its buffers.
#[derive(Debug, Default)]
pub struct BerryDetector {
    peaks: PeakFinder,
    kept: Vec<bool>,
    edges: EdgeTest,
    drops: DropOff,
    box_mean: BoxMean,
    surface_mean: SurfaceMean,
    smoothed: Vec<u16>,
}

/// A whole number of depth counts (or tenths of one), saturated to what a map holds.
fn counts(x: f64) -> u16 {
    x.clamp(0.0, f64::from(u16::MAX)) as u16
}

/// The radius of the sphere whose nearest point is `surface` (mm, camera frame) and
/// whose outline is that of the surface around pixel `at` ([`outline_radius_px`],
/// looked for out to a little beyond an `r_max` sphere's image, and [`TOLERANCE_PX`]
/// more); infinite (no cap) where the outline is not seen.
fn outline_cap(
    depth: &[u16],
    kept: &[bool],
    k: &vinescan_protocol::capture::Intrinsics,
    at: (u32, u32),
    surface: &[f64; 3],
    jump: u16,
    r_max: f64,
) -> f64 {
    let (u, v) = (f64::from(at.0), f64::from(at.1));
    let z = surface[2].max(1e-3);
    let max_px = (k.fx * r_max / z + 2.0) as f32;
    let (w, h) = (k.width as usize, k.height as usize);
    outline_radius_px(
        depth,
        kept,
        (w, h),
        (at.0 as usize, at.1 as usize),
        jump,
        max_px,
    )
    .and_then(|r_px| {
        // The outline's angle off the peak's ray, measured along the image's rows,
        // with the tolerance of a cap.
        let a = back_project(u, v, 1.0, k);
        let b = back_project(u + f64::from(r_px) + TOLERANCE_PX, v, 1.0, k);
        let dot: f64 = (0..3).map(|i| a[i] * b[i]).sum();
        let angle = (dot / (norm(&a) * norm(&b))).clamp(-1.0, 1.0).acos();
        sphere_radius(norm(surface), angle)
    })
    .unwrap_or(f64::INFINITY)
}

/// Smoothed depth is searched for peaks in tenths of a depth unit (so up to 6553.5
/// units, 6.5 m in millimetres; farther depths clip).
const SMOOTH_SCALE: f64 = 10.0;

impl BerryDetector {
    /// A detector with empty buffers.
    pub fn new() -> Self {
        Self::default()
    }

    /// The berries of `frame`, nearest peak first. A frame whose planes do not match
    /// its intrinsics gives none.
    pub fn detect(&mut self, frame: &DepthFrame, s: &BerrySettings) -> Vec<Berry> {
        let k = frame.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        let n = w * h;
        if frame.depth.len() != n || frame.confidence.len() != n || frame.depth_unit_mm <= 0.0 {
            return Vec::new();
        }
        let unit = frame.depth_unit_mm;
        // Depths are whole counts: d ≤ range ⇔ d ≤ ⌊range⌋ (an integer compare, which
        // vectorises).
        let max_counts = s
            .max_range_mm
            .map_or(u16::MAX, |r| counts((r / unit).floor()));
        self.kept.clear();
        self.kept.extend(
            frame
                .depth
                .iter()
                .zip(&frame.confidence)
                .map(|(&d, &c)| d != 0 && c >= s.min_confidence && d <= max_counts),
        );
        // Peaks of the raw depth, or of its masked mean in tenths of a depth unit.
        let scale = if s.smooth_px > 0 {
            let smoothed = &mut self.smoothed;
            smoothed.clear();
            smoothed.resize(n, 0);
            let kept = &self.kept;
            // The mean as `SmoothedDepth` has it (f32), in tenths.
            let mut put = |i: usize, sum: u64, count: u32| {
                if kept[i] && count > 0 {
                    let mean = f64::from((sum as f64 / f64::from(count)) as f32);
                    // Rounded half up (as `round` for these positive values, without
                    // its library call).
                    smoothed[i] = (mean * SMOOTH_SCALE + 0.5).clamp(1.0, 65535.0) as u16;
                }
            };
            let r = s.smooth_px as usize;
            match s.smooth_max_diff_mm {
                Some(diff) => {
                    let diff = counts((diff / unit).floor());
                    self.surface_mean
                        .each(&frame.depth, kept, (w, h), r, diff, |i, sum, count| {
                            put(i, u64::from(sum), count)
                        })
                }
                None => self.box_mean.each(&frame.depth, kept, w, h, r, put),
            }
            SMOOTH_SCALE
        } else {
            1.0
        };
        let min_persistence = (s.min_persistence_mm / unit * scale).ceil().max(0.0) as u32;
        let depth_map = if s.smooth_px > 0 {
            &self.smoothed
        } else {
            &frame.depth
        };
        let max_step = s.max_step_mm.map(|m| counts((m / unit * scale).floor()));
        let peaks = self.peaks.find_peaks(
            depth_map,
            Some(&self.kept),
            k.width,
            k.height,
            min_persistence,
            max_step,
        );
        self.edges.reset(w, h, s.close_px as usize);
        let edges = &mut self.edges;
        let drops = &mut self.drops;
        let kept = &self.kept;
        let jump = s.drop_off_mm.map(|m| counts((m / unit * scale).round()));
        let mut far = |p: &crate::depth_peaks::DepthPeak, edge_px: f32| {
            let at = (p.u as usize, p.v as usize);
            edges.far_from_edge(kept, at.0, at.1, edge_px)
                && jump
                    .is_none_or(|j| drops.clear_of_drops(depth_map, kept, (w, h), at, edge_px, j))
        };
        let peaks: Vec<_> = match s.edge_radius_fraction {
            // The sphere's size is asked of the filter: grow first.
            Some(_) => peaks,
            None => peaks.into_iter().filter(|p| far(p, s.edge_px)).collect(),
        };
        let surface: Vec<[f64; 3]> = peaks
            .iter()
            .map(|p| {
                back_project(
                    f64::from(p.u),
                    f64::from(p.v),
                    (f64::from(p.depth) / scale * unit - s.berry_bias_mm).max(unit),
                    &k,
                )
            })
            .collect();
        // A sphere its neighbours squeezed to nothing is a second peak on their
        // berry, not a berry of its own.
        let (mut spheres, mut peaks): (Vec<_>, Vec<_>) = grow_spheres(&surface, &s.growing)
            .into_iter()
            .zip(surface)
            .zip(peaks)
            .filter(|((sphere, _), p)| {
                sphere.r > 0.0
                    && s.edge_radius_fraction.is_none_or(|f| {
                        let r_px = k.fx * sphere.r / sphere.centre[2].max(unit);
                        far(p, s.edge_px.min((f * r_px) as f32))
                    })
            })
            .unzip();
        // The outline caps the sizes of the berries found, never which they are.
        if let Some(m) = s.outline_drop_mm {
            let jump = counts((m / unit * scale).round());
            let surface: Vec<[f64; 3]> = spheres.iter().map(|(_, x)| *x).collect();
            let caps: Vec<f64> = peaks
                .iter()
                .zip(&surface)
                .map(|(p, x)| {
                    outline_cap(depth_map, kept, &k, (p.u, p.v), x, jump, s.growing.r_max)
                })
                .collect();
            let capped = grow_spheres_within(&surface, &caps, &s.growing);
            (spheres, peaks) = capped
                .into_iter()
                .zip(surface)
                .zip(peaks)
                .filter(|((sphere, _), _)| sphere.r > 0.0)
                .unzip();
        }
        spheres
            .into_iter()
            .zip(peaks)
            .map(|((sphere, _), p)| Berry {
                u: p.u,
                v: p.v,
                centre_mm: sphere.centre,
                r_mm: sphere.r,
                persistence_mm: f64::from(p.persistence) / scale * unit,
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_protocol::capture::{Distortion, Extrinsics, Intrinsics};
    use vinescan_protocol::time::Timestamp;

    /// A frame of a background at 600 mm and berries (centre, radius, mm) rendered as
    /// spheres with a ToF-like pointed tip of `tip_mm`, through an ideal 320 × 240 camera.
    fn frame(berries: &[([f64; 3], f64)], tip_mm: f64) -> DepthFrame {
        let k = Intrinsics::from_fov(320, 240, 58.5, 46.6);
        let mut depth = vec![600u16; 320 * 240];
        for v in 0..240 {
            for u in 0..320 {
                let ray = [
                    (f64::from(u) - k.cx) / k.fx,
                    (f64::from(v) - k.cy) / k.fy,
                    1.0,
                ];
                let rn = (ray[0] * ray[0] + ray[1] * ray[1] + 1.0).sqrt();
                let d = [ray[0] / rn, ray[1] / rn, 1.0 / rn];
                for (c, r) in berries {
                    let b = d[0] * c[0] + d[1] * c[1] + d[2] * c[2];
                    let cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2] - r * r;
                    let disc = b * b - cc;
                    if disc < 0.0 {
                        continue;
                    }
                    let t = b - disc.sqrt();
                    // Off-centre rays read deeper: the pointed peak.
                    let off = (1.0 - disc.sqrt() / r).clamp(0.0, 1.0);
                    let z = t * d[2] + tip_mm * off;
                    let i = (v * 320 + u) as usize;
                    depth[i] = depth[i].min(z.round() as u16);
                }
            }
        }
        DepthFrame {
            acquired_at: Timestamp(1),
            intrinsics: k,
            distortion: Distortion::None,
            confidence: depth.iter().map(|&d| if d > 0 { 255 } else { 0 }).collect(),
            depth,
            depth_unit_mm: 1.0,
            color: None,
            ir: None,
            depth_to_color: Extrinsics::IDENTITY,
        }
    }

    #[test]
    fn separate_berries_are_found_where_they_are_and_sized() {
        let truth = [
            ([-40.0, 0.0, 350.0], 8.0),
            ([0.0, -20.0, 340.0], 9.0),
            ([35.0, 25.0, 360.0], 7.0),
        ];
        let f = frame(&truth, 3.0);
        let found = BerryDetector::new().detect(&f, &BerrySettings::default());
        assert_eq!(found.len(), 3, "{found:?}");
        for (c, _) in &truth {
            let nearest = found
                .iter()
                .map(|b| ((b.centre_mm[0] - c[0]).powi(2) + (b.centre_mm[1] - c[1]).powi(2)).sqrt())
                .fold(f64::INFINITY, f64::min);
            // Laterally within 3 mm: the peak is the berry's nearest point in depth (right
            // in front of its centre), and the thesis puts the centre r behind it along
            // the viewing ray, which off axis moves it outwards by r·x/|X| (about 1 mm
            // for r = 10 mm at 40 mm off axis), plus a pixel (1.3 mm here) of peak
            // position. Separate berries grow to r_max (10 mm).
            assert!(nearest < 3.0, "{c:?}: {nearest} mm off");
        }
        assert!(found.iter().all(|b| b.persistence_mm >= 3.0));
    }

    #[test]
    fn the_outline_sizes_a_berry_with_no_neighbour_and_finds_the_same_berries() {
        // Two separate berries over the background: the thesis grows both to r_max.
        let truth = [([-30.0, 0.0, 300.0], 6.0), ([30.0, 0.0, 320.0], 9.0)];
        let f = frame(&truth, 3.0);
        let thesis = BerryDetector::new().detect(&f, &BerrySettings::default());
        let s = BerrySettings {
            outline_drop_mm: Some(5.0),
            ..BerrySettings::default()
        };
        let outline = BerryDetector::new().detect(&f, &s);
        assert_eq!(thesis.len(), 2, "{thesis:?}");
        assert!(thesis.iter().all(|b| b.r_mm == 10.0), "{thesis:?}");
        assert_eq!(outline.len(), 2, "{outline:?}");
        for (c, r) in truth {
            let b = outline
                .iter()
                .find(|b| (b.centre_mm[0] - c[0]).abs() < 5.0)
                .unwrap();
            // Within the outline's tolerance of a pixel (1.05 mm at 300 mm here) and a
            // pixel of outline position.
            assert!((b.r_mm - r).abs() <= 2.0, "{c:?} r {r}: {b:?}");
            assert!((b.centre_mm[2] - c[2]).abs() <= 2.0, "{c:?}: {b:?}");
            assert_eq!((b.u, b.v), {
                let t = thesis
                    .iter()
                    .find(|t| (t.centre_mm[0] - c[0]).abs() < 5.0)
                    .unwrap();
                (t.u, t.v)
            });
        }
    }

    #[test]
    fn a_step_cut_finds_a_berry_partly_behind_another() {
        // A berry (r 9 mm) hides part of one behind it; the rear one's centre is seen.
        let front = ([0.0, 0.0, 340.0], 9.0);
        let rear = ([13.0, 0.0, 352.0], 9.0);
        let f = frame(&[front, rear], 3.0);
        let s = BerrySettings {
            min_persistence_mm: 3.0,
            ..BerrySettings::default()
        };
        let near_rear = |found: &[Berry]| {
            found
                .iter()
                .filter(|b| (b.centre_mm[0] - rear.0[0]).abs() < 4.0)
                .count()
        };
        let thesis = BerryDetector::new().detect(&f, &s);
        let cut = BerryDetector::new().detect(
            &f,
            &BerrySettings {
                max_step_mm: Some(1.0),
                ..s
            },
        );
        assert_eq!(near_rear(&thesis), 0, "{thesis:?}");
        assert_eq!(near_rear(&cut), 1, "{cut:?}");
        assert_eq!(cut.len(), 2, "{cut:?}");
    }

    #[test]
    fn scattered_missing_pixels_do_not_hide_a_berry_but_a_real_edge_does() {
        let mut f = frame(&[([0.0, 0.0, 350.0], 9.0)], 3.0);
        // Drop every 13th pixel: isolated holes all over the berry.
        for i in (0..f.depth.len()).step_by(13) {
            f.depth[i] = 0;
            f.confidence[i] = 0;
        }
        let s = BerrySettings::default();
        assert_eq!(BerryDetector::new().detect(&f, &s).len(), 1);
        let unclosed = BerrySettings { close_px: 0, ..s };
        assert!(BerryDetector::new().detect(&f, &unclosed).is_empty());
        // The closing keeps a real edge: a berry cut by a wide band of missing depth
        // right through its peak is dropped.
        let mut g = frame(&[([0.0, 0.0, 350.0], 9.0)], 3.0);
        for v in 115..126 {
            for u in 0..320 {
                g.depth[v * 320 + u] = 0;
                g.confidence[v * 320 + u] = 0;
            }
        }
        assert!(BerryDetector::new()
            .detect(&g, &s)
            .iter()
            .all(|b| !(110..=130).contains(&b.v)));
    }

    #[test]
    fn low_confidence_far_pixels_and_edges_are_masked_out() {
        let mut f = frame(&[([0.0, 0.0, 350.0], 8.0)], 3.0);
        let s = BerrySettings::default();
        assert_eq!(BerryDetector::new().detect(&f, &s).len(), 1);
        // Beyond the range limit nothing is left.
        let near = BerrySettings {
            max_range_mm: Some(300.0),
            ..s
        };
        assert!(BerryDetector::new().detect(&f, &near).is_empty());
        // Half confidence everywhere: below the 50 % threshold.
        f.confidence.iter_mut().for_each(|c| *c = 127);
        assert!(BerryDetector::new().detect(&f, &s).is_empty());
        // A berry touching the image border is within 7 px of the edge.
        let edge = frame(&[([-88.0, 0.0, 350.0], 8.0)], 3.0);
        let found = BerryDetector::new().detect(&edge, &s);
        assert!(found.iter().all(|b| b.u >= 7), "{found:?}");
        // Planes that do not match the intrinsics give nothing.
        let mut bad = frame(&[], 0.0);
        bad.depth.pop();
        assert!(BerryDetector::new().detect(&bad, &s).is_empty());
    }

    #[test]
    fn the_edge_filter_by_radius_keeps_a_small_berry_at_the_outline_only() {
        // A small berry at a bunch's outline (background beyond the range on its
        // left), pressed against a big one on its right.
        let small = ([-12.0, 0.0, 350.0], 5.0);
        let big = ([1.0, 0.0, 350.0], 8.0);
        let f = frame(&[small, big], 3.0);
        let mut s = BerrySettings {
            max_range_mm: Some(400.0),
            ..BerrySettings::default()
        };
        s.growing.overlap_allowed = 0.0;
        let at_small = |found: &[Berry]| {
            found
                .iter()
                .filter(|b| (b.centre_mm[0] - small.0[0]).abs() < small.1)
                .count()
        };
        let thesis = BerryDetector::new().detect(&f, &s);
        assert_eq!(at_small(&thesis), 0, "{thesis:?}");
        let by_radius = BerrySettings {
            edge_radius_fraction: Some(0.5),
            ..s
        };
        let found = BerryDetector::new().detect(&f, &by_radius);
        assert_eq!(at_small(&found), 1, "{found:?}");
        assert_eq!(found.len(), 2, "{found:?}");
        // A plane leaning towards its own outline peaks at the outline: still dropped.
        let mut plane = frame(&[], 0.0);
        for v in 60..180usize {
            for u in 100..220usize {
                plane.depth[v * 320 + u] = (330 + (u - 100) / 2) as u16;
            }
        }
        let found = BerryDetector::new().detect(&plane, &by_radius);
        assert!(found.is_empty(), "{found:?}");
    }

    #[test]
    fn a_leaf_peaking_on_its_outline_over_a_deeper_surface_is_dropped_with_drops() {
        // A berry, and a leaf leaning towards its own left edge, both over a
        // background at 600 mm that the range keeps: no mask edge near either.
        let mut f = frame(&[([-60.0, 0.0, 350.0], 8.0)], 3.0);
        for v in 60..180usize {
            for u in 180..300usize {
                f.depth[v * 320 + u] = (330 + (u - 180) / 2) as u16;
            }
        }
        let s = BerrySettings {
            edge_radius_fraction: Some(0.2),
            ..BerrySettings::default()
        };
        let found = BerryDetector::new().detect(&f, &s);
        assert!(found.iter().any(|b| b.u >= 180), "{found:?}");
        let drops = BerrySettings {
            drop_off_mm: Some(5.0),
            ..s
        };
        let found = BerryDetector::new().detect(&f, &drops);
        assert_eq!(found.len(), 1, "{found:?}");
        assert!(found[0].u < 180, "{found:?}");
    }

    #[test]
    fn every_detector_key_of_the_table_reaches_the_detector() {
        let cfg = BerriesConfig {
            min_confidence: 100,
            max_range_mm: Some(500.0),
            min_persistence_mm: Some(2.5),
            edge_px: Some(6.0),
            edge_radius_fraction: Some(0.2),
            drop_off_mm: Some(5.0),
            outline_drop_mm: Some(4.0),
            overlap_allowed: Some(0.0),
            smooth_px: Some(1),
            max_step_mm: Some(1.0),
            smooth_max_diff_mm: Some(2.0),
            berry_bias_mm: 8.0,
            ..BerriesConfig::default()
        };
        assert_eq!(
            BerrySettings::from_config(&cfg),
            BerrySettings {
                min_confidence: 100,
                max_range_mm: Some(500.0),
                min_persistence_mm: 2.5,
                edge_px: 6.0,
                edge_radius_fraction: Some(0.2),
                drop_off_mm: Some(5.0),
                outline_drop_mm: Some(4.0),
                smooth_px: 1,
                max_step_mm: Some(1.0),
                smooth_max_diff_mm: Some(2.0),
                berry_bias_mm: 8.0,
                growing: Growing {
                    overlap_allowed: 0.0,
                    ..Growing::default()
                },
                ..BerrySettings::default()
            }
        );
        // Unset keys take the chain's values; a key set overrides the chain.
        assert_eq!(
            BerrySettings::from_config(&BerriesConfig::default()),
            BerrySettings::default()
        );
        let recommended = BerriesConfig {
            chain: DetectorChain::Recommended,
            ..BerriesConfig::default()
        };
        assert_eq!(
            BerrySettings::from_config(&recommended),
            BerrySettings::recommended()
        );
        let over = BerriesConfig {
            drop_off_mm: Some(4.0),
            smooth_px: Some(2),
            ..recommended
        };
        assert_eq!(
            BerrySettings::from_config(&over),
            BerrySettings {
                drop_off_mm: Some(4.0),
                smooth_px: 2,
                ..BerrySettings::recommended()
            }
        );
    }
}
