//! The raster scan plan: grid points in visiting order, per phase, validated against the
//! gantry's work envelope before anything moves.

use crate::capture::{Envelope, Position};
use crate::config::{ConfigError, ScanConfig};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Order in which the grid is visited.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Order {
    /// Row by row, reversing direction on every other row (shortest travel).
    #[default]
    Serpentine,
    /// Row by row, always in +x.
    Raster,
}

/// One named phase: a whole raster under one condition.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Phase {
    /// Name recorded with every capture.
    pub name: String,
    /// Whether the fan runs.
    pub fan: bool,
}

/// One grid point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScanPoint {
    /// Index in visiting order within the phase, from 0.
    pub index: u32,
    /// Grid column, from 0 at `origin_x_mm`.
    pub grid_x: u32,
    /// Grid row, from 0 at `origin_y_mm`.
    pub grid_y: u32,
    /// Gantry target, mm.
    pub position: Position,
}

/// A validated scan plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScanPlan {
    /// Position of grid point (0, 0), mm.
    pub origin: Position,
    /// Columns.
    pub nx: u32,
    /// Rows.
    pub ny: u32,
    /// Column step, mm.
    pub step_x_mm: f64,
    /// Row step, mm.
    pub step_y_mm: f64,
    /// Visiting order.
    pub order: Order,
    /// Settle time after each move.
    pub settle: Duration,
    /// Acoustic recordings per point.
    pub recordings_per_point: u32,
    /// Depth frames per point.
    pub depth_frames_per_point: u32,
    /// Phases in order.
    pub phases: Vec<Phase>,
}

/// Most points a plan may have per phase (a guard against typos such as a 0.02 mm step).
pub const MAX_POINTS_PER_PHASE: u64 = 1_000_000;

fn grid_count(
    key_extent: &str,
    extent: f64,
    key_step: &str,
    step: f64,
) -> Result<u32, ConfigError> {
    if !(step.is_finite() && step > 0.0) {
        return Err(ConfigError::new(
            key_step,
            format!("must be a positive step in mm (got {step})"),
        ));
    }
    if !(extent.is_finite() && extent >= 0.0) {
        return Err(ConfigError::new(
            key_extent,
            format!("must be zero or positive (got {extent})"),
        ));
    }
    let intervals = extent / step;
    let rounded = intervals.round();
    if (intervals - rounded).abs() > 1e-6 {
        return Err(ConfigError::new(
            key_extent,
            format!("{extent} mm is not a whole number of {key_step} = {step} mm steps"),
        ));
    }
    let n = rounded as u64 + 1;
    if n > MAX_POINTS_PER_PHASE {
        return Err(ConfigError::new(
            key_step,
            format!("gives {n} points along one axis"),
        ));
    }
    Ok(n as u32)
}

impl ScanPlan {
    /// Builds and validates the plan from a `[scan]` table: positive steps, whole numbers
    /// of steps, at least one recording and one phase, unique phase names, and every
    /// point inside `envelope`.
    pub fn from_config(scan: &ScanConfig, envelope: &Envelope) -> Result<Self, ConfigError> {
        let nx = grid_count(
            "scan.width_mm",
            scan.width_mm,
            "scan.step_x_mm",
            scan.step_x_mm,
        )?;
        let ny = grid_count(
            "scan.height_mm",
            scan.height_mm,
            "scan.step_y_mm",
            scan.step_y_mm,
        )?;
        if u64::from(nx) * u64::from(ny) > MAX_POINTS_PER_PHASE {
            return Err(ConfigError::new(
                "scan",
                format!("{nx} × {ny} points exceed {MAX_POINTS_PER_PHASE} per phase"),
            ));
        }
        if !(scan.settle_s.is_finite() && scan.settle_s >= 0.0) {
            return Err(ConfigError::new(
                "scan.settle_s",
                format!("must be zero or positive seconds (got {})", scan.settle_s),
            ));
        }
        if scan.recordings_per_point == 0 {
            return Err(ConfigError::new(
                "scan.recordings_per_point",
                "must be at least 1 (got 0)",
            ));
        }
        if scan.phases.is_empty() {
            return Err(ConfigError::new("scan.phases", "needs at least one phase"));
        }
        for (i, p) in scan.phases.iter().enumerate() {
            if p.name.trim().is_empty() {
                return Err(ConfigError::new(
                    format!("scan.phases[{i}].name"),
                    "must not be empty",
                ));
            }
            if scan.phases[..i].iter().any(|q| q.name == p.name) {
                return Err(ConfigError::new(
                    format!("scan.phases[{i}].name"),
                    format!("`{}` is used by an earlier phase", p.name),
                ));
            }
        }
        for (key, v) in [
            ("scan.origin_x_mm", scan.origin_x_mm),
            ("scan.origin_y_mm", scan.origin_y_mm),
        ] {
            if !v.is_finite() {
                return Err(ConfigError::new(
                    key,
                    format!("must be a finite number (got {v})"),
                ));
            }
        }
        let origin = Position::new(scan.origin_x_mm, scan.origin_y_mm);
        let far = Position::new(
            scan.origin_x_mm + scan.width_mm,
            scan.origin_y_mm + scan.height_mm,
        );
        for (corner, p) in [("first", origin), ("last", far)] {
            if !envelope.contains(&p) {
                return Err(ConfigError::new(
                    "scan",
                    format!(
                        "grid {corner} corner {p} lies outside the gantry envelope \
                         x {}..{} mm, y {}..{} mm (devices.gantry.envelope)",
                        envelope.x_min_mm, envelope.x_max_mm, envelope.y_min_mm, envelope.y_max_mm
                    ),
                ));
            }
        }
        Ok(Self {
            origin,
            nx,
            ny,
            step_x_mm: scan.step_x_mm,
            step_y_mm: scan.step_y_mm,
            order: scan.order,
            settle: Duration::from_secs_f64(scan.settle_s),
            recordings_per_point: scan.recordings_per_point,
            depth_frames_per_point: scan.depth_frames_per_point,
            phases: scan
                .phases
                .iter()
                .map(|p| Phase {
                    name: p.name.clone(),
                    fan: p.fan,
                })
                .collect(),
        })
    }

    /// Points per phase.
    pub fn points_per_phase(&self) -> u32 {
        self.nx * self.ny
    }

    /// Points over all phases.
    pub fn total_points(&self) -> u64 {
        u64::from(self.points_per_phase()) * self.phases.len() as u64
    }

    /// Acoustic recordings over all phases.
    pub fn total_recordings(&self) -> u64 {
        self.total_points() * u64::from(self.recordings_per_point)
    }

    /// Depth frames over all phases.
    pub fn total_depth_frames(&self) -> u64 {
        self.total_points() * u64::from(self.depth_frames_per_point)
    }

    /// The grid point with visiting index `index` (within a phase).
    pub fn point(&self, index: u32) -> Option<ScanPoint> {
        if index >= self.points_per_phase() {
            return None;
        }
        let grid_y = index / self.nx;
        let along = index % self.nx;
        let grid_x = match self.order {
            Order::Serpentine if grid_y % 2 == 1 => self.nx - 1 - along,
            _ => along,
        };
        Some(ScanPoint {
            index,
            grid_x,
            grid_y,
            position: Position::new(
                self.origin.x_mm + f64::from(grid_x) * self.step_x_mm,
                self.origin.y_mm + f64::from(grid_y) * self.step_y_mm,
            ),
        })
    }

    /// Every point of a phase, in visiting order.
    pub fn points(&self) -> impl Iterator<Item = ScanPoint> + '_ {
        (0..self.points_per_phase()).filter_map(|i| self.point(i))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(scan: &ScanConfig) -> Result<ScanPlan, ConfigError> {
        ScanPlan::from_config(scan, &Envelope::default())
    }

    #[test]
    fn default_plan_is_the_thesis_grid() {
        let p = plan(&ScanConfig::default()).unwrap();
        assert_eq!((p.nx, p.ny), (24, 9));
        assert_eq!(p.points_per_phase(), 216);
        assert_eq!(p.total_recordings(), 216 * 20);
        assert_eq!(p.settle, Duration::from_secs(3));
    }

    #[test]
    fn serpentine_reverses_every_other_row_and_steps_one_cell() {
        let p = plan(&ScanConfig::default()).unwrap();
        let pts: Vec<_> = p.points().collect();
        assert_eq!(pts.len(), 216);
        assert_eq!((pts[23].grid_x, pts[23].grid_y), (23, 0));
        assert_eq!((pts[24].grid_x, pts[24].grid_y), (23, 1));
        assert_eq!((pts[47].grid_x, pts[47].grid_y), (0, 1));
        for w in pts.windows(2) {
            let d = w[0].position.distance_to(&w[1].position);
            assert!(
                (d - 20.0).abs() < 1e-9 || (d - 50.0).abs() < 1e-9,
                "jump {d}"
            );
        }
        let mut cells: Vec<_> = pts.iter().map(|q| (q.grid_x, q.grid_y)).collect();
        cells.sort();
        cells.dedup();
        assert_eq!(cells.len(), 216, "every cell exactly once");
    }

    #[test]
    fn raster_always_runs_in_plus_x() {
        let s = ScanConfig {
            order: Order::Raster,
            ..ScanConfig::default()
        };
        let p = plan(&s).unwrap();
        assert_eq!(p.point(24).unwrap().grid_x, 0);
        assert_eq!(p.point(216), None);
    }

    #[test]
    fn impossible_plans_name_the_key() {
        let cases: Vec<(ScanConfig, &str)> = vec![
            (
                ScanConfig {
                    step_x_mm: 0.0,
                    ..Default::default()
                },
                "scan.step_x_mm",
            ),
            (
                ScanConfig {
                    step_y_mm: -5.0,
                    ..Default::default()
                },
                "scan.step_y_mm",
            ),
            (
                ScanConfig {
                    recordings_per_point: 0,
                    ..Default::default()
                },
                "scan.recordings_per_point",
            ),
            (
                ScanConfig {
                    width_mm: 465.0,
                    ..Default::default()
                },
                "scan.width_mm",
            ),
            (
                ScanConfig {
                    origin_x_mm: 1000.0,
                    ..Default::default()
                },
                "scan",
            ),
            (
                ScanConfig {
                    origin_y_mm: -1.0,
                    ..Default::default()
                },
                "scan",
            ),
            (
                ScanConfig {
                    settle_s: f64::NAN,
                    ..Default::default()
                },
                "scan.settle_s",
            ),
            (
                ScanConfig {
                    phases: vec![],
                    ..Default::default()
                },
                "scan.phases",
            ),
        ];
        for (s, key) in cases {
            let e = plan(&s).unwrap_err();
            assert_eq!(e.key, key, "{e}");
        }
    }

    #[test]
    fn outside_envelope_message_names_the_corner() {
        let e = plan(&ScanConfig {
            origin_x_mm: 1000.0,
            ..Default::default()
        })
        .unwrap_err();
        assert!(e.reason.contains("last corner"), "{e}");
        assert!(e.reason.contains("envelope"), "{e}");
    }
}
