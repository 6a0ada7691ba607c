//! `vinescan labels FILE.mcap OUTDIR`: the thesis's auto-labels for detector training
//! (ch. 4 §4.1.1) from a vinescan recording with colour.
//!
//! For every depth frame with a colour image: the berries found in depth
//! ([`vinescan_processing::berries`]) are mapped into the colour image with the recorded
//! calibration (`depth_to_color` extrinsics and colour intrinsics, keeping the nearest
//! point where two land on one pixel, [`vinescan_processing::registration`]); each
//! gets a 50 × 50 px box centred on it, and the bunch a box around the berries' extent
//! plus 40 px on every side, clipped to the image.
//!
//! Output, YOLO format: `OUTDIR/images/NAME.png` (the RGB image), `OUTDIR/labels/NAME.txt`
//! (one line per box, `class cx cy w h` normalised to the image size), `classes.txt`
//! and `data.yaml` (class 0 `berry`, class 1 `bunch`). NAME is
//! `p<phase>-<point>-f<frame>`. A frame without berries gets an empty label file (a
//! background image); a frame without colour is listed and skipped.

use crate::berries_ops::bounded;
use crate::cli::CliError;
use clap::Args;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use vinescan_processing::berries::{Berry, BerryDetector, BerrySettings};
use vinescan_processing::berry_sizing::back_project;
use vinescan_processing::registration::map_points_to_color;
use vinescan_protocol::capture::DepthFrame;

/// `vinescan labels`.
#[derive(Debug, Args, Clone)]
pub struct LabelsArgs {
    /// The recording (a vinescan MCAP with colour).
    pub file: PathBuf,
    /// Where to write `images/`, `labels/`, `classes.txt` and `data.yaml`.
    pub out_dir: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// Least persistence of a berry peak, mm (0 to 100).
    #[arg(long, default_value_t = 3.0)]
    pub min_persistence_mm: f64,
    /// Drop depths beyond this, mm (1 to 20000; the thesis's lab setting: 300).
    #[arg(long)]
    pub max_range_mm: Option<f64>,
    /// Side of a berry's box, px (2 to 500; thesis: 50).
    #[arg(long, default_value_t = 50.0)]
    pub box_px: f64,
    /// Margin of the bunch box around the berries, px (0 to 500; thesis: 40).
    #[arg(long, default_value_t = 40.0)]
    pub margin_px: f64,
}

/// One YOLO box, pixels of the colour image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelBox {
    /// 0 berry, 1 bunch.
    pub class: u8,
    /// Left, top, right, bottom, px.
    pub rect: [f64; 4],
}

impl LabelBox {
    /// The YOLO line: `class cx cy w h`, normalised by the image size.
    pub fn yolo(&self, width: u32, height: u32) -> String {
        let (w, h) = (f64::from(width), f64::from(height));
        let [l, t, r, b] = self.rect;
        format!(
            "{} {:.6} {:.6} {:.6} {:.6}",
            self.class,
            (l + r) / 2.0 / w,
            (t + b) / 2.0 / h,
            (r - l) / w,
            (b - t) / h
        )
    }
}

fn clip(rect: [f64; 4], width: u32, height: u32) -> Option<[f64; 4]> {
    let (w, h) = (f64::from(width), f64::from(height));
    let r = [
        rect[0].max(0.0),
        rect[1].max(0.0),
        rect[2].min(w),
        rect[3].min(h),
    ];
    (r[2] > r[0] && r[3] > r[1]).then_some(r)
}

/// The boxes of `berries` found in `frame` (module docs); empty without colour.
pub fn boxes(frame: &DepthFrame, berries: &[Berry], box_px: f64, margin_px: f64) -> Vec<LabelBox> {
    let Some(color) = frame.color.as_ref() else {
        return Vec::new();
    };
    let k = &frame.intrinsics;
    let w = k.width as usize;
    let surface: Vec<[f64; 3]> = berries
        .iter()
        .map(|b| {
            let d = frame.depth[b.v as usize * w + b.u as usize];
            let z = f64::from(d) * frame.depth_unit_mm;
            back_project(f64::from(b.u), f64::from(b.v), z, k)
        })
        .collect();
    let kc = &color.intrinsics;
    let pixels: Vec<[f64; 2]> = map_points_to_color(&surface, &frame.depth_to_color, kc)
        .into_iter()
        .flatten()
        .collect();
    let half = box_px / 2.0;
    let mut out: Vec<LabelBox> = pixels
        .iter()
        .filter_map(|p| {
            clip(
                [p[0] - half, p[1] - half, p[0] + half, p[1] + half],
                kc.width,
                kc.height,
            )
            .map(|rect| LabelBox { class: 0, rect })
        })
        .collect();
    if !pixels.is_empty() {
        let ext = pixels.iter().fold(
            [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
            |e, p| {
                [
                    e[0].min(p[0]),
                    e[1].min(p[1]),
                    e[2].max(p[0]),
                    e[3].max(p[1]),
                ]
            },
        );
        let grown = [
            ext[0] - margin_px,
            ext[1] - margin_px,
            ext[2] + margin_px,
            ext[3] + margin_px,
        ];
        if let Some(rect) = clip(grown, kc.width, kc.height) {
            out.push(LabelBox { class: 1, rect });
        }
    }
    out
}

/// Writes `rgb` (RGB8, `width` × `height`) as a PNG.
pub fn write_png(path: &Path, rgb: &[u8], width: u32, height: u32) -> Result<(), String> {
    let shown = path.display();
    let file = std::fs::File::create(path).map_err(|e| format!("{shown}: cannot create: {e}"))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc
        .write_header()
        .map_err(|e| format!("{shown}: writing PNG header: {e}"))?;
    w.write_image_data(rgb)
        .map_err(|e| format!("{shown}: writing PNG data: {e}"))?;
    w.finish()
        .map_err(|e| format!("{shown}: finishing PNG: {e}"))
}

fn write_text(path: &Path, text: &str) -> Result<(), CliError> {
    std::fs::write(path, text)
        .map_err(|e| CliError::Input(format!("{}: cannot write: {e}", path.display())))
}

/// Runs `vinescan labels`. Exit 0 when at least one frame was labelled, 1 when the
/// recording has no depth frame with colour, 2 for bad input.
pub fn run(args: LabelsArgs) -> Result<ExitCode, CliError> {
    let settings = BerrySettings {
        min_persistence_mm: bounded("--min-persistence-mm", args.min_persistence_mm, 0.0, 100.0)?,
        max_range_mm: match args.max_range_mm {
            Some(r) => Some(bounded("--max-range-mm", r, 1.0, 20_000.0)?),
            None => None,
        },
        ..BerrySettings::default()
    };
    let box_px = bounded("--box-px", args.box_px, 2.0, 500.0)?;
    let margin_px = bounded("--margin-px", args.margin_px, 0.0, 500.0)?;
    let shown = args.file.display().to_string();
    let scan = vinescan_recording::ScanFile::open(&args.file)
        .map_err(|e| CliError::Input(format!("{shown}: {e}")))?;
    let (images, labels) = (args.out_dir.join("images"), args.out_dir.join("labels"));
    for d in [&images, &labels] {
        std::fs::create_dir_all(d)
            .map_err(|e| CliError::Input(format!("{}: cannot create: {e}", d.display())))?;
    }
    write_text(&args.out_dir.join("classes.txt"), "berry\nbunch\n")?;
    write_text(
        &args.out_dir.join("data.yaml"),
        "# vinescan labels: thesis ch. 4 auto-labels (50 x 50 px per berry, bunch = extent + 40 px)\n\
         path: .\ntrain: images\nval: images\nnames:\n  0: berry\n  1: bunch\n",
    )?;
    let mut detector = BerryDetector::new();
    let mut frames = Vec::new();
    let mut labelled = 0usize;
    for p in scan.points() {
        for rec in &p.depth_frames {
            let name = format!("p{}-{}-f{}", p.phase_index, p.point_index, rec.frame_index);
            let f = &rec.frame;
            let Some(color) = f.color.as_ref() else {
                frames.push(serde_json::json!({"name": name, "skipped": "no colour image"}));
                continue;
            };
            let berries = detector.detect(f, &settings);
            let bx = boxes(f, &berries, box_px, margin_px);
            let (cw, ch) = (color.intrinsics.width, color.intrinsics.height);
            write_png(&images.join(format!("{name}.png")), &color.rgb, cw, ch)
                .map_err(CliError::Input)?;
            let text: String = bx.iter().map(|b| b.yolo(cw, ch) + "\n").collect();
            write_text(&labels.join(format!("{name}.txt")), &text)?;
            labelled += 1;
            frames.push(serde_json::json!({
                "name": name,
                "berries_found": berries.len(),
                "berry_boxes": bx.iter().filter(|b| b.class == 0).count(),
                "bunch_box": bx.iter().any(|b| b.class == 1),
            }));
        }
    }
    let report = serde_json::json!({
        "file": shown,
        "out_dir": args.out_dir.display().to_string(),
        "labelled": labelled,
        "frames": frames,
    });
    if args.json {
        println!("{report}");
    } else {
        for f in report["frames"]
            .as_array()
            .map_or(&[][..], |v| v.as_slice())
        {
            let name = f["name"].as_str().unwrap_or("?");
            match f["skipped"].as_str() {
                Some(why) => println!("{name}  skipped: {why}"),
                None => println!(
                    "{name}  {} berries, {} boxes{}",
                    f["berries_found"],
                    f["berry_boxes"],
                    if f["bunch_box"] == true {
                        " + bunch"
                    } else {
                        ""
                    }
                ),
            }
        }
        println!("{labelled} images labelled in {}", args.out_dir.display());
    }
    Ok(if labelled > 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_protocol::capture::Extrinsics;
    use vinescan_simulator::{BunchSpec, CameraModel};

    #[test]
    fn every_berry_gets_a_box_on_it_and_the_bunch_box_holds_them() {
        let sim =
            crate::sim_bunch_ops::render(4, CameraModel::PhoneTof, false, &BunchSpec::default());
        let s = BerrySettings {
            max_range_mm: Some(500.0),
            ..BerrySettings::default()
        };
        let berries = BerryDetector::new().detect(&sim.frame, &s);
        assert!(berries.len() > 5, "{} berries", berries.len());
        let bx = boxes(&sim.frame, &berries, 50.0, 40.0);
        let (berry, bunch): (Vec<&LabelBox>, Vec<&LabelBox>) =
            bx.iter().partition(|b| b.class == 0);
        // Registered colour (identity): each box is centred on its peak unless clipped.
        assert_eq!(berry.len(), berries.len());
        assert_eq!(bunch.len(), 1);
        for (b, p) in berry.iter().zip(&berries) {
            let c = [(b.rect[0] + b.rect[2]) / 2.0, (b.rect[1] + b.rect[3]) / 2.0];
            if b.rect[2] - b.rect[0] == 50.0 && b.rect[3] - b.rect[1] == 50.0 {
                assert!(
                    (c[0] - f64::from(p.u)).abs() < 1e-9 && (c[1] - f64::from(p.v)).abs() < 1e-9
                );
            }
            let u = bunch[0].rect;
            assert!(
                c[0] > u[0] + 39.0
                    && c[0] < u[2] - 39.0
                    && c[1] > u[1] + 39.0
                    && c[1] < u[3] - 39.0
            );
        }
        let line = berry[0].yolo(640, 480);
        let f: Vec<f64> = line
            .split(' ')
            .skip(1)
            .map(|x| x.parse().expect("number"))
            .collect();
        assert!(f.iter().all(|x| (0.0..=1.0).contains(x)));
        assert!((f[2] - 50.0 / 640.0).abs() < 1e-6 || f[2] < 50.0 / 640.0);
        // A colour camera 30 mm to the left: the boxes move right by f·30/z.
        let mut shifted = sim.frame.clone();
        shifted.depth_to_color = Extrinsics {
            rotation: Extrinsics::IDENTITY.rotation,
            translation_mm: [30.0, 0.0, 0.0],
        };
        let moved = boxes(&shifted, &berries, 50.0, 40.0);
        let p = &berries[0];
        let z = f64::from(sim.frame.depth[p.v as usize * 640 + p.u as usize]);
        let k = sim.frame.intrinsics;
        let cx = |b: &LabelBox| (b.rect[0] + b.rect[2]) / 2.0;
        if moved[0].rect[2] - moved[0].rect[0] == 50.0
            && berry[0].rect[2] - berry[0].rect[0] == 50.0
        {
            assert!((cx(&moved[0]) - cx(berry[0]) - k.fx * 30.0 / z).abs() < 1e-6);
        }
        // No colour, no boxes.
        let mut bare = sim.frame.clone();
        bare.color = None;
        assert!(boxes(&bare, &berries, 50.0, 40.0).is_empty());
    }
}
