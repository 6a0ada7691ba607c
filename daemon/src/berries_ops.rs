//! `vinescan berries FILE.mcap`: the berries in every depth frame of a recording
//! ([`vinescan_processing::berries`]), from vinescan's own scans and from any MCAP that
//! records `foxglove.RawImage` depth (`16UC1`) with its `foxglove.CameraCalibration`
//! (and, if it has one, a `mono8` confidence image) under the same log time.
//!
//! A frame's calibration is the one at its log time, else the latest before it (other
//! recorders publish calibration less often than images). A frame without confidence
//! counts every pixel with depth as fully confident, and says so. A frame that does not
//! decode is listed with its error: none is skipped silently, and the exit code is 1 if
//! any failed. `--ply DIR` also writes each frame's cloud and spheres
//! ([`crate::ply`]); `--sim-bunch SEED` scores a simulated bunch instead
//! ([`crate::sim_bunch_ops`]).
//!
//! Several files (or a directory) are the parts of one resumed vinescan scan, read as a
//! [`vinescan_recording::ScanSet`]: a frame counts only from the part that owns its
//! point (the rule is in `recording/src/set.rs`).

use crate::cli::CliError;
use crate::ply;
use clap::Args;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;
use vinescan_processing::berries::{Berry, BerryDetector, BerrySettings};
use vinescan_processing::berry_sizing::back_project;
use vinescan_protocol::capture::{DepthFrame, Distortion, Extrinsics, Intrinsics};
use vinescan_protocol::config::{BerriesConfig, DetectorChain};
use vinescan_protocol::decode;
use vinescan_protocol::proto::foxglove;
use vinescan_protocol::time::Timestamp;

/// `vinescan berries`.
#[derive(Debug, Args, Clone)]
pub struct BerriesArgs {
    /// The MCAP file (not with `--sim-bunch`); for a resumed vinescan scan, all its
    /// parts or a directory holding them, read as one (each point's frames from the part
    /// that completed it).
    #[arg(
        value_name = "FILE.mcap",
        required_unless_present = "sim_bunch",
        conflicts_with = "sim_bunch",
        num_args = 1..
    )]
    pub files: Vec<PathBuf>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Topic of the `16UC1` depth images.
    #[arg(long, default_value = "/depth/image")]
    pub depth_topic: String,
    /// Topic of the `mono8` confidence images.
    #[arg(long, default_value = "/depth/confidence")]
    pub confidence_topic: String,
    /// Topic of the depth camera's calibration.
    #[arg(long, default_value = "/depth/calibration")]
    pub calibration_topic: String,
    /// Depth unit of the images, mm per count (1 to 1e-3; vinescan's and most cameras'
    /// 16UC1 depth is in millimetres).
    #[arg(long, default_value_t = 1.0)]
    pub depth_unit_mm: f64,
    /// The detector chain the other detector flags start from: `thesis` (the thesis's
    /// chain, every option below that is not in the thesis off) or `recommended` (the
    /// chain docs/VALIDATION.md measured best on simulated ToF bunches at lab distance:
    /// --smooth-px 1 --smooth-max-diff-mm 2 --max-step-mm 1 --edge-radius-fraction 0.2
    /// --drop-off-mm 5 --outline-drop-mm 5 --overlap-allowed 0). A flag given overrides
    /// the chain's value.
    #[arg(long, default_value = "thesis")]
    pub chain: DetectorChain,
    /// Least persistence of a berry peak, mm (0 to 100; default 3 in both chains, an
    /// assumption: the thesis gives none).
    #[arg(long)]
    pub min_persistence_mm: Option<f64>,
    /// Drop depths beyond this, mm (1 to 20000; the thesis's lab setting is 300; with
    /// `--sim-bunch` the default is the bunch distance + 150 mm).
    #[arg(long)]
    pub max_range_mm: Option<f64>,
    /// Radius of a masked mean over the depth before the peak search, px (0 to 5; 0: the
    /// thesis's raw map, the thesis chain's default; 1: 3 × 3).
    #[arg(long)]
    pub smooth_px: Option<u32>,
    /// Largest depth step between neighbouring pixels that still joins them in the peak
    /// search, mm (above 0, to 100; not in the thesis; unset: every pair joins). Keeps
    /// berries partly hidden behind others: see docs/VALIDATION.md.
    #[arg(long)]
    pub max_step_mm: Option<f64>,
    /// With `--smooth-px`: average only the window's pixels within this depth of the
    /// centre pixel's, mm (above 0, to 100; not in the thesis; unset: every kept pixel).
    /// Keeps the mean from blurring the edge where one berry hides another.
    #[arg(long)]
    pub smooth_max_diff_mm: Option<f64>,
    /// Least distance of a peak from the kept region's edge, px (0 to 50; default 7,
    /// the thesis's).
    #[arg(long)]
    pub edge_px: Option<f64>,
    /// Ask a peak for at most this fraction of its berry's image radius from the edge:
    /// `min(edge px, fraction × radius px)` (above 0, to 1; not in the thesis; unset:
    /// the edge px of every peak). Keeps small berries at a bunch's outline.
    #[arg(long)]
    pub edge_radius_fraction: Option<f64>,
    /// Also measure the edge filter from where a peak's own surface drops by more than
    /// this to a deeper one, mm (above 0, to 100; not in the thesis; unset: only the
    /// kept region's edge). Drops the peaks leaves make on their outline.
    #[arg(long)]
    pub drop_off_mm: Option<f64>,
    /// Stop each berry's sphere at the radius of its seen outline, where its surface
    /// drops by more than this to a deeper one or leaves the kept region, mm (above 0,
    /// to 100; not in the thesis; unset: spheres grow as the thesis's). Sizes small
    /// berries with no found neighbour close by; never changes which berries are found.
    #[arg(long)]
    pub outline_drop_mm: Option<f64>,
    /// Overlap of neighbouring spheres allowed before they shrink, as a fraction of the
    /// radius (0 to 1; the thesis chain's default 0.5 is the thesis's, for squashed
    /// Chardonnay berries).
    #[arg(long)]
    pub overlap_allowed: Option<f64>,
    /// The camera's depth bias on berries, mm, taken off each peak before sizing (0 to
    /// 30; thesis ch. 3: ≈ 8 for ToF and LiDAR). Default 0; with `--sim-bunch` 8 for a
    /// ToF or LiDAR model and unpainted berries, else 0.
    #[arg(long)]
    pub berry_bias_mm: Option<f64>,
    /// Also write each frame's depth cloud and berry spheres as PLY files into this
    /// directory.
    #[arg(long, value_name = "DIR")]
    pub ply: Option<PathBuf>,
    /// Instead of a file: render one simulated bunch from this seed and score the
    /// berries found against the true ones.
    #[arg(long, value_name = "SEED")]
    pub sim_bunch: Option<u64>,
    /// With `--sim-bunch`: the camera model (ideal, kinect-v1, kinect-v2, azure-kinect,
    /// d415, l515, phone-tof).
    #[arg(long, default_value = "phone-tof")]
    pub camera: String,
    /// With `--sim-bunch`: painted berries (no ToF/LiDAR bias or peak).
    #[arg(long)]
    pub painted: bool,
    /// With `--sim-bunch`: distance from the camera to the nearest berry, mm (150 to
    /// 3000; lab 250–400, scan 1100).
    #[arg(long, default_value_t = 350.0)]
    pub distance_mm: f64,
    /// With `--sim-bunch`: berries in the bunch (1 to 500).
    #[arg(long, default_value_t = 60)]
    pub berries: u32,
}

/// The messages of one log time.
#[derive(Default)]
struct Parts {
    depth: Option<foxglove::RawImage>,
    confidence: Option<foxglove::RawImage>,
    calibration: Option<foxglove::CameraCalibration>,
}

/// `v` if it is finite and within `lo..=hi`, else an input error naming `flag`.
pub(crate) fn bounded(flag: &str, v: f64, lo: f64, hi: f64) -> Result<f64, CliError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(CliError::Input(format!(
            "{flag}: {v} is outside {lo} to {hi}"
        )))
    }
}

/// An optional flag that must be above 0 and at most `hi` when given; `unset` says what
/// leaving it out does.
fn above_zero(flag: &str, v: Option<f64>, hi: f64, unset: &str) -> Result<Option<f64>, CliError> {
    match v {
        Some(m) if m > 0.0 => Ok(Some(bounded(flag, m, 0.0, hi)?)),
        Some(m) => Err(CliError::Input(format!(
            "{flag}: {m} is not above 0 ({unset})"
        ))),
        None => Ok(None),
    }
}

/// The detector settings of the flags over those of `--chain`
/// ([`BerrySettings::from_config`], as a `[berries]` table); `default_range_mm` and
/// `default_bias_mm` stand in for the flags left out.
pub(crate) fn settings(
    args: &BerriesArgs,
    default_range_mm: Option<f64>,
    default_bias_mm: f64,
) -> Result<BerrySettings, CliError> {
    // A flag given, checked; none leaves the chain's value.
    let checked = |flag: &str, v: Option<f64>, lo: f64, hi: f64| {
        v.map(|v| bounded(flag, v, lo, hi)).transpose()
    };
    let table = BerriesConfig {
        chain: args.chain,
        min_persistence_mm: checked("--min-persistence-mm", args.min_persistence_mm, 0.0, 100.0)?,
        max_range_mm: checked(
            "--max-range-mm",
            args.max_range_mm.or(default_range_mm),
            1.0,
            20_000.0,
        )?,
        edge_px: checked("--edge-px", args.edge_px, 0.0, 50.0)?,
        edge_radius_fraction: above_zero(
            "--edge-radius-fraction",
            args.edge_radius_fraction,
            1.0,
            "leave it out to ask the edge px of every peak, with --chain thesis",
        )?,
        drop_off_mm: above_zero(
            "--drop-off-mm",
            args.drop_off_mm,
            100.0,
            "leave it out to count only the kept region's edge, with --chain thesis",
        )?,
        outline_drop_mm: above_zero(
            "--outline-drop-mm",
            args.outline_drop_mm,
            100.0,
            "leave it out to grow spheres as the thesis, with --chain thesis",
        )?,
        smooth_px: checked("--smooth-px", args.smooth_px.map(f64::from), 0.0, 5.0)?
            .map(|px| px as u32),
        max_step_mm: above_zero(
            "--max-step-mm",
            args.max_step_mm,
            100.0,
            "leave it out to join every pair, with --chain thesis",
        )?,
        smooth_max_diff_mm: above_zero(
            "--smooth-max-diff-mm",
            args.smooth_max_diff_mm,
            100.0,
            "leave it out to average every kept pixel, with --chain thesis",
        )?,
        berry_bias_mm: bounded(
            "--berry-bias-mm",
            args.berry_bias_mm.unwrap_or(default_bias_mm),
            0.0,
            30.0,
        )?,
        overlap_allowed: checked("--overlap-allowed", args.overlap_allowed, 0.0, 1.0)?,
        ..BerriesConfig::default()
    };
    Ok(BerrySettings::from_config(&table))
}

/// The detector settings as the JSON of `vinescan berries` echoes them, with the
/// `--chain` they started from.
pub(crate) fn settings_json(s: &BerrySettings, chain: DetectorChain) -> serde_json::Value {
    serde_json::json!({
        "chain": chain.name(),
        "min_confidence": s.min_confidence,
        "min_persistence_mm": s.min_persistence_mm,
        "max_range_mm": s.max_range_mm,
        "edge_px": s.edge_px,
        "edge_radius_fraction": s.edge_radius_fraction,
        "drop_off_mm": s.drop_off_mm,
        "outline_drop_mm": s.outline_drop_mm,
        "smooth_px": s.smooth_px,
        "max_step_mm": s.max_step_mm,
        "smooth_max_diff_mm": s.smooth_max_diff_mm,
        "berry_bias_mm": s.berry_bias_mm,
        "overlap_allowed": s.growing.overlap_allowed,
    })
}

/// One berry as the JSON of `vinescan berries`.
pub(crate) fn berry_json(b: &Berry) -> serde_json::Value {
    serde_json::json!({
        "u": b.u, "v": b.v,
        "x_mm": b.centre_mm[0], "y_mm": b.centre_mm[1], "z_mm": b.centre_mm[2],
        "r_mm": b.r_mm, "persistence": b.persistence_mm,
    })
}

/// Writes `<stem>-cloud.ply` (every pixel with depth, back-projected) and
/// `<stem>-berries.ply` (the spheres) into `dir`.
pub(crate) fn write_ply(
    dir: &Path,
    stem: &str,
    f: &DepthFrame,
    berries: &[Berry],
) -> Result<(), CliError> {
    let k = &f.intrinsics;
    let w = k.width as usize;
    let points: Vec<[f64; 3]> = f
        .depth
        .iter()
        .enumerate()
        .filter(|(_, d)| **d > 0)
        .map(|(i, d)| {
            let z = f64::from(*d) * f.depth_unit_mm;
            back_project((i % w) as f64, (i / w) as f64, z, k)
        })
        .collect();
    let spheres: Vec<([f64; 3], f64)> = berries.iter().map(|b| (b.centre_mm, b.r_mm)).collect();
    ply::write(dir, &format!("{stem}-cloud.ply"), &ply::cloud(&points)).map_err(CliError::Input)?;
    ply::write(dir, &format!("{stem}-berries.ply"), &ply::spheres(&spheres))
        .map_err(CliError::Input)
}

/// Runs `vinescan berries`. Exit 0 when every frame was processed, 1 when some did not
/// decode, 2 for bad input (flags out of range, a file that is not an MCAP).
pub fn run(args: BerriesArgs) -> Result<ExitCode, CliError> {
    if let Some(seed) = args.sim_bunch {
        return crate::sim_bunch_ops::run(&args, seed);
    }
    // Flags first: a bad number is named before any file is read.
    settings(&args, None, 0.0)?;
    bounded("--depth-unit-mm", args.depth_unit_mm, 1e-3, 1.0)?;
    let [file] = args.files.as_slice() else {
        return run_set(&args);
    };
    if file.is_dir() {
        return run_set(&args);
    }
    let started = Instant::now();
    let mut by_time: BTreeMap<u64, Parts> = BTreeMap::new();
    collect(&args, file, None, &mut by_time)?;
    report(&args, &file.display().to_string(), started, by_time)
}

/// `berries` over the files of one resumed scan ([`vinescan_recording::ScanSet`]).
fn run_set(args: &BerriesArgs) -> Result<ExitCode, CliError> {
    let started = Instant::now();
    let set = vinescan_recording::ScanSet::open(&args.files)
        .map_err(|e| CliError::Input(e.to_string()))?;
    let mut by_time: BTreeMap<u64, Parts> = BTreeMap::new();
    for (i, part) in set.parts().iter().enumerate() {
        collect(args, part.path(), Some((&set, i)), &mut by_time)?;
    }
    let shown = set
        .parts()
        .iter()
        .map(|p| p.path().display().to_string())
        .collect::<Vec<_>>()
        .join(" + ");
    report(args, &shown, started, by_time)
}

/// Gathers the depth, confidence and calibration messages of `file` by log time; with
/// `owner`, only the depth frames whose point that part owns.
fn collect(
    args: &BerriesArgs,
    file: &Path,
    owner: Option<(&vinescan_recording::ScanSet, usize)>,
    by_time: &mut BTreeMap<u64, Parts>,
) -> Result<(), CliError> {
    let shown = file.display().to_string();
    let bytes =
        std::fs::read(file).map_err(|e| CliError::Input(format!("{shown}: cannot read: {e}")))?;
    if !bytes.starts_with(b"\x89MCAP") {
        return Err(CliError::Input(format!(
            "{shown}: not an MCAP file (it does not start with MCAP's magic bytes)"
        )));
    }
    let stream = mcap::MessageStream::new(&bytes)
        .map_err(|e| CliError::Input(format!("{shown}: not an MCAP file: {e}")))?;
    for m in stream {
        let m = m.map_err(|e| CliError::Input(format!("{shown}: unreadable MCAP: {e}")))?;
        let topic = m.channel.topic.as_str();
        let slot = if topic == args.depth_topic {
            0
        } else if topic == args.confidence_topic {
            1
        } else if topic == args.calibration_topic {
            2
        } else {
            continue;
        };
        if let Some((set, part)) = owner {
            if slot < 2 && !set.owns_depth(part, m.log_time) {
                continue; // a frame of a point another part owns
            }
        }
        let parts = by_time.entry(m.log_time).or_default();
        let bad = |e: decode::DecodeError| CliError::Input(format!("{shown}: {topic}: {e}"));
        match slot {
            0 => parts.depth = Some(decode::protobuf("foxglove.RawImage", &m.data).map_err(bad)?),
            1 => {
                parts.confidence =
                    Some(decode::protobuf("foxglove.RawImage", &m.data).map_err(bad)?)
            }
            _ => {
                parts.calibration =
                    Some(decode::protobuf("foxglove.CameraCalibration", &m.data).map_err(bad)?)
            }
        }
    }
    Ok(())
}

/// Detects the berries of every gathered frame and prints the report.
fn report(
    args: &BerriesArgs,
    shown: &str,
    started: Instant,
    by_time: BTreeMap<u64, Parts>,
) -> Result<ExitCode, CliError> {
    let settings = settings(args, None, 0.0)?;
    let unit = bounded("--depth-unit-mm", args.depth_unit_mm, 1e-3, 1.0)?;
    let mut detector = BerryDetector::new();
    let mut frames = Vec::new();
    let mut failed = 0usize;
    let mut latest_cal: Option<foxglove::CameraCalibration> = None;
    for (t, parts) in by_time {
        if let Some(c) = parts.calibration {
            latest_cal = Some(c);
        }
        let Some(depth) = parts.depth else {
            continue;
        };
        let entry = match frame(
            &depth,
            parts.confidence.as_ref(),
            latest_cal.as_ref(),
            unit,
            t,
        ) {
            Ok((f, has_confidence)) => {
                let berries = detector.detect(&f, &settings);
                if let Some(dir) = &args.ply {
                    write_ply(dir, &format!("frame-{t}"), &f, &berries)?;
                }
                serde_json::json!({
                    "log_time_ns": t,
                    "count": berries.len(),
                    "confidence": has_confidence,
                    "berries": berries.iter().map(berry_json).collect::<Vec<_>>(),
                })
            }
            Err(e) => {
                failed += 1;
                serde_json::json!({"log_time_ns": t, "error": e})
            }
        };
        frames.push(entry);
    }
    let report = serde_json::json!({
        "file": shown,
        "settings": settings_json(&settings, args.chain),
        "frames": frames,
        "failed_frames": failed,
        "time_s": started.elapsed().as_secs_f64(),
    });
    if args.json {
        println!("{report}");
    } else {
        print_text(&report);
    }
    Ok(if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// One depth frame from its messages, and whether it had a confidence image.
fn frame(
    depth: &foxglove::RawImage,
    confidence: Option<&foxglove::RawImage>,
    calibration: Option<&foxglove::CameraCalibration>,
    unit: f64,
    t: u64,
) -> Result<(DepthFrame, bool), String> {
    let cal = calibration.ok_or("no camera calibration at or before this frame")?;
    let k: Intrinsics = decode::intrinsics(cal).map_err(|e| e.to_string())?;
    if (depth.width, depth.height) != (k.width, k.height) {
        return Err(format!(
            "the depth image is {}x{}, its calibration {}x{}",
            depth.width, depth.height, k.width, k.height
        ));
    }
    let d = rows(depth, "16UC1", 2)?;
    let depth_px: Vec<u16> = d
        .chunks_exact(2)
        .map(|b| u16::from_le_bytes([b[0], b[1]]))
        .collect();
    let (conf, has) = match confidence {
        Some(c) => {
            if (c.width, c.height) != (k.width, k.height) {
                return Err(format!(
                    "the confidence image is {}x{}, the depth {}x{}",
                    c.width, c.height, k.width, k.height
                ));
            }
            (rows(c, "mono8", 1)?, true)
        }
        None => (
            depth_px
                .iter()
                .map(|&v| if v > 0 { 255 } else { 0 })
                .collect(),
            false,
        ),
    };
    Ok((
        DepthFrame {
            acquired_at: Timestamp(t),
            intrinsics: k,
            distortion: Distortion::None,
            depth: depth_px,
            depth_unit_mm: unit,
            confidence: conf,
            color: None,
            ir: None,
            depth_to_color: Extrinsics::IDENTITY,
        },
        has,
    ))
}

/// The pixel bytes of `img` without row padding, after checking its encoding and size.
fn rows(img: &foxglove::RawImage, encoding: &str, bpp: usize) -> Result<Vec<u8>, String> {
    if img.encoding != encoding {
        return Err(format!(
            "encoding `{}`, expected `{encoding}`",
            img.encoding.escape_debug()
        ));
    }
    let (w, h, step) = (img.width as usize, img.height as usize, img.step as usize);
    let row = w * bpp;
    if step < row || img.data.len() < step.saturating_mul(h.saturating_sub(1)) + row {
        return Err(format!(
            "{} bytes for {w}x{h} {encoding} with a row step of {step}",
            img.data.len()
        ));
    }
    let mut out = Vec::with_capacity(row * h);
    for r in 0..h {
        out.extend_from_slice(&img.data[r * step..r * step + row]);
    }
    Ok(out)
}

fn print_text(report: &serde_json::Value) {
    let frames = report["frames"]
        .as_array()
        .map_or(&[][..], |v| v.as_slice());
    for f in frames {
        match f["error"].as_str() {
            Some(e) => println!("frame {}  error: {e}", f["log_time_ns"]),
            None => println!(
                "frame {}  {} berries{}",
                f["log_time_ns"],
                f["count"],
                if f["confidence"] == false {
                    " (no confidence image)"
                } else {
                    ""
                }
            ),
        }
    }
    println!(
        "{} frames, {} failed, {:.2} s",
        frames.len(),
        report["failed_frames"],
        report["time_s"].as_f64().unwrap_or(0.0)
    );
}
