//! `vinescan berries --sim-bunch SEED [--camera MODEL] [--painted] [--distance-mm D]`:
//! renders one simulated bunch ([`vinescan_simulator::bunch`]) with a camera model,
//! finds its berries as in a recording, and scores them against the true ones
//! ([`vinescan_processing::berry_score`] states the matching rule).
//!
//! Defaults that differ from the file mode, both from the thesis's lab practice: the
//! range mask cuts everything beyond the bunch (bunch distance + 150 mm; the thesis hung
//! its grapes 200 mm away and cut at 300 mm), and the depth bias on berries is taken off
//! before sizing for ToF and LiDAR models with unpainted berries (≈ 8 mm, thesis ch. 3).

use crate::berries_ops::{berry_json, bounded, settings, settings_json, write_ply, BerriesArgs};
use crate::cli::CliError;
use std::process::ExitCode;
use std::time::Instant;
use vinescan_processing::berries::{Berry, BerryDetector, BerrySettings};
use vinescan_processing::berry_score::{score, Score, TrueSphere};
use vinescan_protocol::capture::DepthFrame;
use vinescan_simulator::{BunchScene, BunchSpec, CameraModel};

/// The depth bias the thesis reports on unpainted grapes for ToF and LiDAR, mm.
const THESIS_BERRY_BIAS_MM: f64 = 8.0;
/// How far behind the nearest berry the default range mask cuts, mm.
const RANGE_BEHIND_MM: f64 = 150.0;

/// The camera model named `name`.
pub fn camera_model(name: &str) -> Result<CameraModel, CliError> {
    CameraModel::ALL
        .into_iter()
        .find(|m| m.name() == name)
        .ok_or_else(|| {
            let all: Vec<&str> = CameraModel::ALL.iter().map(|m| m.name()).collect();
            CliError::Input(format!(
                "--camera: `{}` is not a camera model (one of {})",
                name.escape_debug(),
                all.join(", ")
            ))
        })
}

/// A simulated frame of the bunch and its truth.
#[derive(Debug, Clone)]
pub struct SimBunch {
    /// The frame as a camera would record it (colour registered to depth).
    pub frame: DepthFrame,
    /// The true berries.
    pub truth: Vec<vinescan_simulator::TrueBerry>,
}

/// Renders bunch `seed` of `spec` with `model` ([`BunchScene::capture`]).
pub fn render(seed: u64, model: CameraModel, painted: bool, spec: &BunchSpec) -> SimBunch {
    let (frame, truth) =
        BunchScene::generate(spec, seed).capture(model, painted, seed ^ 0x5eed_ca3e);
    SimBunch { frame, truth }
}

/// One simulated bunch, its berries found with `s` and scored.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// The frame and its truth.
    pub sim: SimBunch,
    /// The berries found.
    pub found: Vec<Berry>,
    /// Their score.
    pub score: Score,
}

/// Renders bunch `seed` of `spec` with `model`, finds its berries with `s` and scores
/// them.
pub fn evaluate(
    seed: u64,
    model: CameraModel,
    painted: bool,
    spec: &BunchSpec,
    s: &BerrySettings,
) -> Evaluation {
    let sim = render(seed, model, painted, spec);
    let found = BerryDetector::new().detect(&sim.frame, s);
    let truth: Vec<TrueSphere> = sim
        .truth
        .iter()
        .map(|t| TrueSphere {
            centre: t.centre_mm,
            r: t.radius_mm,
            visible: t.centre_visible,
            visible_fraction: t.visible_fraction,
        })
        .collect();
    let pairs: Vec<([f64; 3], f64)> = found.iter().map(|b| (b.centre_mm, b.r_mm)).collect();
    let score = score(&pairs, &truth);
    Evaluation { sim, found, score }
}

/// The detector defaults of the simulated-bunch mode (module docs) for a bunch at
/// `distance_mm`: range mask behind the bunch, the thesis's bias for an unpainted
/// ToF/LiDAR model.
pub fn default_bias_and_range(model: CameraModel, painted: bool, distance_mm: f64) -> (f64, f64) {
    let bias = if !painted && model.berry_tip_mm() > 0.0 {
        THESIS_BERRY_BIAS_MM
    } else {
        0.0
    };
    (bias, distance_mm + RANGE_BEHIND_MM)
}

/// [`BerrySettings::recommended`] with the range mask and bias of
/// [`default_bias_and_range`]: the chain the examples and the system tests score.
pub fn recommended_settings(model: CameraModel, painted: bool, distance_mm: f64) -> BerrySettings {
    let (berry_bias_mm, range) = default_bias_and_range(model, painted, distance_mm);
    BerrySettings {
        max_range_mm: Some(range),
        berry_bias_mm,
        ..BerrySettings::recommended()
    }
}

/// Runs `vinescan berries --sim-bunch SEED`.
pub fn run(args: &BerriesArgs, seed: u64) -> Result<ExitCode, CliError> {
    let model = camera_model(&args.camera)?;
    let distance = bounded("--distance-mm", args.distance_mm, 150.0, 3000.0)?;
    if !(1..=500).contains(&args.berries) {
        return Err(CliError::Input(format!(
            "--berries: {} is outside 1 to 500",
            args.berries
        )));
    }
    let (bias, range) = default_bias_and_range(model, args.painted, distance);
    let s = settings(args, Some(range), bias)?;
    let started = Instant::now();
    let spec = BunchSpec {
        distance_mm: distance,
        berries: args.berries,
        ..BunchSpec::default()
    };
    let Evaluation {
        sim,
        found,
        score: sc,
    } = evaluate(seed, model, args.painted, &spec, &s);
    let time_s = started.elapsed().as_secs_f64();
    if let Some(dir) = &args.ply {
        write_ply(dir, &format!("sim-bunch-{seed}"), &sim.frame, &found)?;
    }
    let report = serde_json::json!({
        "sim_bunch": {
            "seed": seed,
            "camera": model.name(),
            "painted": args.painted,
            "distance_mm": distance,
            "berries": sim.truth.len(),
            "small_berries": sim.truth.iter().filter(|t| t.small).count(),
            "visible_centres": sc.visible,
            "unoccluded": sc.unoccluded,
        },
        "settings": settings_json(&s, args.chain),
        "frames": [{
            "log_time_ns": 0,
            "count": found.len(),
            "berries": found.iter().map(berry_json).collect::<Vec<_>>(),
        }],
        "matched_visible": sc.matched_visible,
        "matched_hidden": sc.matched_hidden,
        "false_positives": sc.detections - sc.matched_visible - sc.matched_hidden,
        "precision": sc.precision(),
        "recall": sc.recall(),
        "recall_unoccluded": sc.recall_unoccluded(),
        "radius_mae_mm": sc.radius_mae_mm(),
        "radius_median_error_mm": sc.radius_median_mm(),
        "radius_bias_mm": sc.radius_bias_mm,
        "matching": "a detection matches the nearest unmatched true berry whose centre lies \
                     within the true radius of the detection's sphere centre (3-D); \
                     visible-centre berries first",
        "time_s": time_s,
    });
    if args.json {
        println!("{report}");
    } else {
        let f = |v: &serde_json::Value| v.as_f64().map_or("-".into(), |x| format!("{x:.3}"));
        println!(
            "sim bunch {seed} ({}, {}, {distance} mm): {} berries, {} with visible centre, {} unoccluded",
            model.name(),
            if args.painted { "painted" } else { "unpainted" },
            sim.truth.len(),
            sc.visible,
            sc.unoccluded
        );
        println!(
            "found {}  precision {}  recall {} (unoccluded {})  radius MAE {} mm, median {} mm, bias {} mm",
            found.len(),
            f(&report["precision"]),
            f(&report["recall"]),
            f(&report["recall_unoccluded"]),
            f(&report["radius_mae_mm"]),
            f(&report["radius_median_error_mm"]),
            f(&report["radius_bias_mm"]),
        );
    }
    Ok(ExitCode::SUCCESS)
}
