//! The berry detector scored on simulated bunches: per camera model, distance and
//! painted or not, and sweeps of the detector settings that matter.
//!
//! `cargo run --release -p vinescan --example berry_sweep [SEEDS]`
//!
//! Every row is the mean over seeds 1..=SEEDS (default 10) of the per-bunch precision and
//! recall (as the thesis averages its per-scan precision) and the recall over
//! unoccluded berries (`berry_score::UNOCCLUDED_FRACTION`), the radius errors of all
//! matched berries pooled (MAE, median, signed mean), and the mean number of peaks. Each
//! bunch is rendered, searched and scored as `vinescan berries --sim-bunch SEED` does it
//! ([`evaluate`]), with its detector settings (the thesis's chain,
//! range mask at the bunch distance + 150 mm, the 8 mm ToF/LiDAR bias taken off for
//! unpainted berries) unless the row says otherwise ("3 × 3 mean, 2 mm": `smooth_px` 1
//! and a 2 mm persistence threshold; "3 × 3 mean, 3 mm, step 1 mm": also
//! `max_step_mm` 1, neighbours more than 1 mm apart in depth not joined). Matching rule:
//! `vinescan_processing::berry_score`.

use vinescan::sim_bunch_ops::{default_bias_and_range, evaluate, recommended_settings};
use vinescan_processing::berries::BerrySettings;
use vinescan_processing::berry_score::median;
use vinescan_simulator::{BunchSpec, CameraModel};

struct Row {
    precision: f64,
    recall: f64,
    recall_unoccluded: f64,
    mae: f64,
    median: f64,
    bias: f64,
    peaks: f64,
    visible: f64,
    unoccluded: f64,
}

fn defaults(model: CameraModel, painted: bool, distance: f64) -> BerrySettings {
    let (berry_bias_mm, range) = default_bias_and_range(model, painted, distance);
    BerrySettings {
        max_range_mm: Some(range),
        berry_bias_mm,
        ..BerrySettings::default()
    }
}

fn run(seeds: u64, model: CameraModel, painted: bool, distance: f64, s: &BerrySettings) -> Row {
    let (mut p, mut r, mut n, mut vis) = (Vec::new(), Vec::new(), 0.0, 0.0);
    let (mut ru, mut unocc) = (Vec::new(), 0.0);
    let (mut errors, mut signed) = (Vec::new(), Vec::new());
    for seed in 1..=seeds {
        let spec = BunchSpec {
            distance_mm: distance,
            ..BunchSpec::default()
        };
        let e = evaluate(seed, model, painted, &spec, s);
        let (found, sc) = (e.found, e.score);
        p.push(sc.precision().unwrap_or(0.0));
        r.push(sc.recall().unwrap_or(0.0));
        if let Some(x) = sc.recall_unoccluded() {
            ru.push(x);
        }
        unocc += sc.unoccluded as f64;
        n += found.len() as f64;
        vis += sc.visible as f64;
        if let Some(b) = sc.radius_bias_mm {
            signed.push(b * sc.radius_errors.len() as f64);
        }
        errors.extend(sc.radius_errors);
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    Row {
        precision: mean(&p),
        recall: mean(&r),
        recall_unoccluded: mean(&ru),
        mae: mean(&errors),
        median: median(&errors).unwrap_or(f64::NAN),
        bias: signed.iter().sum::<f64>() / errors.len().max(1) as f64,
        peaks: n / seeds as f64,
        visible: vis / seeds as f64,
        unoccluded: unocc / seeds as f64,
    }
}

fn print(label: &str, r: &Row) {
    println!(
        "| {label} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} | {:+.2} | {:.1} | {:.1} | {:.1} |",
        r.precision,
        r.recall,
        r.recall_unoccluded,
        r.mae,
        r.median,
        r.bias,
        r.peaks,
        r.visible,
        r.unoccluded
    );
}

fn header(first: &str) {
    println!("\n| {first} | precision | recall | recall, unoccluded | radius MAE mm | median mm | bias mm | peaks | visible centres | unoccluded |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
}

fn main() {
    let seeds: u64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(10)
        .clamp(1, 1000);
    println!("berry detector on simulated bunches, seeds 1..={seeds}");
    header("camera, distance, berries");
    if std::env::args().nth(2).as_deref() == Some("sweep-only") {
        sweeps(seeds);
        return;
    }
    if std::env::args().nth(2).as_deref() == Some("surface-only") {
        surface_mean_rows(seeds);
        return;
    }
    let models = [
        CameraModel::PhoneTof,
        CameraModel::AzureKinect,
        CameraModel::KinectV2,
        CameraModel::L515,
        CameraModel::D415,
        CameraModel::KinectV1,
        CameraModel::Ideal,
    ];
    for model in models {
        for distance in [250.0, 350.0, 400.0, 1100.0] {
            for painted in [false, true] {
                if painted && model.berry_tip_mm() == 0.0 {
                    continue;
                }
                let s = defaults(model, painted, distance);
                let label = format!(
                    "{} {distance:.0} mm {}",
                    model.name(),
                    if painted { "painted" } else { "unpainted" }
                );
                print(&label, &run(seeds, model, painted, distance, &s));
                let smoothed = BerrySettings {
                    smooth_px: 1,
                    min_persistence_mm: 2.0,
                    ..s
                };
                let r = run(seeds, model, painted, distance, &smoothed);
                print(&format!("{label}, 3 × 3 mean, 2 mm"), &r);
                let cut = BerrySettings {
                    smooth_px: 1,
                    max_step_mm: Some(STEP_MM),
                    ..s
                };
                let r = run(seeds, model, painted, distance, &cut);
                print(&format!("{label}, 3 × 3 mean, 3 mm, step 1 mm"), &r);
            }
        }
    }
    sweeps(seeds);
}

/// The step cut of the third row of each model ("step 1 mm").
const STEP_MM: f64 = 1.0;

/// Recall by how much of each visible-centre berry is seen (its image disc's visible
/// fraction), pooled over the seeds: what the detector misses against what the bunch
/// hides.
fn by_visibility(seeds: u64, label: &str, s: &BerrySettings) {
    const EDGES: [f64; 6] = [0.0, 0.6, 0.8, 0.9, 0.95, 1.01];
    let mut counts = [(0usize, 0usize); 5];
    for seed in 1..=seeds {
        let e = evaluate(seed, CameraModel::PhoneTof, false, &BunchSpec::default(), s);
        for (t, &hit) in e.sim.truth.iter().zip(&e.score.matched) {
            if !t.centre_visible {
                continue;
            }
            let Some(b) = EDGES
                .windows(2)
                .position(|w| (w[0]..w[1]).contains(&t.visible_fraction))
            else {
                continue;
            };
            counts[b].0 += 1;
            counts[b].1 += usize::from(hit);
        }
    }
    let cells: Vec<String> = counts
        .iter()
        .map(|&(n, m)| format!("{:.2} ({m}/{n})", m as f64 / n.max(1) as f64))
        .collect();
    println!("| {label} | {} |", cells.join(" | "));
}

/// The recommended chain (3 × 3 mean, 3 mm, step 1 mm, overlap 0) with the mean over
/// the same surface only (`smooth_max_diff_mm`), against the edge filter's radius and
/// with the edge filter asking at most a fraction of each berry's image radius
/// (`edge_radius_fraction`), also from drops of the peak's surface (`drop_off_mm`).
fn surface_mean_rows(seeds: u64) {
    let m = CameraModel::PhoneTof;
    let mut chain = BerrySettings {
        smooth_px: 1,
        max_step_mm: Some(STEP_MM),
        ..defaults(m, false, 350.0)
    };
    chain.growing.overlap_allowed = 0.0;
    header(
        "phone-tof 350 mm, 3 × 3 mean, 3 mm, step 1 mm, overlap 0: mean within mm, edge filter px",
    );
    for diff in [None, Some(1.0), Some(2.0), Some(3.0), Some(5.0)] {
        for edge in [7.0f32, 5.0, 3.0] {
            let s = BerrySettings {
                smooth_max_diff_mm: diff,
                edge_px: edge,
                ..chain
            };
            let within = diff.map_or("all".to_string(), |d| format!("{d}"));
            print(
                &format!("mean within {within}, edge {edge}"),
                &run(seeds, m, false, 350.0, &s),
            );
        }
    }
    for fraction in [0.3, 0.5, 0.7, 1.0] {
        let s = BerrySettings {
            smooth_max_diff_mm: Some(2.0),
            edge_radius_fraction: Some(fraction),
            ..chain
        };
        print(
            &format!("mean within 2, edge min(7, {fraction} r_px)"),
            &run(seeds, m, false, 350.0, &s),
        );
    }
    for (fraction, drop) in [(0.2, 4.0), (0.2, 5.0), (0.2, 8.0), (0.3, 5.0), (0.4, 5.0)] {
        let s = BerrySettings {
            smooth_max_diff_mm: Some(2.0),
            edge_radius_fraction: Some(fraction),
            drop_off_mm: Some(drop),
            ..chain
        };
        print(
            &format!("mean within 2, edge min(7, {fraction} r_px), drops over {drop} mm"),
            &run(seeds, m, false, 350.0, &s),
        );
    }
    let recommended = recommended_settings(m, false, 350.0);
    for drop in [3.0, 5.0, 8.0] {
        let s = BerrySettings {
            outline_drop_mm: Some(drop),
            ..recommended
        };
        print(
            &format!("mean within 2, edge min(7, 0.2 r_px), drops over 5 mm, outline at drops over {drop} mm"),
            &run(seeds, m, false, 350.0, &s),
        );
    }
    print(
        "the recommended chain (outline at drops over 5 mm), painted",
        &run(seeds, m, true, 350.0, &recommended_settings(m, true, 350.0)),
    );
    let mut painted = BerrySettings {
        smooth_px: 1,
        max_step_mm: Some(STEP_MM),
        smooth_max_diff_mm: Some(2.0),
        ..defaults(m, true, 350.0)
    };
    painted.growing.overlap_allowed = 0.0;
    print(
        "mean within 2, edge 7, painted",
        &run(seeds, m, true, 350.0, &painted),
    );
    let painted_fraction = BerrySettings {
        edge_radius_fraction: Some(0.5),
        ..painted
    };
    print(
        "mean within 2, edge min(7, 0.5 r_px), painted",
        &run(seeds, m, true, 350.0, &painted_fraction),
    );
    let painted_drops = BerrySettings {
        edge_radius_fraction: Some(0.2),
        drop_off_mm: Some(5.0),
        ..painted
    };
    print(
        "mean within 2, edge min(7, 0.2 r_px), drops over 5 mm, painted",
        &run(seeds, m, true, 350.0, &painted_drops),
    );
    println!(
        "\n| phone-tof 350 mm, recall by seen fraction of the berry | < 0.6 | 0.6–0.8 | 0.8–0.9 | 0.9–0.95 | ≥ 0.95 |"
    );
    println!("|---|---|---|---|---|---|");
    by_visibility(seeds, "3 × 3 mean, 3 mm, step 1 mm, overlap 0", &chain);
    let within = BerrySettings {
        smooth_max_diff_mm: Some(2.0),
        ..chain
    };
    by_visibility(seeds, "the same, mean within 2 mm", &within);
    let fraction = BerrySettings {
        edge_radius_fraction: Some(0.5),
        ..within
    };
    by_visibility(
        seeds,
        "the same, edge filter min(7 px, 0.5 r_px)",
        &fraction,
    );
    let drops = BerrySettings {
        edge_radius_fraction: Some(0.2),
        drop_off_mm: Some(5.0),
        ..within
    };
    by_visibility(
        seeds,
        "mean within 2 mm, edge min(7 px, 0.2 r_px), drops over 5 mm",
        &drops,
    );
    by_visibility(
        seeds,
        "the recommended chain: the same, spheres within their outline",
        &recommended,
    );
}

fn sweeps(seeds: u64) {
    let m = CameraModel::PhoneTof;
    let base = defaults(m, false, 350.0);
    println!(
        "\n| phone-tof 350 mm, recall by seen fraction of the berry | < 0.6 | 0.6–0.8 | 0.8–0.9 | 0.9–0.95 | ≥ 0.95 |"
    );
    println!("|---|---|---|---|---|---|");
    let mut thesis = BerrySettings {
        smooth_px: 1,
        min_persistence_mm: 2.0,
        ..base
    };
    thesis.growing.overlap_allowed = 0.0;
    by_visibility(seeds, "3 × 3 mean, 2 mm, overlap 0", &thesis);
    let cut = BerrySettings {
        min_persistence_mm: 3.0,
        max_step_mm: Some(STEP_MM),
        ..thesis
    };
    by_visibility(seeds, "3 × 3 mean, 3 mm, step 1 mm, overlap 0", &cut);
    header("phone-tof 350 mm: step cut mm, smoothing px, min persistence mm");
    for smooth in [0u32, 1, 2] {
        for step in [
            None,
            Some(0.5),
            Some(0.7),
            Some(1.0),
            Some(1.5),
            Some(2.0),
            Some(3.0),
        ] {
            for p in [2.0, 3.0, 5.0] {
                let s = BerrySettings {
                    smooth_px: smooth,
                    max_step_mm: step,
                    min_persistence_mm: p,
                    ..base
                };
                let label = match step {
                    Some(st) => format!("step {st}, smooth {smooth}, persistence {p}"),
                    None => format!("no cut, smooth {smooth}, persistence {p}"),
                };
                print(&label, &run(seeds, m, false, 350.0, &s));
            }
        }
    }
    for o in [0.0, 0.25] {
        let mut s = BerrySettings {
            smooth_px: 1,
            max_step_mm: Some(STEP_MM),
            ..base
        };
        s.growing.overlap_allowed = o;
        print(
            &format!("step 1, smooth 1, persistence 3, overlap {o}"),
            &run(seeds, m, false, 350.0, &s),
        );
        let sp = BerrySettings {
            smooth_px: 1,
            max_step_mm: Some(STEP_MM),
            growing: s.growing,
            ..defaults(m, true, 350.0)
        };
        print(
            &format!("step 1, smooth 1, persistence 3, overlap {o}, painted"),
            &run(seeds, m, true, 350.0, &sp),
        );
    }
    header("phone-tof 350 mm: min persistence mm");
    for p in [1.0, 2.0, 3.0, 4.0, 5.0, 6.0] {
        let s = BerrySettings {
            min_persistence_mm: p,
            ..base
        };
        print(&format!("{p}"), &run(seeds, m, false, 350.0, &s));
        let sp = BerrySettings {
            min_persistence_mm: p,
            ..defaults(m, true, 350.0)
        };
        print(&format!("{p} painted"), &run(seeds, m, true, 350.0, &sp));
    }
    header("phone-tof 350 mm: smoothing radius px, min persistence mm, overlap");
    for smooth in [0u32, 1, 2] {
        for p in [2.0, 3.0, 4.0] {
            for o in [0.5, 0.0] {
                let mut s = BerrySettings {
                    smooth_px: smooth,
                    min_persistence_mm: p,
                    ..base
                };
                s.growing.overlap_allowed = o;
                print(
                    &format!("smooth {smooth}, persistence {p}, overlap {o}"),
                    &run(seeds, m, false, 350.0, &s),
                );
                let mut sp = BerrySettings {
                    smooth_px: smooth,
                    min_persistence_mm: p,
                    ..defaults(m, true, 350.0)
                };
                sp.growing.overlap_allowed = o;
                print(
                    &format!("smooth {smooth}, persistence {p}, overlap {o}, painted"),
                    &run(seeds, m, true, 350.0, &sp),
                );
            }
        }
    }
    header("phone-tof 350 mm: edge filter px (raw; 3 × 3 mean, persistence 2 mm)");
    for e in [0.0, 3.0, 5.0, 7.0, 10.0, 14.0] {
        let s = BerrySettings { edge_px: e, ..base };
        print(&format!("{e}"), &run(seeds, m, false, 350.0, &s));
        let s1 = BerrySettings {
            edge_px: e,
            smooth_px: 1,
            min_persistence_mm: 2.0,
            ..base
        };
        print(&format!("{e}, smoothed"), &run(seeds, m, false, 350.0, &s1));
    }
    header("phone-tof 350 mm: overlap allowed, bias taken off");
    for o in [0.0, 0.1, 0.25, 0.5] {
        for bias in [0.0, 8.0] {
            let mut s = BerrySettings {
                berry_bias_mm: bias,
                ..base
            };
            s.growing.overlap_allowed = o;
            print(
                &format!("overlap {o}, bias {bias}"),
                &run(seeds, m, false, 350.0, &s),
            );
        }
    }
    header("phone-tof 350 mm: range mask, close px");
    for (range, close) in [(None, 1), (Some(500.0), 1), (Some(500.0), 0)] {
        let s = BerrySettings {
            max_range_mm: range,
            close_px: close,
            ..base
        };
        print(
            &format!("range {range:?}, close {close}"),
            &run(seeds, m, false, 350.0, &s),
        );
    }
}
