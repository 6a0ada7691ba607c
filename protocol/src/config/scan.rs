//! `[scan]`: the rectangular raster, its overrides from flags and `control/start`, and the
//! plan built from them.

use super::bounds::{self, FloatRange, COORDINATE_MM};
use super::ConfigError;
use crate::capture::{Envelope, Position};
use crate::plan::{Order, Phase, ScanPlan};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Raster extents, mm.
pub const EXTENT_MM: FloatRange = FloatRange::closed(0.0, 20_000.0, "mm");
/// Raster steps, mm: from the thesis gantry's 0.025 mm resolution up.
pub const STEP_MM: FloatRange = FloatRange::closed(0.025, 20_000.0, "mm");
/// Settle pause after each move, s.
pub const SETTLE_S: FloatRange = FloatRange::closed(0.0, 600.0, "s");
/// Most acoustic recordings per point.
pub const MAX_RECORDINGS_PER_POINT: u32 = 1000;
/// Most depth frames per point.
pub const MAX_DEPTH_FRAMES_PER_POINT: u32 = 100;
/// Most points per phase (the thesis raster has 216).
pub const MAX_POINTS_PER_PHASE: u64 = 20_000;
/// Most phases per scan.
pub const MAX_PHASES: usize = 16;

/// `[scan]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScanConfig {
    /// Gantry x of the first grid column, mm (±10000).
    #[serde(default = "default_origin_x")]
    pub origin_x_mm: f64,
    /// Gantry y of the first grid row, mm (±10000).
    #[serde(default = "default_origin_y")]
    pub origin_y_mm: f64,
    /// Raster width along x, mm (0 to 20000, a whole number of `step_x_mm`).
    #[serde(default = "default_scan_width")]
    pub width_mm: f64,
    /// Raster height along y, mm (0 to 20000, a whole number of `step_y_mm`).
    #[serde(default = "default_scan_height")]
    pub height_mm: f64,
    /// Step between columns, mm (0.025 to 20000).
    #[serde(default = "default_step_x")]
    pub step_x_mm: f64,
    /// Step between rows, mm (0.025 to 20000).
    #[serde(default = "default_step_y")]
    pub step_y_mm: f64,
    /// Visiting order.
    #[serde(default)]
    pub order: Order,
    /// Pause after each move for the vine to stop swinging, s (0 to 600).
    #[serde(default = "default_settle")]
    pub settle_s: f64,
    /// Acoustic recordings per point (1 to 1000).
    #[serde(default = "default_recordings")]
    pub recordings_per_point: u32,
    /// Depth frames per point (0 to 100).
    #[serde(default = "default_depth_frames")]
    pub depth_frames_per_point: u32,
    /// Phases, each a whole raster, in order (1 to 16, unique names).
    #[serde(default = "default_phases")]
    pub phases: Vec<Phase>,
}

fn default_origin_x() -> f64 {
    470.0
}
fn default_origin_y() -> f64 {
    500.0
}
fn default_scan_width() -> f64 {
    460.0
}
fn default_scan_height() -> f64 {
    400.0
}
fn default_step_x() -> f64 {
    20.0
}
fn default_step_y() -> f64 {
    50.0
}
fn default_settle() -> f64 {
    3.0
}
fn default_recordings() -> u32 {
    20
}
fn default_depth_frames() -> u32 {
    1
}
fn default_phases() -> Vec<Phase> {
    vec![Phase {
        name: "static".into(),
        fan: false,
    }]
}

impl Default for ScanConfig {
    fn default() -> Self {
        Self {
            origin_x_mm: default_origin_x(),
            origin_y_mm: default_origin_y(),
            width_mm: default_scan_width(),
            height_mm: default_scan_height(),
            step_x_mm: default_step_x(),
            step_y_mm: default_step_y(),
            order: Order::default(),
            settle_s: default_settle(),
            recordings_per_point: default_recordings(),
            depth_frames_per_point: default_depth_frames(),
            phases: default_phases(),
        }
    }
}

/// Grid points along one axis: `extent / step + 1`, which must be whole.
fn grid_count(
    key_extent: &str,
    extent: f64,
    key_step: &str,
    step: f64,
) -> Result<u32, ConfigError> {
    bounds::float(key_step, step, STEP_MM)?;
    bounds::float(key_extent, extent, EXTENT_MM)?;
    let intervals = extent / step;
    let rounded = intervals.round();
    if (intervals - rounded).abs() > 1e-6 {
        return Err(ConfigError::new(
            key_extent,
            format!("{extent} mm is not a whole number of {key_step} = {step} mm steps"),
        ));
    }
    // extent ≤ 20000 and step ≥ 0.025 bound this by 800 001.
    let n = rounded as u64 + 1;
    if n > MAX_POINTS_PER_PHASE {
        return Err(ConfigError::new(
            key_step,
            format!(
                "gives {n} points along one axis; at most {MAX_POINTS_PER_PHASE} points per phase"
            ),
        ));
    }
    Ok(n as u32)
}

impl ScanConfig {
    /// Builds and validates the plan: every number in its range, whole numbers of
    /// steps, at most [`MAX_POINTS_PER_PHASE`] points, unique well-formed phase names,
    /// and every computed point inside `soft_limits`.
    pub fn plan(&self, soft_limits: &Envelope) -> Result<ScanPlan, ConfigError> {
        let nx = grid_count(
            "scan.width_mm",
            self.width_mm,
            "scan.step_x_mm",
            self.step_x_mm,
        )?;
        let ny = grid_count(
            "scan.height_mm",
            self.height_mm,
            "scan.step_y_mm",
            self.step_y_mm,
        )?;
        let points = u64::from(nx) * u64::from(ny);
        if points > MAX_POINTS_PER_PHASE {
            return Err(ConfigError::new(
                "scan",
                format!("{nx} × {ny} = {points} points; at most {MAX_POINTS_PER_PHASE} per phase"),
            ));
        }
        bounds::float("scan.settle_s", self.settle_s, SETTLE_S)?;
        bounds::int(
            "scan.recordings_per_point",
            self.recordings_per_point,
            1,
            MAX_RECORDINGS_PER_POINT,
        )?;
        bounds::int(
            "scan.depth_frames_per_point",
            self.depth_frames_per_point,
            0,
            MAX_DEPTH_FRAMES_PER_POINT,
        )?;
        bounds::int("scan.phases", self.phases.len(), 1, MAX_PHASES)?;
        for (i, p) in self.phases.iter().enumerate() {
            Phase::check_name(&p.name)
                .map_err(|r| ConfigError::new(format!("scan.phases[{i}].name"), r))?;
            if self.phases[..i].iter().any(|q| q.name == p.name) {
                return Err(ConfigError::new(
                    format!("scan.phases[{i}].name"),
                    format!("`{}` is used by an earlier phase", p.name),
                ));
            }
        }
        bounds::float("scan.origin_x_mm", self.origin_x_mm, COORDINATE_MM)?;
        bounds::float("scan.origin_y_mm", self.origin_y_mm, COORDINATE_MM)?;
        let plan = ScanPlan {
            origin: Position::new(self.origin_x_mm, self.origin_y_mm),
            nx,
            ny,
            step_x_mm: self.step_x_mm,
            step_y_mm: self.step_y_mm,
            order: self.order,
            settle: Duration::from_secs_f64(self.settle_s),
            recordings_per_point: self.recordings_per_point,
            depth_frames_per_point: self.depth_frames_per_point,
            phases: self.phases.clone(),
        };
        if let Some(p) = plan.first_outside(soft_limits) {
            return Err(ConfigError::new(
                "scan",
                format!(
                    "grid point {} (column {}, row {}) at {} lies outside the gantry envelope \
                     x {}..{} mm, y {}..{} mm (devices.gantry.envelope)",
                    p.index + 1,
                    p.grid_x,
                    p.grid_y,
                    p.position,
                    soft_limits.x_min_mm,
                    soft_limits.x_max_mm,
                    soft_limits.y_min_mm,
                    soft_limits.y_max_mm
                ),
            ));
        }
        Ok(plan)
    }
}

/// Largest `control/start` request body, bytes.
pub const MAX_REQUEST_BYTES: usize = 64 * 1024;

/// Overrides of the `[scan]` table, from CLI flags or a `control/start` request. The
/// result is checked like the `[scan]` table itself.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanOverrides {
    /// Overrides `scan.origin_x_mm`.
    pub origin_x_mm: Option<f64>,
    /// Overrides `scan.origin_y_mm`.
    pub origin_y_mm: Option<f64>,
    /// Overrides `scan.width_mm`.
    pub width_mm: Option<f64>,
    /// Overrides `scan.height_mm`.
    pub height_mm: Option<f64>,
    /// Overrides `scan.step_x_mm`.
    pub step_x_mm: Option<f64>,
    /// Overrides `scan.step_y_mm`.
    pub step_y_mm: Option<f64>,
    /// Overrides `scan.order`.
    pub order: Option<Order>,
    /// Overrides `scan.settle_s`.
    pub settle_s: Option<f64>,
    /// Overrides `scan.recordings_per_point`.
    pub recordings_per_point: Option<u32>,
    /// Overrides `scan.depth_frames_per_point`.
    pub depth_frames_per_point: Option<u32>,
    /// Overrides `scan.phases`: names of phases; a phase named `agitated` or ending in
    /// `+fan` runs the fan, unless the config already defines a phase of that name.
    pub phases: Option<Vec<String>>,
}

impl PlanOverrides {
    /// Whether nothing is overridden.
    pub fn is_empty(&self) -> bool {
        *self == PlanOverrides::default()
    }

    /// `scan` with these overrides applied (unchecked: build the plan to check it).
    pub fn apply(&self, scan: &ScanConfig) -> ScanConfig {
        let mut s = scan.clone();
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = self.$f.clone() { s.$f = v; } )* };
        }
        set!(
            origin_x_mm,
            origin_y_mm,
            width_mm,
            height_mm,
            step_x_mm,
            step_y_mm,
            order,
            settle_s,
            recordings_per_point,
            depth_frames_per_point
        );
        if let Some(names) = &self.phases {
            s.phases = names
                .iter()
                .map(|n| {
                    scan.phases
                        .iter()
                        .find(|p| &p.name == n)
                        .cloned()
                        .unwrap_or_else(|| {
                            let (name, fan) = match n.strip_suffix("+fan") {
                                Some(base) => (base.to_owned(), true),
                                None => (n.clone(), n == "agitated"),
                            };
                            Phase { name, fan }
                        })
                })
                .collect();
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(scan: &ScanConfig) -> Result<ScanPlan, ConfigError> {
        scan.plan(&Envelope::default())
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
    fn impossible_plans_name_the_key() {
        let d = ScanConfig::default;
        let cases: Vec<(ScanConfig, &str)> = vec![
            (
                ScanConfig {
                    step_x_mm: 0.0,
                    ..d()
                },
                "scan.step_x_mm",
            ),
            (
                ScanConfig {
                    step_y_mm: -5.0,
                    ..d()
                },
                "scan.step_y_mm",
            ),
            (
                ScanConfig {
                    step_x_mm: 0.02,
                    width_mm: 460.0,
                    ..d()
                },
                "scan.step_x_mm",
            ),
            (
                ScanConfig {
                    recordings_per_point: 0,
                    ..d()
                },
                "scan.recordings_per_point",
            ),
            (
                ScanConfig {
                    recordings_per_point: 1_000_000_000,
                    ..d()
                },
                "scan.recordings_per_point",
            ),
            (
                ScanConfig {
                    depth_frames_per_point: u32::MAX,
                    ..d()
                },
                "scan.depth_frames_per_point",
            ),
            (
                ScanConfig {
                    width_mm: 465.0,
                    ..d()
                },
                "scan.width_mm",
            ),
            (
                ScanConfig {
                    origin_x_mm: 1000.0,
                    ..d()
                },
                "scan",
            ),
            (
                ScanConfig {
                    origin_y_mm: -1.0,
                    ..d()
                },
                "scan",
            ),
            (
                ScanConfig {
                    origin_y_mm: f64::INFINITY,
                    ..d()
                },
                "scan.origin_y_mm",
            ),
            (
                ScanConfig {
                    settle_s: f64::NAN,
                    ..d()
                },
                "scan.settle_s",
            ),
            (
                ScanConfig {
                    settle_s: 1e300,
                    ..d()
                },
                "scan.settle_s",
            ),
            (
                ScanConfig {
                    settle_s: 1e19,
                    ..d()
                },
                "scan.settle_s",
            ),
            (
                ScanConfig {
                    phases: vec![],
                    ..d()
                },
                "scan.phases",
            ),
            (
                ScanConfig {
                    phases: vec![Phase {
                        name: "x".repeat(10 << 20),
                        fan: false,
                    }],
                    ..d()
                },
                "scan.phases[0].name",
            ),
        ];
        for (s, key) in cases {
            let e = plan(&s).unwrap_err();
            assert_eq!(e.key, key, "{e}");
        }
    }

    #[test]
    fn a_point_a_micrometre_outside_the_envelope_is_refused() {
        // Last column at 470 + 23·20 = 930 mm.
        let mut e = Envelope {
            x_max_mm: 929.999,
            ..Envelope::default()
        };
        let err = ScanConfig::default().plan(&e).unwrap_err();
        assert_eq!(err.key, "scan");
        assert!(err.reason.contains("column 23, row 0"), "{err}");
        assert!(err.reason.contains("envelope"), "{err}");
        e.x_max_mm = 930.0;
        assert!(ScanConfig::default().plan(&e).is_ok());
    }

    #[test]
    fn overrides_replace_only_what_they_name() {
        let o = PlanOverrides {
            step_x_mm: Some(40.0),
            phases: Some(vec![
                "static".into(),
                "agitated".into(),
                "breeze+fan".into(),
            ]),
            ..Default::default()
        };
        let s = o.apply(&ScanConfig::default());
        assert_eq!(s.step_x_mm, 40.0);
        assert_eq!(s.step_y_mm, 50.0);
        let names: Vec<_> = s.phases.iter().map(|p| (p.name.as_str(), p.fan)).collect();
        assert_eq!(
            names,
            [("static", false), ("agitated", true), ("breeze", true)]
        );
    }

    #[test]
    fn unknown_keys_are_rejected_by_serde() {
        let err = serde_json::from_str::<ScanConfig>(r#"{"step_z_mm": 3}"#).unwrap_err();
        assert!(err.to_string().contains("step_z_mm"), "{err}");
        let err = serde_json::from_str::<PlanOverrides>(r#"{"settle": 3}"#).unwrap_err();
        assert!(err.to_string().contains("settle"), "{err}");
    }
}
