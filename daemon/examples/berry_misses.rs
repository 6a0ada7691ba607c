//! Why visible-centre berries are missed: for each simulated bunch (phone-tof, 350 mm;
//! the chain 3 × 3 mean, 3 mm, step 1 mm, overlap 0, with the plain mean, with the
//! mean within 2 mm of the centre pixel, with that and the edge filter asking at most
//! half the berry's image radius, with the edge filter asking 0.2 of it from the kept
//! region's edge and from drops of the peak's surface by over 5 mm, and with that and
//! spheres no bigger than their outline: the recommended chain), every berry whose
//! centre is visible and that the detector did not match is put in the first stage of
//! the chain that lost it:
//!
//! - **no peak**: no depth peak of persistence ≥ 0.3 mm within half the berry's image
//!   radius of its centre's pixel (the search without edge filter and threshold);
//! - **persistence**: there is one, but below the threshold;
//! - **edge filter**: one above the threshold, removed by the edge filter (the edge
//!   misses are also split into normal and small berries, by what lies outside at the
//!   closed mask's nearest outside pixel, with their median distance from it);
//! - **sizing**: one that survives the filters, whose sphere's centre lands more than
//!   the true radius from the true centre (or that another berry's match took).
//!
//! `cargo run --release -p vinescan --example berry_misses [SEEDS] [FIRST]`
//!
//! The false detections are split too: a second one on a berry another matched, one
//! near a berry no detection matched (within two radii of its centre), one on no berry.
//!
//! Precision is printed pooled (true detections over all detections) and as the mean
//! over bunches (as `berry_sweep` and the thesis average it), and the radius errors
//! `|r_found − r_true|` of all matched berries pooled.

use vinescan::sim_bunch_ops::{evaluate, recommended_settings};
use vinescan_processing::berries::{Berry, BerryDetector, BerrySettings};
use vinescan_processing::berry_score::median;
use vinescan_simulator::{BunchSpec, CameraModel};

fn main() {
    let seeds: u64 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    // The first seed (default 1): other seeds than the sweep's check a setting chosen
    // on the sweep's bunches.
    let first: u64 = std::env::args()
        .nth(2)
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let model = CameraModel::PhoneTof;
    // The recommended chain, and the same without its later options.
    let s = BerrySettings {
        smooth_max_diff_mm: None,
        edge_radius_fraction: None,
        drop_off_mm: None,
        outline_drop_mm: None,
        ..recommended_settings(model, false, 350.0)
    };
    let chains = [
        (None, None, None, None),
        (Some(2.0), None, None, None),
        (Some(2.0), Some(0.5), None, None),
        (Some(2.0), Some(0.2), Some(5.0), None),
        (Some(2.0), Some(0.2), Some(5.0), Some(5.0)),
    ];
    for (diff, fraction, drop, outline) in chains {
        let s = BerrySettings {
            smooth_max_diff_mm: diff,
            edge_radius_fraction: fraction,
            drop_off_mm: drop,
            outline_drop_mm: outline,
            ..s
        };
        println!(
            "mean within: {}; edge filter: {}; drops: {}; outline: {}",
            diff.map_or("every kept pixel".into(), |d: f64| format!("{d} mm")),
            fraction.map_or("7 px".into(), |f: f64| format!("min(7 px, {f} r_px)")),
            drop.map_or("not counted".into(), |j: f64| format!("over {j} mm")),
            outline.map_or("not used".into(), |j: f64| format!("drops over {j} mm"))
        );
        diagnose(first..first + seeds, model, &s);
    }
}

fn diagnose(seeds: std::ops::Range<u64>, model: CameraModel, s: &BerrySettings) {
    let s = *s;
    let loose = BerrySettings {
        min_persistence_mm: 0.3,
        edge_px: 0.0,
        ..s
    };
    let unfiltered = BerrySettings { edge_px: 0.0, ..s };
    let spec = BunchSpec {
        distance_mm: 350.0,
        ..BunchSpec::default()
    };
    let mut counts = [0usize; 4];
    let (mut visible, mut matched) = (0, 0);
    let (mut detections, mut true_matches, mut precisions) = (0, 0, Vec::new());
    let mut by_fraction: Vec<(f64, usize)> = Vec::new();
    // Edge-filter misses: [normal, small] × what lies outside the nearest: [no depth,
    // beyond the range, low confidence, a hole the closing kept]; and their distances to that pixel.
    let mut edge_kinds = [[0usize; 4]; 2];
    let mut edge_dists: Vec<f64> = Vec::new();
    // False detections: [a second one on a matched berry, on a berry no detection
    // matched (its centre more than a radius off), on no berry (a leaf)].
    let mut false_kinds = [0usize; 3];
    let mut radius_errors: Vec<f64> = Vec::new();
    let bunches = seeds.end - seeds.start;
    for seed in seeds {
        let e = evaluate(seed, model, false, &spec, &s);
        let k = e.sim.frame.intrinsics;
        detections += e.score.detections;
        true_matches += e.score.matched_visible + e.score.matched_hidden;
        precisions.push(e.score.precision().unwrap_or(0.0));
        radius_errors.extend(&e.score.radius_errors);
        let near = |found: &[Berry], c: [f64; 3], r: f64| {
            let (u, v) = (k.fx * c[0] / c[2] + k.cx, k.fy * c[1] / c[2] + k.cy);
            let radius_px = k.fx * r / c[2];
            found.iter().any(|b| {
                let (du, dv) = (f64::from(b.u) - u, f64::from(b.v) - v);
                (du * du + dv * dv).sqrt() <= radius_px / 2.0
            })
        };
        let all = BerryDetector::new().detect(&e.sim.frame, &loose);
        let above = BerryDetector::new().detect(&e.sim.frame, &unfiltered);
        for (b, _) in e
            .found
            .iter()
            .zip(&e.score.detection_matched)
            .filter(|(_, &m)| !m)
        {
            // The true berry whose sphere holds the detection's surface point, or the
            // nearest within two radii.
            let near = e
                .sim
                .truth
                .iter()
                .enumerate()
                .map(|(j, t)| {
                    let d: f64 = (0..3)
                        .map(|a| (b.centre_mm[a] - t.centre_mm[a]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    (d / t.radius_mm, j)
                })
                .filter(|(d, _)| *d <= 2.0)
                .min_by(|a, b| a.0.total_cmp(&b.0));
            false_kinds[match near {
                Some((_, j)) if e.score.matched[j] => 0,
                Some(_) => 1,
                None => 2,
            }] += 1;
        }
        for (j, t) in e.sim.truth.iter().enumerate() {
            if !t.centre_visible {
                continue;
            }
            visible += 1;
            if e.score.matched[j] {
                matched += 1;
                continue;
            }
            let stage = if !near(&all, t.centre_mm, t.radius_mm) {
                0
            } else if !near(&above, t.centre_mm, t.radius_mm) {
                1
            } else if !near(&e.found, t.centre_mm, t.radius_mm) {
                2
            } else {
                3
            };
            counts[stage] += 1;
            by_fraction.push((t.visible_fraction, stage));
            if stage == 2 {
                let c = t.centre_mm;
                let (u, v) = (k.fx * c[0] / c[2] + k.cx, k.fy * c[1] / c[2] + k.cy);
                let (kind, d) = nearest_outside(&e.sim.frame, &s, u, v);
                edge_kinds[usize::from(t.small)][kind] += 1;
                edge_dists.push(d);
            }
        }
    }
    let missed: usize = counts.iter().sum();
    println!(
        "{bunches} bunches: {visible} visible-centre berries, {matched} matched, {missed} missed; {detections} detections, {true_matches} true: pooled precision {:.3}, mean per bunch {:.3}",
        true_matches as f64 / detections.max(1) as f64,
        precisions.iter().sum::<f64>() / precisions.len().max(1) as f64
    );
    println!(
        "  radius error of the matched berries: median {:.2} mm, mean {:.2} mm",
        median(&radius_errors).unwrap_or(f64::NAN),
        radius_errors.iter().sum::<f64>() / radius_errors.len().max(1) as f64
    );
    for (name, n) in ["no peak", "persistence", "edge filter", "sizing"]
        .iter()
        .zip(counts)
    {
        println!("  {name}: {n}");
    }
    println!(
        "  false detections: {} on a berry another matched, {} on a berry none matched, {} on no berry within two radii",
        false_kinds[0], false_kinds[1], false_kinds[2]
    );
    edge_dists.sort_by(f64::total_cmp);
    println!(
        "  edge misses, normal / small berries: {} / {}; outside their nearest: no depth {}, beyond the range {}, low confidence {}, a kept hole {}; distance median {:.1} px",
        edge_kinds[0].iter().sum::<usize>(),
        edge_kinds[1].iter().sum::<usize>(),
        edge_kinds[0][0] + edge_kinds[1][0],
        edge_kinds[0][1] + edge_kinds[1][1],
        edge_kinds[0][2] + edge_kinds[1][2],
        edge_kinds[0][3] + edge_kinds[1][3],
        edge_dists.get(edge_dists.len() / 2).copied().unwrap_or(f64::NAN)
    );
    for (lo, hi) in [(0.0, 0.6), (0.6, 0.8), (0.8, 0.95), (0.95, 1.01)] {
        let mut c = [0usize; 4];
        for &(f, st) in &by_fraction {
            if f >= lo && f < hi {
                c[st] += 1;
            }
        }
        println!(
            "  seen {lo:.2}-{hi:.2}: no peak {} persistence {} edge {} sizing {}",
            c[0], c[1], c[2], c[3]
        );
    }
}

/// What the closed kept mask's nearest outside pixel to (`u`, `v`) is (0 no depth, 1
/// beyond the range, 2 low confidence, 3 a hole the closing kept), and its distance, px.
fn nearest_outside(
    f: &vinescan_protocol::capture::DepthFrame,
    s: &BerrySettings,
    u: f64,
    v: f64,
) -> (usize, f64) {
    let (w, h) = (f.intrinsics.width as i64, f.intrinsics.height as i64);
    let (u0, v0) = (u.round() as i64, v.round() as i64);
    let range = s.max_range_mm.unwrap_or(f64::INFINITY) / f.depth_unit_mm;
    let kind_at = |x: i64, y: i64| -> Option<usize> {
        if x < 0 || y < 0 || x >= w || y >= h {
            return Some(0);
        }
        let i = (y * w + x) as usize;
        let d = f.depth[i];
        if d == 0 {
            Some(0)
        } else if f64::from(d) > range {
            Some(1)
        } else if f.confidence[i] < s.min_confidence {
            Some(2)
        } else {
            None
        }
    };
    let r = s.close_px as i64;
    let dilated =
        |x: i64, y: i64| (-r..=r).any(|dy| (-r..=r).any(|dx| kind_at(x + dx, y + dy).is_none()));
    let closed = |x: i64, y: i64| {
        x >= 0
            && y >= 0
            && x < w
            && y < h
            && (-r..=r).all(|dy| (-r..=r).all(|dx| dilated(x + dx, y + dy)))
    };
    let mut best = (3, f64::INFINITY);
    for dv in -12..=12i64 {
        for du in -12..=12i64 {
            let (x, y) = (u0 + du, v0 + dv);
            if closed(x, y) {
                continue;
            }
            let dist = ((du * du + dv * dv) as f64).sqrt();
            if dist < best.1 {
                best = (kind_at(x, y).unwrap_or(3), dist);
            }
        }
    }
    best
}
