//! The raster scan plan: grid points in visiting order, per phase, validated against the
//! gantry's work envelope before anything moves.

use crate::capture::{Envelope, Position};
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

/// One named phase: a whole raster under one condition (`[[scan.phases]]`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Phase {
    /// Name recorded with every capture (`static`, `agitated`, ...): 1 to 64 ASCII
    /// letters, digits, `-`, `_` or `.`.
    pub name: String,
    /// Whether the fan runs during this phase.
    #[serde(default)]
    pub fan: bool,
}

/// Longest phase name, characters.
pub const MAX_PHASE_NAME_LEN: usize = 64;

impl Phase {
    /// Checks a phase name: 1 to [`MAX_PHASE_NAME_LEN`] ASCII letters, digits, `-`, `_`
    /// or `.`.
    pub fn check_name(name: &str) -> Result<(), String> {
        if name.is_empty() {
            return Err("must not be empty".into());
        }
        if name.len() > MAX_PHASE_NAME_LEN {
            return Err(format!(
                "is {} bytes long; at most {MAX_PHASE_NAME_LEN}",
                name.len()
            ));
        }
        if let Some(c) = name
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')))
        {
            return Err(format!(
                "`{}` contains {c:?}; use letters, digits, `-`, `_` or `.`",
                name.escape_debug()
            ));
        }
        Ok(())
    }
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

impl ScanPlan {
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

    /// The first point, in visiting order, that lies outside `envelope`.
    pub fn first_outside(&self, envelope: &Envelope) -> Option<ScanPoint> {
        self.points().find(|p| !envelope.contains(&p.position))
    }

    /// Every point of a phase, in visiting order.
    pub fn points(&self) -> impl Iterator<Item = ScanPoint> + '_ {
        (0..self.points_per_phase()).filter_map(|i| self.point(i))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The thesis grid: 24 × 9 points, 20 × 50 mm steps.
    fn thesis(order: Order) -> ScanPlan {
        ScanPlan {
            origin: Position::new(470.0, 500.0),
            nx: 24,
            ny: 9,
            step_x_mm: 20.0,
            step_y_mm: 50.0,
            order,
            settle: Duration::from_secs(3),
            recordings_per_point: 20,
            depth_frames_per_point: 1,
            phases: vec![Phase {
                name: "static".into(),
                fan: false,
            }],
        }
    }

    #[test]
    fn serpentine_reverses_every_other_row_and_steps_one_cell() {
        let p = thesis(Order::Serpentine);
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
        let p = thesis(Order::Raster);
        assert_eq!(p.point(24).unwrap().grid_x, 0);
        assert_eq!(p.point(216), None);
    }

    #[test]
    fn first_outside_checks_the_computed_points() {
        let p = thesis(Order::Serpentine);
        // Last column at 470 + 23·20 = 930 mm.
        let mut e = Envelope {
            x_max_mm: 930.0,
            ..Envelope::default()
        };
        assert_eq!(p.first_outside(&e), None);
        e.x_max_mm = 929.999;
        let out = p.first_outside(&e).unwrap();
        assert_eq!((out.grid_x, out.grid_y), (23, 0));
    }

    #[test]
    fn phase_names_are_short_plain_words() {
        assert!(Phase::check_name("agitated-2.b_x").is_ok());
        assert!(Phase::check_name("").is_err());
        assert!(Phase::check_name(&"a".repeat(65)).is_err());
        assert!(Phase::check_name("a b").is_err());
        assert!(Phase::check_name("fan\n").is_err());
    }
}
