//! The occupied voxels of one phase of a [`ScanVolume`], placed where the scene is.
//!
//! # Frame
//!
//! The array sits at the rig origin and looks along the rig's z (depth, away from the
//! array; `protocol::topics::frames`). The vine hangs from the gantry carriage, so the
//! gantry moves the *scene*, not the array: the simulator puts a vine-frame point `p` at
//! rig `p + (gantry − gantry_centre)` in x and y (`simulator/src/world.rs`), and the
//! recording's `gantry/pose` is the transform `rig` → `vine` with translation
//! `(gantry_x, gantry_y, 0)` (`protocol::convert::gantry_pose`). A point recorded at gantry
//! position `(gx, gy)` sees, along the array axis at depth `d`, the rig point `(0, 0, d)`,
//! which is the point **`(−gx, −gy, d)` of the `vine` frame**. That is where a voxel is
//! put here: its coordinates ([`Voxel::x_mm`], [`Voxel::y_mm`], [`Voxel::z_mm`]) are in the
//! recording's `vine` frame, mm, z the depth from the array plane. Plotted this way the
//! scene looks as it hangs (x right, y up, seen from the array), not turned by 180°, and
//! it stays on the scene when shown under the `vine` frame of the gantry pose. Putting a
//! voxel at `(gx, gy)` (the gantry position, the convention of the `[processing]`
//! regions) would turn the picture by 180° about the array axis.
//!
//! Like the rig frame, this frame has x right, y up and z *away* from the viewer behind
//! the array: it is left-handed. Right-handed consumers (Foxglove, MeshLab, CloudCompare)
//! need z negated ([`right_handed`]); Foxglove shows the rig's z that way too.
//!
//! # Rules
//!
//! Occupied and moving are [`ScanVolume::occupancy`], the rule of
//! [`ScanVolume::region_volumes`]; regions are tested on the gantry position, as there.

use crate::volume::ScanVolume;
use vinescan_protocol::config::ProcessingConfig;

/// One occupied voxel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Voxel {
    /// `vine` frame x of the voxel's centre, mm: minus the point's gantry x.
    pub x_mm: f64,
    /// `vine` frame y of the voxel's centre, mm: minus the point's gantry y.
    pub y_mm: f64,
    /// Depth of the voxel's bin centre from the array plane, mm.
    pub z_mm: f64,
    /// Grid column of the point.
    pub grid_x: usize,
    /// Grid row of the point.
    pub grid_y: usize,
    /// Depth bin.
    pub bin: usize,
    /// Mean RMS of the bin, V.
    pub mean_rms: f64,
    /// The bin's variance value (see `PointProfile::variance`).
    pub variance: f64,
    /// Whether the variance filter marks it moving.
    pub moving: bool,
    /// Bit `r` set when the voxel is in region `r` of `cfg.regions` (at most 64 regions).
    pub regions: u64,
}

/// The `vine` frame position of what the array sees at depth `depth_mm` from gantry
/// position `(gantry_x_mm, gantry_y_mm)` (see the module docs).
pub fn vine_position_mm(gantry_x_mm: f64, gantry_y_mm: f64, depth_mm: f64) -> [f64; 3] {
    [-gantry_x_mm, -gantry_y_mm, depth_mm]
}

/// The same point in a right-handed frame (x right, y up, z from the vine towards the
/// array, as Foxglove shows the rig): z negated.
pub fn right_handed(p: [f64; 3]) -> [f64; 3] {
    [p[0], p[1], -p[2]]
}

/// The occupied voxels of phase `phase` (none for a phase the volume does not have), in
/// grid order then depth.
pub fn occupied_voxels(volume: &ScanVolume, phase: usize, cfg: &ProcessingConfig) -> Vec<Voxel> {
    let Some(ph) = volume.phases.get(phase) else {
        return Vec::new();
    };
    let rule = volume.occupancy(cfg);
    let mut out = Vec::new();
    for (gi, p) in ph.points.iter().enumerate() {
        let Some(p) = p else { continue };
        let (grid_x, grid_y) = volume.grid_cell(gi);
        for (bin, &z) in volume.depths_mm.iter().enumerate() {
            let (mean_rms, variance) = p.profile.bin(bin);
            if !rule.occupied(mean_rms) {
                continue;
            }
            let regions = cfg
                .regions
                .iter()
                .take(64)
                .enumerate()
                .filter(|(_, r)| r.contains(p.x_mm, p.y_mm, z))
                .fold(0u64, |m, (r, _)| m | (1u64 << r));
            let [x_mm, y_mm, z_mm] = vine_position_mm(p.x_mm, p.y_mm, z);
            out.push(Voxel {
                x_mm,
                y_mm,
                z_mm,
                grid_x,
                grid_y,
                bin,
                mean_rms,
                variance,
                moving: rule.moving(variance),
                regions,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::PointProfile;
    use crate::volume::PointVoxels;
    use vinescan_protocol::config::{Region, VarianceMethod};

    /// A 3 × 2 grid over 500–600 mm with a pseudo-random profile per point.
    fn volume(cfg: &ProcessingConfig) -> ScanVolume {
        let mut v = ScanVolume::new(3, 2, 20.0, 50.0, cfg, &["a".into(), "b".into()]);
        let n = v.depths_mm.len();
        let mut seed = 12345u64;
        let mut next = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for phase in &mut v.phases {
            for gi in 0..6 {
                if gi == 4 {
                    continue; // a missing point
                }
                let mean = (0..n).map(|_| next().powi(3)).collect();
                let var = (0..n).map(|_| next() * 0.3).collect();
                phase.points[gi] = Some(PointVoxels {
                    x_mm: 100.0 + (gi % 3) as f64 * 20.0,
                    y_mm: 200.0 + (gi / 3) as f64 * 50.0,
                    profile: PointProfile {
                        mean_rms: mean,
                        variance: var,
                        speed_of_sound_m_s: 345.0,
                    },
                });
            }
        }
        v
    }

    fn cfg() -> ProcessingConfig {
        let mut cfg = ProcessingConfig {
            range_min_mm: 500.0,
            range_max_mm: 600.0,
            occupancy_threshold: 0.2,
            ..ProcessingConfig::default()
        };
        cfg.regions.push(Region {
            name: "left".into(),
            x_min_mm: 90.0,
            x_max_mm: 110.0,
            y_min_mm: 0.0,
            y_max_mm: 1000.0,
            z_min_mm: 0.0,
            z_max_mm: 550.0,
        });
        cfg.validate().expect("test value");
        cfg
    }

    #[test]
    fn voxel_counts_equal_the_region_volumes_for_both_variance_methods() {
        let mut cfg = cfg();
        let v = volume(&cfg);
        for method in [VarianceMethod::Correlated, VarianceMethod::Thesis] {
            cfg.variance_method = method;
            let volumes = v.region_volumes(&cfg);
            for (phase, per_region) in volumes.iter().enumerate() {
                let voxels = occupied_voxels(&v, phase, &cfg);
                assert!(!voxels.is_empty());
                for (r, rv) in per_region.iter().enumerate() {
                    let inside: Vec<_> =
                        voxels.iter().filter(|x| x.regions >> r & 1 == 1).collect();
                    assert_eq!(inside.len(), rv.mean_voxels, "{method:?} region {r}");
                    let still = inside.iter().filter(|x| !x.moving).count();
                    assert_eq!(still, rv.filtered_voxels, "{method:?} region {r}");
                }
            }
        }
    }

    #[test]
    fn voxels_sit_in_the_vine_frame_opposite_the_gantry() {
        let cfg = cfg();
        let v = volume(&cfg);
        let voxels = occupied_voxels(&v, 1, &cfg);
        for x in &voxels {
            let p = v.phases[1].points[x.grid_y * 3 + x.grid_x]
                .as_ref()
                .expect("occupied voxels come from processed points");
            assert_eq!((x.x_mm, x.y_mm), (-p.x_mm, -p.y_mm));
            assert_eq!(x.z_mm, v.depths_mm[x.bin]);
            assert!(x.mean_rms >= 0.2 * v.max_mean());
            assert_ne!(
                (x.grid_x, x.grid_y),
                (1, 1),
                "the missing point has no voxels"
            );
        }
        assert!(occupied_voxels(&v, 2, &cfg).is_empty());
        assert_eq!(right_handed([1.0, 2.0, 3.0]), [1.0, 2.0, -3.0]);
    }

    #[test]
    fn an_empty_scan_has_no_voxels() {
        let cfg = cfg();
        let v = ScanVolume::new(3, 2, 20.0, 50.0, &cfg, &["a".into()]);
        assert!(occupied_voxels(&v, 0, &cfg).is_empty());
    }
}
