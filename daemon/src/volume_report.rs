//! Acoustic volumes as JSON, one shape for `vinescan process --json` and the scan's
//! `--json` summary: `{"<phase>": {"<region>": {"mean": mL, "variance_filtered": mL,
//! "mean_voxels": n, "variance_filtered_voxels": n}}}`.

use vinescan_processing::ScanVolume;
use vinescan_protocol::config::ProcessingConfig;

/// The volumes of `volume` per phase and region of `cfg`.
pub fn volumes_ml(volume: &ScanVolume, cfg: &ProcessingConfig) -> serde_json::Value {
    let regions = volume.region_volumes(cfg);
    let mut volumes = serde_json::Map::new();
    for (phase, per_region) in volume.phases.iter().zip(&regions) {
        let mut m = serde_json::Map::new();
        for (region, rv) in cfg.regions.iter().zip(per_region) {
            m.insert(
                region.name.clone(),
                serde_json::json!({
                    "mean": rv.mean_ml,
                    "variance_filtered": rv.variance_filtered_ml,
                    "mean_voxels": rv.mean_voxels,
                    "variance_filtered_voxels": rv.filtered_voxels,
                }),
            );
        }
        volumes.insert(phase.name.clone(), m.into());
    }
    volumes.into()
}
