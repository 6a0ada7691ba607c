//! Berries in one depth frame: the thesis's detection and sizing chain (ch. 4 §3–5)
//! assembled from [`crate::depth_peaks`] and [`crate::berry_sizing`].
//!
//! 1. Keep pixels with confidence ≥ `min_confidence` (thesis: 50 %, 128 of 255) and,
//!    if set, depth ≤ `max_range_mm` (thesis, lab: 300 mm).
//! 2. Peaks of the kept depth map with persistence ≥ `min_persistence_mm` (the thesis
//!    gives no value; default 3 mm, an assumption), optionally after a masked sliding
//!    mean of radius `smooth_px` (default 0: none, as the thesis).
//! 3. Drop peaks closer than `edge_px` to the kept region's edge (thesis: 7 px). The
//!    edge is that of the kept region after a morphological closing of radius
//!    `close_px` (default 1: a 3 × 3 dilation, then erosion), so that isolated missing
//!    pixels inside a berry, which ToF cameras drop here and there, do not count as
//!    edges (an assumption: without it a few percent of scattered dropout puts an
//!    "edge" within 7 px of every peak).
//! 4. Back-project each peak (its depth less `berry_bias_mm`, the camera's known depth
//!    bias on berries, if set), grow one sphere per peak together.

use crate::berry_sizing::{back_project, edge_distance, grow_spheres, Growing};
use crate::depth_peaks::PeakFinder;
use crate::peak_snap::SmoothedDepth;
use vinescan_protocol::capture::DepthFrame;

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
            close_px: 1,
            berry_bias_mm: 0.0,
            smooth_px: 0,
            growing: Growing::default(),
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
    closed: Vec<bool>,
    scratch: Vec<bool>,
    smoothed: Vec<u16>,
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
        let n = k.width as usize * k.height as usize;
        if frame.depth.len() != n || frame.confidence.len() != n || frame.depth_unit_mm <= 0.0 {
            return Vec::new();
        }
        let unit = frame.depth_unit_mm;
        let max_counts = s.max_range_mm.map(|r| r / unit);
        self.kept.clear();
        self.kept
            .extend(frame.depth.iter().zip(&frame.confidence).map(|(&d, &c)| {
                d != 0 && c >= s.min_confidence && max_counts.is_none_or(|m| f64::from(d) <= m)
            }));
        // Peaks of the raw depth, or of its masked mean in tenths of a depth unit.
        let scale = if s.smooth_px > 0 {
            let Some(j) = SmoothedDepth::with_radius(
                &frame.depth,
                &self.kept,
                k.width,
                k.height,
                s.smooth_px as usize,
            ) else {
                return Vec::new();
            };
            self.smoothed.clear();
            self.smoothed
                .extend(j.values().iter().zip(&self.kept).map(|(&v, &keep)| {
                    if keep && !v.is_nan() {
                        (f64::from(v) * SMOOTH_SCALE).round().clamp(1.0, 65535.0) as u16
                    } else {
                        0
                    }
                }));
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
        let peaks = self.peaks.find_peaks(
            depth_map,
            Some(&self.kept),
            k.width,
            k.height,
            min_persistence,
        );
        close(
            &self.kept,
            &mut self.closed,
            &mut self.scratch,
            k.width as usize,
            k.height as usize,
            s.close_px as usize,
        );
        let edge = edge_distance(&self.closed, k.width, k.height);
        let peaks: Vec<_> = peaks
            .into_iter()
            .filter(|p| edge[p.v as usize * k.width as usize + p.u as usize] >= s.edge_px)
            .collect();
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
        grow_spheres(&surface, &s.growing)
            .into_iter()
            .zip(&peaks)
            .filter(|(sphere, _)| sphere.r > 0.0)
            .map(|(sphere, p)| Berry {
                u: p.u,
                v: p.v,
                centre_mm: sphere.centre,
                r_mm: sphere.r,
                persistence_mm: f64::from(p.persistence) / scale * unit,
            })
            .collect()
    }
}

/// Morphological closing of `mask` by a square of radius `r` (dilation, then erosion)
/// into `out`; pixels beyond the image count as outside for both.
fn close(mask: &[bool], out: &mut Vec<bool>, tmp: &mut Vec<bool>, w: usize, h: usize, r: usize) {
    out.clear();
    out.extend_from_slice(mask);
    if r == 0 {
        return;
    }
    // Separable square structuring element: rows, then columns.
    let pass = |src: &[bool], dst: &mut Vec<bool>, any: bool, along_rows: bool| {
        dst.clear();
        dst.resize(src.len(), false);
        for v in 0..h {
            for u in 0..w {
                let (lo, hi, fixed) = if along_rows { (u, w, v) } else { (v, h, u) };
                let a = lo.saturating_sub(r);
                let b = (lo + r).min(hi - 1);
                let at = |t: usize| {
                    if along_rows {
                        src[fixed * w + t]
                    } else {
                        src[t * w + fixed]
                    }
                };
                let inside_image = lo >= r && lo + r < hi;
                dst[v * w + u] = if any {
                    (a..=b).any(at)
                } else {
                    inside_image && (a..=b).all(at)
                };
            }
        }
    };
    // Dilation (mask → tmp → out), then erosion (out → tmp → out).
    pass(mask, tmp, true, true);
    pass(tmp, out, true, false);
    pass(out, tmp, false, true);
    pass(tmp, out, false, false);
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
}
