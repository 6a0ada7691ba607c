//! Live acoustic volumes: each point of a scan through the thesis's pipeline
//! (`vinescan_processing::PointProcessor`, the same one `vinescan process` runs) as
//! soon as its recordings are in, on the processing sink's thread.
//!
//! - A point is processed only when it has exactly the plan's recordings, indexed 0, 1,
//!   2, …, each of the scan's first recording's shape, rate and scale; otherwise it is
//!   that point's error, in words, and the volumes leave it out.
//! - The processor is planned on the scan's first recording (its rate and shape); the
//!   transmit reference is the waveform the scan fires. The speed of sound comes from
//!   the point's air temperature.
//! - After each point: its voxels — the depth bins at or above the occupancy threshold of
//!   the scan **so far** (the final threshold, relative to the whole scan's maximum, can
//!   only be known at the end) — go out on `/acoustic/voxels`, and the volumes so far
//!   into the status.
//! - At the end ([`ScanVolumes::from_outcomes`]): the volumes over every processed
//!   point with the final threshold, as the scan's summary (`volumes_ml`, the same
//!   shape as `vinescan process --json`), a `acoustic_volumes` metadata record and the
//!   `/acoustic/volume` scene.

use crate::processing_sink::{LiveOutput, PointJob, PointOutcome, PointProcessor};
use crate::sinks::Encoded;
use vinescan_processing::frame_shape::FrameShape;
use vinescan_processing::{
    phase_isosurface, transmit_reference, IsoField, Mesh, PointSignals, PointVoxels, ScanVolume,
};
use vinescan_protocol::capture::AcousticFrame;
use vinescan_protocol::config::ProcessingConfig;
use vinescan_protocol::plan::ScanPlan;
use vinescan_protocol::proto::v1;
use vinescan_protocol::scene3d::{self, PhaseScene, VoxelPoint};
use vinescan_protocol::time::Timestamp;
use vinescan_protocol::topics;
use vinescan_protocol::waveform::Waveform;

/// One processed point: where it goes in the volume and its profiles.
#[derive(Debug, Clone, PartialEq)]
pub struct LivePoint {
    /// Index of the point's grid cell, `grid_y · nx + grid_x`.
    pub grid_index: usize,
    /// The point's gantry position and depth profiles.
    pub voxels: PointVoxels,
}

/// The live volume processor of one scan (module docs).
pub struct VolumeProcessor {
    cfg: ProcessingConfig,
    plan: ScanPlan,
    waveform: Waveform,
    shape: Option<FrameShape>,
    processor: Option<vinescan_processing::PointProcessor>,
    volume: ScanVolume,
}

impl std::fmt::Debug for VolumeProcessor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("VolumeProcessor")
            .field("mode", &self.cfg.mode)
            .field("shape", &self.shape)
            .finish_non_exhaustive()
    }
}

impl VolumeProcessor {
    /// A processor for a scan of `plan` firing `waveform`, with `cfg` (validated by the
    /// config loader).
    pub fn new(cfg: &ProcessingConfig, plan: &ScanPlan, waveform: Waveform) -> Self {
        Self {
            volume: empty_volume(cfg, plan),
            cfg: cfg.clone(),
            plan: plan.clone(),
            waveform,
            shape: None,
            processor: None,
        }
    }

    fn planned(&mut self, first: &AcousticFrame) -> Result<(), String> {
        if self.processor.is_some() {
            return Ok(());
        }
        let reference = transmit_reference(&self.waveform, first.sample_rate_hz, self.cfg.notch);
        let p = vinescan_processing::PointProcessor::new(
            &self.cfg,
            first.sample_rate_hz,
            first.channel_count,
            first.samples_per_channel,
            reference,
        )
        .map_err(|e| format!("the processing could not be planned: {e}"))?;
        self.shape = Some(FrameShape::of(first));
        self.processor = Some(p);
        Ok(())
    }
}

fn empty_volume(cfg: &ProcessingConfig, plan: &ScanPlan) -> ScanVolume {
    let names: Vec<String> = plan.phases.iter().map(|p| p.name.clone()).collect();
    ScanVolume::new(
        plan.nx as usize,
        plan.ny as usize,
        plan.step_x_mm,
        plan.step_y_mm,
        cfg,
        &names,
    )
}

impl PointProcessor for VolumeProcessor {
    type Output = LivePoint;

    fn process(&mut self, job: &PointJob) -> Result<LivePoint, String> {
        let want = self.plan.recordings_per_point as usize;
        if job.recordings.len() != want {
            return Err(format!(
                "{} recordings, the plan has {want}",
                job.recordings.len()
            ));
        }
        if !job
            .recordings
            .iter()
            .enumerate()
            .all(|(i, (r, _))| *r as usize == i)
        {
            return Err("recording indices are not 0, 1, 2, …".into());
        }
        let Some((_, first)) = job.recordings.first() else {
            return Err("no recordings".into());
        };
        self.planned(first)?;
        let shape = self.shape.ok_or("the processing is not planned")?;
        if let Some(why) = job
            .recordings
            .iter()
            .find_map(|(i, f)| shape.mismatch(*i, f))
        {
            return Err(why);
        }
        let (nx, ny) = (self.plan.nx as usize, self.plan.ny as usize);
        let grid_index = job.ctx.point.grid_y as usize * nx + job.ctx.point.grid_x as usize;
        if grid_index >= nx * ny {
            return Err("grid cell outside the plan".into());
        }
        let phase = job.ctx.phase_index as usize;
        if phase >= self.volume.phases.len() {
            return Err(format!("phase {phase} is not in the plan"));
        }
        let Some(air) = job.air else {
            return Err("no air temperature was recorded with the point".into());
        };
        let samples: Vec<&[i16]> = job
            .recordings
            .iter()
            .map(|(_, f)| f.samples.as_slice())
            .collect();
        let signals = PointSignals {
            sample_rate_hz: shape.sample_rate_hz,
            channel_count: shape.channel_count,
            samples_per_channel: shape.samples_per_channel,
            volts_per_count: shape.volts_per_count,
            temperature_c: air.temperature_c,
            recordings: &samples,
        };
        let processor = self
            .processor
            .as_mut()
            .ok_or("the processing is not planned")?;
        let profile = processor.process(&signals).map_err(|e| e.to_string())?;
        let pos = &job.ctx.gantry_position;
        let voxels = PointVoxels {
            x_mm: pos.x_mm,
            y_mm: pos.y_mm,
            profile,
        };
        self.volume.phases[phase].points[grid_index] = Some(voxels.clone());
        Ok(LivePoint { grid_index, voxels })
    }

    fn publish(&mut self, job: &PointJob, result: &Result<LivePoint, String>, out: &LiveOutput) {
        if let Ok(point) = result {
            let rule = self.volume.occupancy(&self.cfg);
            let voxels = point_voxels(
                &self.volume,
                &point.voxels,
                job.ctx.phase_index,
                |m| rule.occupied(m),
                |v| rule.moving(v),
            );
            let at = job
                .recordings
                .last()
                .map_or(Timestamp(0), |(_, f)| f.acquired_at);
            out.push(Encoded::new(
                &topics::ACOUSTIC_VOXELS,
                at,
                &scene3d::voxel_cloud(at, &voxels),
            ));
        }
        out.set_volumes(estimates(&self.volume, &self.cfg));
    }
}

/// The occupied bins of one point as viewer voxels.
fn point_voxels(
    volume: &ScanVolume,
    p: &PointVoxels,
    phase_index: u32,
    occupied: impl Fn(f64) -> bool,
    moving: impl Fn(f64) -> bool,
) -> Vec<VoxelPoint> {
    volume
        .depths_mm
        .iter()
        .zip(&p.profile.mean_rms)
        .zip(&p.profile.variance)
        .filter(|((_, m), _)| occupied(**m))
        .map(|((d, m), v)| VoxelPoint {
            gantry_x_mm: p.x_mm,
            gantry_y_mm: p.y_mm,
            depth_mm: *d,
            mean_rms: *m,
            variance: *v,
            moving: moving(*v),
            phase_index,
        })
        .collect()
}

/// The volumes of `volume` as the status carries them.
fn estimates(volume: &ScanVolume, cfg: &ProcessingConfig) -> Vec<v1::VolumeEstimate> {
    let regions = volume.region_volumes(cfg);
    volume
        .phases
        .iter()
        .zip(&regions)
        .flat_map(|(phase, per_region)| {
            let points = phase.points.iter().flatten().count();
            cfg.regions
                .iter()
                .zip(per_region)
                .map(move |(region, rv)| v1::VolumeEstimate {
                    phase: phase.name.clone(),
                    region: region.name.clone(),
                    mean_ml: rv.mean_ml,
                    variance_filtered_ml: rv.variance_filtered_ml,
                    points: u32::try_from(points).unwrap_or(u32::MAX),
                })
        })
        .collect()
}

/// The final volumes as the status carries them.
pub fn estimates_of(v: &ScanVolumes) -> Vec<v1::VolumeEstimate> {
    estimates(&v.volume, &v.cfg)
}

/// A processing mesh (mm, the left-handed vine frame of `vinescan_processing::voxels`)
/// in Foxglove's right-handed `vine` frame, metres.
fn mesh_m(m: &Mesh) -> scene3d::MeshM {
    let r = m.right_handed();
    scene3d::MeshM {
        vertices: r
            .vertices
            .iter()
            .map(|v| [v[0] / 1000.0, v[1] / 1000.0, v[2] / 1000.0])
            .collect(),
        triangles: r.triangles,
    }
}

/// A point the live processing could not process.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct LiveProblem {
    /// Phase name.
    pub phase: String,
    /// Index of the point in the phase.
    pub point_index: u32,
    /// Why.
    pub reason: String,
}

/// A scan's volumes at its end, from the live processing's outcomes.
#[derive(Debug, Clone)]
pub struct ScanVolumes {
    /// The parameters.
    pub cfg: ProcessingConfig,
    /// The volume over every processed point.
    pub volume: ScanVolume,
    /// Points processed.
    pub processed: usize,
    /// Points that could not be processed.
    pub problems: Vec<LiveProblem>,
    /// Median and longest processing time of a point, ms.
    pub point_ms: (f64, f64),
}

impl ScanVolumes {
    /// Assembles the outcomes of a scan of `plan`.
    pub fn from_outcomes(
        cfg: &ProcessingConfig,
        plan: &ScanPlan,
        outcomes: &[PointOutcome<LivePoint>],
    ) -> Self {
        let mut volume = empty_volume(cfg, plan);
        let mut problems = Vec::new();
        let mut processed = 0;
        for o in outcomes {
            let phase_name = plan
                .phases
                .get(o.phase_index as usize)
                .map_or_else(|| o.phase_index.to_string(), |p| p.name.clone());
            match &o.result {
                Ok(p) => {
                    if let Some(slot) = volume
                        .phases
                        .get_mut(o.phase_index as usize)
                        .and_then(|ph| ph.points.get_mut(p.grid_index))
                    {
                        *slot = Some(p.voxels.clone());
                        processed += 1;
                    }
                }
                Err(reason) => problems.push(LiveProblem {
                    phase: phase_name,
                    point_index: o.point_index,
                    reason: reason.clone(),
                }),
            }
        }
        let mut ms: Vec<f64> = outcomes
            .iter()
            .map(|o| o.took.as_secs_f64() * 1000.0)
            .collect();
        ms.sort_by(f64::total_cmp);
        let point_ms = (
            ms.get(ms.len() / 2).copied().unwrap_or(0.0),
            ms.last().copied().unwrap_or(0.0),
        );
        Self {
            cfg: cfg.clone(),
            volume,
            processed,
            problems,
            point_ms,
        }
    }

    /// `{"<phase>": {"<region>": {"mean": mL, "variance_filtered": mL, …}}}`, as
    /// `vinescan process --json` prints it.
    pub fn volumes_ml(&self) -> serde_json::Value {
        crate::volume_report::volumes_ml(&self.volume, &self.cfg)
    }

    /// The summary's `processing` object: mode, counts, problems, point times.
    pub fn summary(&self) -> serde_json::Value {
        serde_json::json!({
            "mode": self.cfg.mode.name(),
            "variance_method": self.cfg.variance_method.name(),
            "points_processed": self.processed,
            "problems": self.problems,
            "point_ms_median": self.point_ms.0,
            "point_ms_max": self.point_ms.1,
        })
    }

    /// The final volume as a scene: per phase the occupied voxels with the final
    /// threshold.
    pub fn scene(&self, at: Timestamp) -> Encoded {
        let rule = self.volume.occupancy(&self.cfg);
        let per_phase: Vec<Vec<VoxelPoint>> = self
            .volume
            .phases
            .iter()
            .enumerate()
            .map(|(i, ph)| {
                ph.points
                    .iter()
                    .flatten()
                    .flat_map(|p| {
                        point_voxels(
                            &self.volume,
                            p,
                            u32::try_from(i).unwrap_or(u32::MAX),
                            |m| rule.occupied(m),
                            |v| rule.moving(v),
                        )
                    })
                    .collect()
            })
            .collect();
        let v = &self.volume;
        let phases: Vec<PhaseScene<'_>> = v
            .phases
            .iter()
            .zip(&per_phase)
            .enumerate()
            .map(|(i, (ph, voxels))| PhaseScene {
                phase: &ph.name,
                voxels,
                voxel_size_mm: [v.step_x_mm, v.step_y_mm, v.bin_mm],
                meshes: vec![
                    (
                        "isosurface",
                        scene3d::MOVING_COLOR,
                        mesh_m(&phase_isosurface(v, i, &self.cfg, IsoField::Mean, None)),
                    ),
                    (
                        "isosurface_filtered",
                        scene3d::STILL_COLOR,
                        mesh_m(&phase_isosurface(v, i, &self.cfg, IsoField::Filtered, None)),
                    ),
                ],
            })
            .collect();
        Encoded::new(
            &topics::ACOUSTIC_VOLUME,
            at,
            &scene3d::volume_scene(at, &phases),
        )
    }
}
