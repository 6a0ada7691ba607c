//! `[berries]`: berries found in the depth frames while a scan runs (thesis ch. 4; the
//! detector is `vinescan_processing::berries`, the same one `vinescan berries` runs on
//! a file).

use super::bounds::{self, FloatRange};
use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Most depth frames the live detector may fall behind.
pub const MAX_QUEUE_FRAMES: usize = 64;
/// Coarsest subsampling of the live depth cloud, pixels.
pub const MAX_CLOUD_STRIDE: u32 = 64;

/// The detector chain the detector keys start from (`chain`; `vinescan berries
/// --chain`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DetectorChain {
    /// The thesis's chain: every option that is not in the thesis off.
    #[default]
    Thesis,
    /// The chain docs/VALIDATION.md measured best on simulated ToF bunches at lab
    /// distance (`BerrySettings::recommended` in vinescan-processing).
    Recommended,
}

impl DetectorChain {
    /// Its name in the config and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            DetectorChain::Thesis => "thesis",
            DetectorChain::Recommended => "recommended",
        }
    }
}

impl std::str::FromStr for DetectorChain {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "thesis" => Ok(DetectorChain::Thesis),
            "recommended" => Ok(DetectorChain::Recommended),
            _ => Err(format!(
                "`{s}` is not a detector chain: thesis or recommended"
            )),
        }
    }
}

/// `[berries]`. The detector keys left unset take the value of `chain`'s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BerriesConfig {
    /// Whether each depth frame of a scan is searched for berries as it is taken
    /// (default true): spheres on `/berries`, the frame as a cloud on `/depth/points`.
    pub live: bool,
    /// Frames the detector may fall behind; a frame that finds the queue full is not
    /// searched, and counted (1 to 64, default 4). Acquisition never waits for it.
    pub queue_frames: usize,
    /// The detector chain the keys below start from (default `thesis`; `recommended`:
    /// smooth_px 1, smooth_max_diff_mm 2, max_step_mm 1, edge_radius_fraction 0.2,
    /// drop_off_mm 5, outline_drop_mm 5, overlap_allowed 0). A key set overrides it.
    pub chain: DetectorChain,
    /// Least confidence kept, 0–255 (default 128: the thesis's 50 %).
    pub min_confidence: u8,
    /// Farthest depth kept, mm (above 0, to 20000); unset keeps every depth.
    pub max_range_mm: Option<f64>,
    /// Least persistence of a peak, mm (above 0, to 100; unset: 3 in both chains, an
    /// assumption).
    pub min_persistence_mm: Option<f64>,
    /// Least distance of a peak from the kept region's edge, px (0 to 100; unset: 7 in
    /// both chains, the thesis's).
    pub edge_px: Option<f64>,
    /// The edge filter asks a peak for at most this fraction of its berry's image
    /// radius: it needs `min(edge_px, fraction × radius in px)` (above 0, to 1; not in
    /// the thesis); unset: the chain's (the thesis asks `edge_px` of every peak). Keeps
    /// the small berries at a bunch's outline (docs/VALIDATION.md).
    pub edge_radius_fraction: Option<f64>,
    /// The edge filter also measures from where a peak's own surface drops by more than
    /// this to a deeper one, mm (above 0, to 100; not in the thesis): a leaf in front
    /// of the bunch peaks on its own outline. Unset: the chain's (the thesis's counts
    /// only the kept region's edge).
    pub drop_off_mm: Option<f64>,
    /// Sphere growing stops each berry at the radius of its seen outline, where its
    /// surface drops by more than this to a deeper one or leaves the kept region, mm
    /// (above 0, to 100; not in the thesis). Sizes small berries that have no found
    /// neighbour close by; it never changes which berries are found. Unset: the chain's
    /// (the thesis's grows spheres without it).
    pub outline_drop_mm: Option<f64>,
    /// Overlap of neighbouring spheres allowed before they shrink, as a fraction of the
    /// radius (0 to 1; unset: the chain's, 0.5 in the thesis's, for its squashed
    /// Chardonnay berries; round berries that only touch want 0: docs/VALIDATION.md).
    pub overlap_allowed: Option<f64>,
    /// Radius of the masked mean applied to the depth before the peak search, px (0 to
    /// 8; unset: the chain's, 0 in the thesis's raw map; 1 is 3 × 3: see
    /// docs/VALIDATION.md).
    pub smooth_px: Option<u32>,
    /// Largest depth step between neighbouring pixels that still joins them in the peak
    /// search, mm (above 0, to 100); unset: the chain's (the thesis joins every pair). A step cut
    /// keeps berries partly hidden behind others (docs/VALIDATION.md: 1 mm with
    /// `smooth_px` 1 raises the simulated recall from 0.47 to 0.7).
    pub max_step_mm: Option<f64>,
    /// With `smooth_px`: average only the window's pixels within this depth of the
    /// centre pixel's, mm (above 0, to 100; not in the thesis); unset: the chain's (the
    /// thesis's averages every kept pixel). Keeps the mean from blurring the edge where one berry hides another
    /// (docs/VALIDATION.md).
    pub smooth_max_diff_mm: Option<f64>,
    /// The camera's depth bias on unpainted berries, mm, taken off before sizing (0 to
    /// 50; default 0; the thesis measures ≈ 8 mm for ToF and LiDAR cameras).
    pub berry_bias_mm: f64,
    /// Every `cloud_stride`-th pixel in each direction goes into `/depth/points` (1 to
    /// 64, default 4); 0 publishes no cloud.
    pub cloud_stride: u32,
}

impl Default for BerriesConfig {
    fn default() -> Self {
        Self {
            live: true,
            queue_frames: 4,
            chain: DetectorChain::Thesis,
            min_confidence: 128,
            max_range_mm: None,
            min_persistence_mm: None,
            edge_px: None,
            edge_radius_fraction: None,
            drop_off_mm: None,
            outline_drop_mm: None,
            overlap_allowed: None,
            smooth_px: None,
            max_step_mm: None,
            smooth_max_diff_mm: None,
            berry_bias_mm: 0.0,
            cloud_stride: 4,
        }
    }
}

impl BerriesConfig {
    /// Checks every number, naming the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        bounds::int(
            "berries.queue_frames",
            self.queue_frames,
            1,
            MAX_QUEUE_FRAMES,
        )?;
        bounds::optional_float(
            "berries.max_range_mm",
            self.max_range_mm,
            FloatRange::above(0.0, 20_000.0, "mm"),
        )?;
        bounds::optional_float(
            "berries.min_persistence_mm",
            self.min_persistence_mm,
            FloatRange::above(0.0, 100.0, "mm"),
        )?;
        bounds::optional_float(
            "berries.edge_px",
            self.edge_px,
            FloatRange::closed(0.0, 100.0, "px"),
        )?;
        bounds::optional_float(
            "berries.edge_radius_fraction",
            self.edge_radius_fraction,
            FloatRange::above(0.0, 1.0, ""),
        )?;
        bounds::optional_float(
            "berries.drop_off_mm",
            self.drop_off_mm,
            FloatRange::above(0.0, 100.0, "mm"),
        )?;
        bounds::optional_float(
            "berries.outline_drop_mm",
            self.outline_drop_mm,
            FloatRange::above(0.0, 100.0, "mm"),
        )?;
        bounds::optional_float(
            "berries.overlap_allowed",
            self.overlap_allowed,
            FloatRange::closed(0.0, 1.0, ""),
        )?;
        if let Some(px) = self.smooth_px {
            bounds::int("berries.smooth_px", px, 0, 8)?;
        }
        bounds::optional_float(
            "berries.max_step_mm",
            self.max_step_mm,
            FloatRange::above(0.0, 100.0, "mm"),
        )?;
        bounds::optional_float(
            "berries.smooth_max_diff_mm",
            self.smooth_max_diff_mm,
            FloatRange::above(0.0, 100.0, "mm"),
        )?;
        bounds::float(
            "berries.berry_bias_mm",
            self.berry_bias_mm,
            FloatRange::closed(0.0, 50.0, "mm"),
        )?;
        bounds::int(
            "berries.cloud_stride",
            self.cloud_stride,
            0,
            MAX_CLOUD_STRIDE,
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_name_their_key() {
        BerriesConfig::default().validate().unwrap();
        type Edit = fn(&mut BerriesConfig);
        let cases: Vec<(Edit, &str)> = vec![
            (|b| b.queue_frames = 0, "berries.queue_frames"),
            (|b| b.max_range_mm = Some(f64::NAN), "berries.max_range_mm"),
            (
                |b| b.min_persistence_mm = Some(0.0),
                "berries.min_persistence_mm",
            ),
            (|b| b.edge_px = Some(-1.0), "berries.edge_px"),
            (|b| b.cloud_stride = 65, "berries.cloud_stride"),
            (|b| b.smooth_px = Some(9), "berries.smooth_px"),
            (|b| b.max_step_mm = Some(0.0), "berries.max_step_mm"),
            (
                |b| b.max_step_mm = Some(f64::INFINITY),
                "berries.max_step_mm",
            ),
            (
                |b| b.smooth_max_diff_mm = Some(-2.0),
                "berries.smooth_max_diff_mm",
            ),
            (|b| b.berry_bias_mm = -1.0, "berries.berry_bias_mm"),
            (
                |b| b.edge_radius_fraction = Some(1.5),
                "berries.edge_radius_fraction",
            ),
            (
                |b| b.edge_radius_fraction = Some(0.0),
                "berries.edge_radius_fraction",
            ),
            (|b| b.drop_off_mm = Some(f64::NAN), "berries.drop_off_mm"),
            (|b| b.outline_drop_mm = Some(0.0), "berries.outline_drop_mm"),
            (|b| b.overlap_allowed = Some(1.5), "berries.overlap_allowed"),
        ];
        for (edit, key) in cases {
            let mut b = BerriesConfig::default();
            edit(&mut b);
            let e = b.validate().unwrap_err();
            assert_eq!(e.key, key, "{e}");
        }
    }

    #[test]
    fn the_chain_parses_by_name_and_a_bad_one_names_its_key() {
        // The shipped configuration with keys set in its `[berries]` table.
        let with = |keys: &str| {
            include_str!("../../../configs/sim.toml")
                .replace("\n[berries]\n", &format!("\n[berries]\n{keys}\n"))
        };
        let path = std::path::Path::new("sim.toml");
        let c = crate::config::file::parse(path, &with("chain = \"recommended\"\nedge_px = 6.0"))
            .unwrap();
        assert_eq!(c.berries.chain, DetectorChain::Recommended);
        assert_eq!(c.berries.edge_px, Some(6.0));
        assert_eq!(c.berries.smooth_px, None);
        c.berries.validate().unwrap();
        let e = crate::config::file::parse(path, &with("chain = \"best\"")).unwrap_err();
        assert_eq!(e.key.as_deref(), Some("berries.chain"), "{e}");
        for chain in [DetectorChain::Thesis, DetectorChain::Recommended] {
            assert_eq!(chain.name().parse::<DetectorChain>(), Ok(chain));
        }
        assert!("best"
            .parse::<DetectorChain>()
            .unwrap_err()
            .contains("recommended"));
    }
}
