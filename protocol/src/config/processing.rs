//! `[processing]`: how recordings become acoustic volumes (thesis ch. 5 §4, app. 1 §IV–V).
//!
//! Defaults are the thesis's values: near-field receive beamforming with transmit
//! compensation, RMS windows of 26 samples with 50 % overlap, 10 mm bins over
//! 500–1400 mm, occupancy at 10 % of the scan's maximum, the 40 kHz notch on. The thesis
//! gives no variance threshold: the default [`DEFAULT_VARIANCE_THRESHOLD`] is an
//! assumption (see its doc).

use super::bounds::{self, FloatRange};
use super::ConfigError;
use serde::{Deserialize, Serialize};

/// The receive/transmit processing mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ProcessingMode {
    /// Far field: the plain mean of the ring channels, correlated with the band-passed
    /// transmit waveform.
    Far,
    /// Near-field receive beamforming per depth.
    Near,
    /// Near-field receive beamforming plus transmit distortion compensation per depth
    /// (the thesis's full method).
    #[default]
    NearTx,
}

impl ProcessingMode {
    /// The mode's name as written in configs and flags.
    pub fn name(self) -> &'static str {
        match self {
            ProcessingMode::Far => "far",
            ProcessingMode::Near => "near",
            ProcessingMode::NearTx => "near-tx",
        }
    }

    /// Parses a name written by [`ProcessingMode::name`].
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "far" => Some(ProcessingMode::Far),
            "near" => Some(ProcessingMode::Near),
            "near-tx" => Some(ProcessingMode::NearTx),
            _ => None,
        }
    }
}

/// How the variance volume that masks moving voxels is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum VarianceMethod {
    /// The thesis: the per-sample variance σ²[n] of the beamformed recordings is
    /// processed like the mean (correlated, RMS-windowed). Correlating σ² smears a moving
    /// leaf's variance in depth.
    Thesis,
    /// The variance over recordings of the correlated signals inside each voxel's
    /// window, as a fraction of the voxel's echo power: no smearing in depth.
    #[default]
    Correlated,
}

impl VarianceMethod {
    /// The method's name as written in configs.
    pub fn name(self) -> &'static str {
        match self {
            VarianceMethod::Thesis => "thesis",
            VarianceMethod::Correlated => "correlated",
        }
    }
}

/// A named box in the rig frame, mm, over which a volume is counted. A voxel belongs to
/// the region when its centre `(x, y, depth)` lies inside (bounds inclusive); `x`, `y`
/// are the gantry position of the point, depth the range from the array.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    /// Name, used as the key of the region's volume in outputs (not empty).
    pub name: String,
    /// Lowest x, mm.
    pub x_min_mm: f64,
    /// Highest x, mm.
    pub x_max_mm: f64,
    /// Lowest y, mm.
    pub y_min_mm: f64,
    /// Highest y, mm.
    pub y_max_mm: f64,
    /// Nearest depth, mm.
    pub z_min_mm: f64,
    /// Farthest depth, mm.
    pub z_max_mm: f64,
}

impl Region {
    /// The region `all`: everything on the rig.
    pub fn all() -> Self {
        Self {
            name: "all".into(),
            x_min_mm: bounds::COORDINATE_MM.min,
            x_max_mm: bounds::COORDINATE_MM.max,
            y_min_mm: bounds::COORDINATE_MM.min,
            y_max_mm: bounds::COORDINATE_MM.max,
            z_min_mm: 0.0,
            z_max_mm: MAX_RANGE_MM,
        }
    }

    /// Whether the point lies inside (bounds inclusive).
    pub fn contains(&self, x_mm: f64, y_mm: f64, z_mm: f64) -> bool {
        (self.x_min_mm..=self.x_max_mm).contains(&x_mm)
            && (self.y_min_mm..=self.y_max_mm).contains(&y_mm)
            && (self.z_min_mm..=self.z_max_mm).contains(&z_mm)
    }
}

/// Farthest range a volume can reach, mm (the 4500-sample record at 225 kHz is ≈ 3.4 m
/// of range; 5 m leaves room for longer records).
pub const MAX_RANGE_MM: f64 = 5000.0;
/// Longest RMS window, samples.
pub const MAX_WINDOW_SAMPLES: usize = 4096;
/// Most depth bins.
pub const MAX_BINS: usize = 10_000;
/// Most regions.
pub const MAX_REGIONS: usize = 64;

/// The default variance threshold. For [`VarianceMethod::Correlated`] a voxel is
/// "moving" when the fraction of its echo power that varies between recordings,
/// `q = mean_n var_r c_r[n] / mean_n mean_r c_r[n]²` over the voxel's window of the
/// correlated signals `c_r`, exceeds it: 0.1 is a coefficient of variation of about
/// √(0.1/0.9) ≈ 0.33. An assumption (the thesis gives no value): a still target's echo
/// varies by noise only, a leaf moved by the fan by the order of the echo itself; weak
/// voxels near the occupancy threshold also reach it through noise alone. For
/// [`VarianceMethod::Thesis`] the same number is a fraction of the variance volume's
/// maximum over the scan.
pub const DEFAULT_VARIANCE_THRESHOLD: f64 = 0.1;

/// `[processing]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ProcessingConfig {
    /// `far`, `near` or `near-tx` (default).
    pub mode: ProcessingMode,
    /// RMS window, samples (2 to 4096; thesis 26).
    pub window_samples: usize,
    /// Overlap of consecutive windows, fraction in [0, 0.95] (thesis 0.5).
    pub overlap: f64,
    /// Nearest depth bin centre, mm (0 to 5000; thesis 500).
    pub range_min_mm: f64,
    /// Farthest depth bin centre, mm (above `range_min_mm`, to 5000; thesis 1400).
    pub range_max_mm: f64,
    /// Depth bin, mm (above 0, to 1000; thesis 10).
    pub bin_mm: f64,
    /// Occupancy threshold, a fraction of the scan's maximum mean RMS (above 0, to 1;
    /// thesis 0.1).
    pub occupancy_threshold: f64,
    /// Variance threshold (above 0, to 1e6): see [`DEFAULT_VARIANCE_THRESHOLD`].
    pub variance_threshold: f64,
    /// `thesis` or `correlated` (default).
    pub variance_method: VarianceMethod,
    /// Whether the 40 kHz notch is applied to the beamformed signal.
    pub notch: bool,
    /// Regions over which volumes are counted (1 to 64, unique names).
    pub regions: Vec<Region>,
    /// Whether scans are processed live, each point as soon as its recordings are in
    /// (default true): the volumes then grow in the status and on `/acoustic/voxels`,
    /// and the scan's summary has them.
    pub live: bool,
    /// Points the live processing may fall behind before the scan waits for it (1 to
    /// 1024, default 16).
    pub live_queue_points: usize,
    /// `[processing.quality]`: the per-recording quality gates.
    pub quality: QualityConfig,
}

/// `[processing.quality]`: gates every recording must pass, checked as it is taken
/// (measures in `vinescan_processing::quality`; the echo region is the processing's
/// `range_min_mm`–`range_max_mm`). The thresholds are assumptions, not the thesis's: it
/// names no gates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QualityConfig {
    /// Whether the gates run (default true).
    pub enabled: bool,
    /// Whether a recording that fails is discarded and taken once more (default false:
    /// it is recorded and flagged). A second failure is recorded and flagged.
    pub recapture: bool,
    /// Most clipped samples, a fraction of the record (0 to 1; default 0.001).
    pub max_clipped_fraction: f64,
    /// Lowest SNR of the echo region over the record's tail after correlation, dB (−100
    /// to 100). Unset by default: the SNR is measured and recorded on every recording
    /// but gates nothing, because a point that looks at nothing (the scene's edge) has
    /// a legitimately low one, and single simulated recordings measure 0–7 dB (their
    /// echoes stand out only averaged over the point's recordings).
    pub min_snr_db: Option<f64>,
    /// A channel whose RMS is below this fraction of the channels' median is dead
    /// (0 to 1; default 0.05).
    pub dead_channel_ratio: f64,
    /// Largest change of the direct-coupling level against the scan's first recording,
    /// dB (above 0, to 60; default 6).
    pub max_coupling_change_db: f64,
    /// End of the direct-coupling region, mm of range (above 0, to 5000; default 500,
    /// the thesis's blind zone).
    pub coupling_end_mm: f64,
    /// The record's tail taken as the noise floor, a fraction (above 0, to 0.5; default
    /// 0.2).
    pub noise_fraction: f64,
}

impl Default for QualityConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            recapture: false,
            max_clipped_fraction: 0.001,
            min_snr_db: None,
            dead_channel_ratio: 0.05,
            max_coupling_change_db: 6.0,
            coupling_end_mm: 500.0,
            noise_fraction: 0.2,
        }
    }
}

impl QualityConfig {
    fn validate(&self) -> Result<(), ConfigError> {
        let k = |n: &str| format!("processing.quality.{n}");
        bounds::float(
            &k("max_clipped_fraction"),
            self.max_clipped_fraction,
            FloatRange::closed(0.0, 1.0, ""),
        )?;
        bounds::optional_float(
            &k("min_snr_db"),
            self.min_snr_db,
            FloatRange::closed(-100.0, 100.0, "dB"),
        )?;
        bounds::float(
            &k("dead_channel_ratio"),
            self.dead_channel_ratio,
            FloatRange::closed(0.0, 1.0, ""),
        )?;
        bounds::float(
            &k("max_coupling_change_db"),
            self.max_coupling_change_db,
            FloatRange::above(0.0, 60.0, "dB"),
        )?;
        bounds::float(
            &k("coupling_end_mm"),
            self.coupling_end_mm,
            FloatRange::above(0.0, MAX_RANGE_MM, "mm"),
        )?;
        bounds::float(
            &k("noise_fraction"),
            self.noise_fraction,
            FloatRange::above(0.0, 0.5, ""),
        )?;
        Ok(())
    }
}

/// Most points the live processing may fall behind.
pub const MAX_LIVE_QUEUE_POINTS: usize = 1024;

impl Default for ProcessingConfig {
    fn default() -> Self {
        Self {
            mode: ProcessingMode::NearTx,
            window_samples: 26,
            overlap: 0.5,
            range_min_mm: 500.0,
            range_max_mm: 1400.0,
            bin_mm: 10.0,
            occupancy_threshold: 0.1,
            variance_threshold: DEFAULT_VARIANCE_THRESHOLD,
            variance_method: VarianceMethod::Correlated,
            notch: true,
            regions: vec![Region::all()],
            live: true,
            live_queue_points: 16,
            quality: QualityConfig::default(),
        }
    }
}

impl ProcessingConfig {
    /// Number of depth bins: centres `range_min + (i + 1)·bin` strictly inside the
    /// range, 89 for the thesis's values (510 … 1390 mm, as its 89 bins over
    /// 500–1400 mm; an interpretation).
    pub fn bin_count(&self) -> usize {
        let n = ((self.range_max_mm - self.range_min_mm) / self.bin_mm + 1e-9).floor();
        if n.is_finite() && n >= 2.0 {
            (n as usize).saturating_sub(1)
        } else {
            0
        }
    }

    /// Centre depth of bin `i`, mm (see [`ProcessingConfig::bin_count`]).
    pub fn bin_centre_mm(&self, i: usize) -> f64 {
        self.range_min_mm + (i as f64 + 1.0) * self.bin_mm
    }

    /// Checks every number and the regions, naming the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        bounds::int(
            "processing.window_samples",
            self.window_samples,
            2,
            MAX_WINDOW_SAMPLES,
        )?;
        bounds::float(
            "processing.overlap",
            self.overlap,
            FloatRange::closed(0.0, 0.95, ""),
        )?;
        bounds::float(
            "processing.range_min_mm",
            self.range_min_mm,
            FloatRange::closed(0.0, MAX_RANGE_MM, "mm"),
        )?;
        bounds::float(
            "processing.range_max_mm",
            self.range_max_mm,
            FloatRange::above(self.range_min_mm, MAX_RANGE_MM, "mm"),
        )?;
        bounds::float(
            "processing.bin_mm",
            self.bin_mm,
            FloatRange::above(0.0, 1000.0, "mm"),
        )?;
        if self.bin_count() > MAX_BINS || self.bin_count() == 0 {
            return Err(ConfigError::new(
                "processing.bin_mm",
                format!(
                    "gives {} depth bins over the range; must be 1 to {MAX_BINS}",
                    self.bin_count()
                ),
            ));
        }
        bounds::float(
            "processing.occupancy_threshold",
            self.occupancy_threshold,
            FloatRange::above(0.0, 1.0, ""),
        )?;
        bounds::float(
            "processing.variance_threshold",
            self.variance_threshold,
            FloatRange::above(0.0, 1e6, ""),
        )?;
        bounds::int(
            "processing.live_queue_points",
            self.live_queue_points,
            1,
            MAX_LIVE_QUEUE_POINTS,
        )?;
        self.quality.validate()?;
        bounds::int("processing.regions", self.regions.len(), 1, MAX_REGIONS)?;
        for (i, r) in self.regions.iter().enumerate() {
            let key = |k: &str| format!("processing.regions[{i}].{k}");
            if r.name.trim().is_empty() {
                return Err(ConfigError::new(key("name"), "must not be empty"));
            }
            if self.regions[..i].iter().any(|o| o.name == r.name) {
                return Err(ConfigError::new(
                    key("name"),
                    format!("`{}` is used by an earlier region", r.name),
                ));
            }
            for (k, lo, hi, range) in [
                ("x", r.x_min_mm, r.x_max_mm, bounds::COORDINATE_MM),
                ("y", r.y_min_mm, r.y_max_mm, bounds::COORDINATE_MM),
                (
                    "z",
                    r.z_min_mm,
                    r.z_max_mm,
                    FloatRange::closed(0.0, MAX_RANGE_MM, "mm"),
                ),
            ] {
                bounds::float(&key(&format!("{k}_min_mm")), lo, range)?;
                bounds::float(&key(&format!("{k}_max_mm")), hi, range)?;
                if hi < lo {
                    return Err(ConfigError::new(
                        key(&format!("{k}_max_mm")),
                        format!("must be at least {k}_min_mm ({lo})"),
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_thesis_values_and_valid() {
        let p = ProcessingConfig::default();
        p.validate().unwrap();
        assert_eq!(p.bin_count(), 89);
        assert_eq!(p.bin_centre_mm(0), 510.0);
        assert_eq!(p.bin_centre_mm(88), 1390.0);
        assert_eq!(p.mode, ProcessingMode::NearTx);
        assert_eq!(p.window_samples, 26);
        assert_eq!(p.regions[0].name, "all");
    }

    #[test]
    fn out_of_range_values_name_their_key() {
        type Edit = fn(&mut ProcessingConfig);
        let cases: Vec<(Edit, &str)> = vec![
            (|p| p.window_samples = 1, "processing.window_samples"),
            (|p| p.window_samples = 1 << 20, "processing.window_samples"),
            (|p| p.overlap = 1.0, "processing.overlap"),
            (|p| p.overlap = f64::NAN, "processing.overlap"),
            (|p| p.range_min_mm = -1.0, "processing.range_min_mm"),
            (|p| p.range_max_mm = 400.0, "processing.range_max_mm"),
            (|p| p.bin_mm = 0.0, "processing.bin_mm"),
            (|p| p.live_queue_points = 0, "processing.live_queue_points"),
            (
                |p| p.quality.min_snr_db = Some(f64::INFINITY),
                "processing.quality.min_snr_db",
            ),
            (
                |p| p.quality.noise_fraction = 0.9,
                "processing.quality.noise_fraction",
            ),
            (
                |p| p.quality.max_coupling_change_db = 0.0,
                "processing.quality.max_coupling_change_db",
            ),
            (|p| p.bin_mm = 0.01, "processing.bin_mm"),
            (|p| p.bin_mm = 900.0, "processing.bin_mm"),
            (
                |p| p.occupancy_threshold = 0.0,
                "processing.occupancy_threshold",
            ),
            (
                |p| p.occupancy_threshold = 2.0,
                "processing.occupancy_threshold",
            ),
            (
                |p| p.variance_threshold = -1.0,
                "processing.variance_threshold",
            ),
            (|p| p.regions.clear(), "processing.regions"),
            (
                |p| p.regions[0].name = " ".into(),
                "processing.regions[0].name",
            ),
            (
                |p| p.regions.push(Region::all()),
                "processing.regions[1].name",
            ),
            (
                |p| p.regions[0].x_max_mm = -20_000.0,
                "processing.regions[0].x_max_mm",
            ),
            (
                |p| {
                    p.regions[0].z_min_mm = 900.0;
                    p.regions[0].z_max_mm = 800.0
                },
                "processing.regions[0].z_max_mm",
            ),
        ];
        for (edit, key) in cases {
            let mut p = ProcessingConfig::default();
            edit(&mut p);
            assert_eq!(p.validate().unwrap_err().key, key);
        }
    }

    #[test]
    fn parses_with_defaults_and_rejects_unknown_keys() {
        let p: ProcessingConfig = serde_json::from_str(
            r#"{"mode": "far", "variance_method": "thesis", "regions": [{"name": "bunch",
            "x_min_mm": 0, "x_max_mm": 500, "y_min_mm": 0, "y_max_mm": 400,
            "z_min_mm": 1000, "z_max_mm": 1200}]}"#,
        )
        .unwrap();
        assert_eq!(p.mode, ProcessingMode::Far);
        assert_eq!(p.variance_method, VarianceMethod::Thesis);
        assert_eq!(p.window_samples, 26);
        assert_eq!(p.regions[0].name, "bunch");
        assert!(serde_json::from_str::<ProcessingConfig>(r#"{"windows": 3}"#).is_err());
        for m in [
            ProcessingMode::Far,
            ProcessingMode::Near,
            ProcessingMode::NearTx,
        ] {
            assert_eq!(ProcessingMode::parse(m.name()), Some(m));
        }
    }
}
