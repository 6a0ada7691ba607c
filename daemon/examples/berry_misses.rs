//! Why visible-centre berries are missed: for each simulated bunch (phone-tof, 350 mm;
//! the chain 3 × 3 mean, 3 mm, step 1 mm, overlap 0, with the plain mean and with the
//! mean within 2 mm of the centre pixel), every berry whose centre is visible and that
//! the detector did not match is put in the first stage of the chain that lost it:
//!
//! - **no peak**: no depth peak of persistence ≥ 0.3 mm within half the berry's image
//!   radius of its centre's pixel (the search without edge filter and threshold);
//! - **persistence**: there is one, but below the threshold;
//! - **edge filter**: one above the threshold, removed by the 7 px edge filter;
//! - **sizing**: one that survives the filters, whose sphere's centre lands more than
//!   the true radius from the true centre (or that another berry's match took).
//!
//! `cargo run --release -p vinescan --example berry_misses [SEEDS] [FIRST]`
//!
//! Precision is printed pooled (true detections over all detections) and as the mean
//! over bunches (as `berry_sweep` and the thesis average it).

use vinescan::sim_bunch_ops::{default_bias_and_range, evaluate};
use vinescan_processing::berries::{Berry, BerryDetector, BerrySettings};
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
    let (berry_bias_mm, range) = default_bias_and_range(model, false, 350.0);
    let mut s = BerrySettings {
        max_range_mm: Some(range),
        berry_bias_mm,
        smooth_px: 1,
        min_persistence_mm: 3.0,
        max_step_mm: Some(1.0),
        ..BerrySettings::default()
    };
    s.growing.overlap_allowed = 0.0;
    for diff in [None, Some(2.0)] {
        let s = BerrySettings {
            smooth_max_diff_mm: diff,
            ..s
        };
        println!(
            "mean within: {}",
            diff.map_or("every kept pixel".into(), |d: f64| format!("{d} mm"))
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
    let bunches = seeds.end - seeds.start;
    for seed in seeds {
        let e = evaluate(seed, model, false, &spec, &s);
        let k = e.sim.frame.intrinsics;
        detections += e.score.detections;
        true_matches += e.score.matched_visible + e.score.matched_hidden;
        precisions.push(e.score.precision().unwrap_or(0.0));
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
        }
    }
    let missed: usize = counts.iter().sum();
    println!(
        "{bunches} bunches: {visible} visible-centre berries, {matched} matched, {missed} missed; {detections} detections, {true_matches} true: pooled precision {:.3}, mean per bunch {:.3}",
        true_matches as f64 / detections.max(1) as f64,
        precisions.iter().sum::<f64>() / precisions.len().max(1) as f64
    );
    for (name, n) in ["no peak", "persistence", "edge filter", "sizing"]
        .iter()
        .zip(counts)
    {
        println!("  {name}: {n}");
    }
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
