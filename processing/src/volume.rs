//! The acoustic volume of a scan (thesis app. 1 §V; FACTS "Acoustic processing"): per
//! phase a grid of points × depth bins of [`PointProfile`]s, occupancy at a fraction of
//! the scan's maximum, the variance filter, and the volume per region in mL.
//!
//! - The occupancy threshold is `occupancy_threshold × max` with the maximum of the mean
//!   RMS over the **whole scan** (every phase), so phases are comparable.
//! - A voxel is the box of one point's step (`step_x × step_y`) and one bin; its volume
//!   is `step_x·step_y·bin / 1000` mL (10 mL for the thesis's 20 × 50 × 10 mm).
//! - A voxel is in a region when its centre (the point's gantry position x, y and the
//!   bin's depth) is in the region's box.
//! - Variance filtered: occupied and not moving; moving is `q > variance_threshold` for
//!   [`VarianceMethod::Correlated`], `σ²-RMS ≥ variance_threshold × (scan max)` for
//!   [`VarianceMethod::Thesis`].

use crate::pipeline::PointProfile;
use vinescan_protocol::config::{ProcessingConfig, VarianceMethod};

/// One processed point of a phase.
#[derive(Debug, Clone, PartialEq)]
pub struct PointVoxels {
    /// Gantry position, mm (rig frame).
    pub x_mm: f64,
    /// Gantry position, mm (rig frame).
    pub y_mm: f64,
    /// The point's profiles.
    pub profile: PointProfile,
}

/// One phase of a scan: `nx × ny` points, `None` where a point could not be processed.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseVolume {
    /// The phase's name.
    pub name: String,
    /// Points by grid index `grid_y · nx + grid_x`.
    pub points: Vec<Option<PointVoxels>>,
}

/// A scan's volume.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanVolume {
    /// Columns.
    pub nx: usize,
    /// Rows.
    pub ny: usize,
    /// Column step, mm.
    pub step_x_mm: f64,
    /// Row step, mm.
    pub step_y_mm: f64,
    /// Depth bin centres, mm.
    pub depths_mm: Vec<f64>,
    /// Depth bin, mm.
    pub bin_mm: f64,
    /// Phases in plan order.
    pub phases: Vec<PhaseVolume>,
}

/// The volume of one region in one phase.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RegionVolume {
    /// Occupied voxels of the mean volume.
    pub mean_voxels: usize,
    /// Occupied voxels that are not moving.
    pub filtered_voxels: usize,
    /// `mean_voxels × voxel`, mL.
    pub mean_ml: f64,
    /// `filtered_voxels × voxel`, mL.
    pub variance_filtered_ml: f64,
}

impl ScanVolume {
    /// An empty volume for a grid and the processing's bins, with `phases` by name.
    pub fn new(
        nx: usize,
        ny: usize,
        step_x_mm: f64,
        step_y_mm: f64,
        cfg: &ProcessingConfig,
        phases: &[String],
    ) -> Self {
        Self {
            nx,
            ny,
            step_x_mm,
            step_y_mm,
            depths_mm: (0..cfg.bin_count()).map(|i| cfg.bin_centre_mm(i)).collect(),
            bin_mm: cfg.bin_mm,
            phases: phases
                .iter()
                .map(|name| PhaseVolume {
                    name: name.clone(),
                    points: vec![None; nx * ny],
                })
                .collect(),
        }
    }

    /// Volume of one voxel, mL.
    pub fn voxel_ml(&self) -> f64 {
        self.step_x_mm * self.step_y_mm * self.bin_mm / 1000.0
    }

    fn profiles(&self) -> impl Iterator<Item = &PointVoxels> {
        self.phases.iter().flat_map(|p| p.points.iter().flatten())
    }

    /// The scan's maximum mean RMS over every phase (0 for an empty scan).
    pub fn max_mean(&self) -> f64 {
        self.profiles()
            .flat_map(|p| p.profile.mean_rms.iter())
            .fold(0.0, |m, &v| if v > m { v } else { m })
    }

    /// The scan's maximum variance voxel.
    pub fn max_variance(&self) -> f64 {
        self.profiles()
            .flat_map(|p| p.profile.variance.iter())
            .fold(0.0, |m, &v| if v > m { v } else { m })
    }

    /// The occupancy and moving rules of this scan under `cfg` (thresholds against the
    /// scan's maxima): the one rule that [`ScanVolume::region_volumes`], the voxel
    /// export and the isosurfaces share.
    pub fn occupancy(&self, cfg: &ProcessingConfig) -> Occupancy {
        let variance_limit = match cfg.variance_method {
            VarianceMethod::Correlated => cfg.variance_threshold,
            VarianceMethod::Thesis => cfg.variance_threshold * self.max_variance(),
        };
        Occupancy {
            level: cfg.occupancy_threshold * self.max_mean(),
            variance_limit,
            method: cfg.variance_method,
        }
    }

    /// Gantry position of grid cell (0, 0), mm: the mean over the processed points of
    /// `position − grid index × step` (the plan puts point `(i, j)` at
    /// `origin + (i·step_x, j·step_y)`); (0, 0) for an empty scan.
    pub fn grid_origin_mm(&self) -> [f64; 2] {
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
        for phase in &self.phases {
            for (gi, p) in phase.points.iter().enumerate() {
                if let Some(p) = p {
                    let (gx, gy) = self.grid_cell(gi);
                    sx += p.x_mm - gx as f64 * self.step_x_mm;
                    sy += p.y_mm - gy as f64 * self.step_y_mm;
                    n += 1;
                }
            }
        }
        if n == 0 {
            [0.0, 0.0]
        } else {
            [sx / n as f64, sy / n as f64]
        }
    }

    /// `(grid_x, grid_y)` of the point at index `gi` of a phase's `points`.
    pub fn grid_cell(&self, gi: usize) -> (usize, usize) {
        let nx = self.nx.max(1);
        (gi % nx, gi / nx)
    }

    /// Per phase (in order), per region of `cfg` (in order): the volumes.
    pub fn region_volumes(&self, cfg: &ProcessingConfig) -> Vec<Vec<RegionVolume>> {
        let rule = self.occupancy(cfg);
        let voxel = self.voxel_ml();
        self.phases
            .iter()
            .map(|phase| {
                cfg.regions
                    .iter()
                    .map(|region| {
                        let mut rv = RegionVolume::default();
                        for p in phase.points.iter().flatten() {
                            for (i, &z) in self.depths_mm.iter().enumerate() {
                                if !region.contains(p.x_mm, p.y_mm, z) {
                                    continue;
                                }
                                let (m, v) = p.profile.bin(i);
                                if rule.occupied(m) {
                                    rv.mean_voxels += 1;
                                    if !rule.moving(v) {
                                        rv.filtered_voxels += 1;
                                    }
                                }
                            }
                        }
                        rv.mean_ml = rv.mean_voxels as f64 * voxel;
                        rv.variance_filtered_ml = rv.filtered_voxels as f64 * voxel;
                        rv
                    })
                    .collect()
            })
            .collect()
    }
}

/// The occupancy and moving rules of one scan (from [`ScanVolume::occupancy`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Occupancy {
    /// Mean RMS at and above which a voxel is occupied, V (`occupancy_threshold × max`);
    /// nothing is occupied when it is 0 (an empty or silent scan).
    pub level: f64,
    /// The variance limit: `q` for [`VarianceMethod::Correlated`], V² for
    /// [`VarianceMethod::Thesis`] (`variance_threshold × max variance`).
    pub variance_limit: f64,
    /// Which variance the limit applies to.
    pub method: VarianceMethod,
}

impl Occupancy {
    /// Whether a voxel of mean RMS `mean` is occupied.
    pub fn occupied(&self, mean: f64) -> bool {
        self.level > 0.0 && mean >= self.level
    }

    /// Whether a voxel of variance `variance` is moving (see the module docs).
    pub fn moving(&self, variance: f64) -> bool {
        match self.method {
            VarianceMethod::Correlated => variance > self.variance_limit,
            VarianceMethod::Thesis => variance >= self.variance_limit && self.variance_limit > 0.0,
        }
    }
}

impl PointProfile {
    /// `(mean RMS, variance)` of bin `i`, 0 for a bin the profile does not have.
    pub fn bin(&self, i: usize) -> (f64, f64) {
        (
            self.mean_rms.get(i).copied().unwrap_or(0.0),
            self.variance.get(i).copied().unwrap_or(0.0),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_protocol::config::Region;

    fn profile(mean: &[f64], var: &[f64]) -> PointProfile {
        PointProfile {
            mean_rms: mean.to_vec(),
            variance: var.to_vec(),
            speed_of_sound_m_s: 345.0,
        }
    }

    #[test]
    fn region_volumes_count_occupied_and_still_voxels() {
        let mut cfg = ProcessingConfig {
            range_min_mm: 500.0,
            range_max_mm: 540.0, // bins at 510, 520, 530
            ..ProcessingConfig::default()
        };
        cfg.regions.push(Region {
            name: "left".into(),
            x_min_mm: -1.0,
            x_max_mm: 1.0,
            y_min_mm: -1.0,
            y_max_mm: 1.0,
            z_min_mm: 505.0,
            z_max_mm: 515.0,
        });
        cfg.validate().expect("test value");
        let mut v = ScanVolume::new(2, 1, 20.0, 50.0, &cfg, &["static".into()]);
        assert_eq!(v.depths_mm, vec![510.0, 520.0, 530.0]);
        assert!((v.voxel_ml() - 10.0).abs() < 1e-12);
        v.phases[0].points[0] = Some(PointVoxels {
            x_mm: 0.0,
            y_mm: 0.0,
            profile: profile(&[1.0, 0.05, 0.5], &[0.0, 0.0, 0.9]),
        });
        v.phases[0].points[1] = Some(PointVoxels {
            x_mm: 20.0,
            y_mm: 0.0,
            profile: profile(&[0.2, 0.0, 0.0], &[0.05, 0.0, 0.0]),
        });
        let r = v.region_volumes(&cfg);
        // all: occupied 1.0, 0.5, 0.2 (≥ 0.1); 0.5 is moving (0.9 > 0.1).
        assert_eq!(r[0][0].mean_voxels, 3);
        assert_eq!(r[0][0].filtered_voxels, 2);
        assert!((r[0][0].mean_ml - 30.0).abs() < 1e-9);
        assert!((r[0][0].variance_filtered_ml - 20.0).abs() < 1e-9);
        // left: only the first point's 510 mm voxel.
        assert_eq!(r[0][1].mean_voxels, 1);
        assert_eq!(r[0][1].filtered_voxels, 1);
        // The thesis method thresholds against the scan's maximum variance (0.9).
        cfg.variance_method = VarianceMethod::Thesis;
        cfg.variance_threshold = 0.5;
        let r = v.region_volumes(&cfg);
        assert_eq!(r[0][0].filtered_voxels, 2);
        // An empty scan has no volume.
        let e = ScanVolume::new(1, 1, 20.0, 50.0, &cfg, &["static".into()]);
        assert_eq!(e.region_volumes(&cfg)[0][0], RegionVolume::default());
    }
}
