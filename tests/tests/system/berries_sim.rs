//! The berry detector on simulated bunches with exact ground truth
//! (`vinescan berries --sim-bunch`): what holds over several seeds at the lab distance
//! with the phone's ToF camera, and that painted berries give fewer peaks.
//!
//! The recommended chain (`BerrySettings::recommended`) meets the targets
//! (precision ≥ 0.95, recall ≥ 0.9 over visible centres, median radius error ≤ 1 mm)
//! on these bunches; the other tests assert that each of its options adds what
//! `docs/VALIDATION.md` says it adds, so that a regression shows, and that the step
//! cut finds the berries partly hidden behind others that the thesis's chain misses.
//! `docs/VALIDATION.md` gives the causes of what is still missed.
//!
//! Figures and the full table: `docs/VALIDATION.md`
//! (`cargo run --release -p vinescan --example berry_sweep`).

use vinescan::sim_bunch_ops::{evaluate, recommended_settings};
use vinescan_processing::berries::BerrySettings;
use vinescan_processing::berry_score::median;
use vinescan_simulator::{BunchSpec, CameraModel};

const SEEDS: u64 = 8;
/// What the detector reaches on seeds 1..=8 (measured: see the test's output), with a
/// margin.
const PRECISION: f64 = 0.9;
const RECALL: f64 = 0.65;
const RECALL_UNOCCLUDED: f64 = 0.85;
const MEDIAN_RADIUS_MM: f64 = 1.0;
/// Without the step cut the recall is lower by at least this much.
const CUT_GAIN: f64 = 0.15;
/// The mean over the same surface only (within 2 mm) raises the recall by at least
/// this much (measured on seeds 1–10: +0.08; on seeds 11–30: +0.05).
const SURFACE_GAIN: f64 = 0.03;
/// The edge filter by radius (half the berry's image radius, at most 7 px) raises the
/// recall by at least this much over the 7 px filter, both with the mean within 2 mm
/// (measured on seeds 1–10: +0.07; on seeds 11–30: +0.10).
const EDGE_FRACTION_GAIN: f64 = 0.04;
/// Counting drops with the edge filter at 0.2 of the radius raises the recall by at
/// least this much over the edge filter by radius at 0.5 (measured, pooled: seeds 1–10
/// +0.06, 11–30 +0.03, 31–60 +0.04).
const DROPS_GAIN: f64 = 0.02;
/// Spheres no bigger than their outline raise the recall by at least this much over
/// the same chain growing them as the thesis (measured, pooled over seeds 1–60:
/// 0.892 → 0.907; seeds 1–8 in this test: 0.926 → 0.943).
const OUTLINE_GAIN: f64 = 0.01;
/// Painted bunches give fewer peaks than this fraction of the unpainted ones' count.
const PAINTED_RATIO: f64 = 0.85;

struct Pooled {
    precision: f64,
    recall: f64,
    recall_unoccluded: f64,
    median_radius_error_mm: f64,
    peaks: usize,
}

/// The phone's ToF camera at 350 mm, seeds 1..=8, with the first options of the
/// recommended chain (a 3 × 3 mean, 3 mm, no sphere overlap): a step cut (`Some`,
/// mm), or none and the 2 mm threshold that then suits (`None`); then `extra` (the
/// options of later sections of docs/VALIDATION.md).
fn pooled(painted: bool, step: Option<f64>, extra: fn(&mut BerrySettings)) -> Pooled {
    let (model, distance) = (CameraModel::PhoneTof, 350.0);
    let mut s = BerrySettings {
        min_persistence_mm: if step.is_some() { 3.0 } else { 2.0 },
        max_step_mm: step,
        smooth_max_diff_mm: None,
        edge_radius_fraction: None,
        drop_off_mm: None,
        outline_drop_mm: None,
        ..recommended_settings(model, painted, distance)
    };
    extra(&mut s);
    let spec = BunchSpec {
        distance_mm: distance,
        ..BunchSpec::default()
    };
    let (mut p, mut r, mut ru, mut errors, mut peaks) = (0.0, 0.0, 0.0, Vec::new(), 0);
    for seed in 1..=SEEDS {
        let e = evaluate(seed, model, painted, &spec, &s);
        p += e.score.precision().unwrap_or(0.0);
        r += e.score.recall().unwrap_or(0.0);
        ru += e.score.recall_unoccluded().unwrap_or(0.0);
        peaks += e.found.len();
        errors.extend(e.score.radius_errors);
    }
    Pooled {
        precision: p / SEEDS as f64,
        recall: r / SEEDS as f64,
        recall_unoccluded: ru / SEEDS as f64,
        median_radius_error_mm: median(&errors).unwrap_or(f64::INFINITY),
        peaks,
    }
}

/// `better` has at least `gain` more recall than `base`, at precision ≥ [`PRECISION`]
/// and median radius error ≤ [`MEDIAN_RADIUS_MM`].
fn assert_adds_recall(better: &Pooled, base: &Pooled, gain: f64) {
    assert!(
        better.recall >= base.recall + gain,
        "recall {} against {}",
        better.recall,
        base.recall
    );
    assert!(
        better.precision >= PRECISION,
        "precision {}",
        better.precision
    );
    assert!(
        better.median_radius_error_mm <= MEDIAN_RADIUS_MM,
        "median radius error {}",
        better.median_radius_error_mm
    );
}

#[test]
fn phone_tof_at_lab_distance_counts_and_sizes_the_visible_berries() {
    let p = pooled(false, Some(1.0), |_| {});
    let uncut = pooled(false, None, |_| {});
    eprintln!(
        "phone-tof 350 mm, step 1 mm: precision {:.3}, recall {:.3} (unoccluded {:.3}), \
         median radius error {:.2} mm, {} peaks; without the cut: recall {:.3}",
        p.precision, p.recall, p.recall_unoccluded, p.median_radius_error_mm, p.peaks, uncut.recall
    );
    assert!(p.precision >= PRECISION, "precision {}", p.precision);
    assert!(p.recall >= RECALL, "recall {}", p.recall);
    assert!(
        p.recall_unoccluded >= RECALL_UNOCCLUDED,
        "unoccluded recall {}",
        p.recall_unoccluded
    );
    assert!(
        p.median_radius_error_mm <= MEDIAN_RADIUS_MM,
        "median radius error {}",
        p.median_radius_error_mm
    );
    assert!(
        p.recall >= uncut.recall + CUT_GAIN,
        "recall {} with the cut, {} without",
        p.recall,
        uncut.recall
    );
}

/// A berry partly hidden behind a nearer one keeps its peak when the mean does not
/// average the nearer berry's depth in (docs/VALIDATION.md, "The same-surface mean").
#[test]
fn the_same_surface_mean_finds_more_partly_hidden_berries() {
    let plain = pooled(false, Some(1.0), |_| {});
    let within = pooled(false, Some(1.0), |s| s.smooth_max_diff_mm = Some(2.0));
    eprintln!(
        "phone-tof 350 mm, step 1 mm: recall {:.3} with the plain mean, {:.3} with the mean \
         within 2 mm (precision {:.3}, median radius error {:.2} mm)",
        plain.recall, within.recall, within.precision, within.median_radius_error_mm
    );
    assert_adds_recall(&within, &plain, SURFACE_GAIN);
}

/// A small berry at the bunch's outline is narrower than the 7 px edge filter; asking
/// half its image radius keeps it, and precision holds (docs/VALIDATION.md, "The
/// edge filter by radius").
#[test]
fn the_edge_filter_by_radius_finds_the_small_berries_at_the_outline() {
    let fixed = pooled(false, Some(1.0), |s| s.smooth_max_diff_mm = Some(2.0));
    let by_radius = pooled(false, Some(1.0), |s| {
        s.smooth_max_diff_mm = Some(2.0);
        s.edge_radius_fraction = Some(0.5);
    });
    eprintln!(
        "phone-tof 350 mm, step 1 mm, mean within 2 mm: recall {:.3} with the 7 px edge \
         filter, {:.3} by radius (precision {:.3} / {:.3}, median radius error {:.2} mm)",
        fixed.recall,
        by_radius.recall,
        fixed.precision,
        by_radius.precision,
        by_radius.median_radius_error_mm
    );
    assert_adds_recall(&by_radius, &fixed, EDGE_FRACTION_GAIN);
}

/// Counting a peak's distance from where its own surface drops to a deeper one lets
/// the edge filter ask less of the kept region's edge (0.2 of the berry's image
/// radius): more berries at no loss of precision (docs/VALIDATION.md, "Drops of a
/// peak's surface").
#[test]
fn counting_drops_lets_the_edge_filter_ask_less() {
    let by_radius = pooled(false, Some(1.0), |s| {
        s.smooth_max_diff_mm = Some(2.0);
        s.edge_radius_fraction = Some(0.5);
    });
    let drops = pooled(false, Some(1.0), |s| {
        s.smooth_max_diff_mm = Some(2.0);
        s.edge_radius_fraction = Some(0.2);
        s.drop_off_mm = Some(5.0);
    });
    eprintln!(
        "phone-tof 350 mm, step 1 mm, mean within 2 mm: recall {:.3} by radius 0.5, {:.3} \
         by radius 0.2 with drops (precision {:.3} / {:.3}, median radius error {:.2} mm)",
        by_radius.recall,
        drops.recall,
        by_radius.precision,
        drops.precision,
        drops.median_radius_error_mm
    );
    assert_adds_recall(&drops, &by_radius, DROPS_GAIN);
    assert!(
        drops.precision >= by_radius.precision - 0.01,
        "precision {} with drops, {} without",
        drops.precision,
        by_radius.precision
    );
}

/// The targets, with the recommended chain (means over seeds 1–8; measured
/// 0.978, 0.943 and 0.61 mm: see the test's output).
#[test]
fn the_recommended_chain_meets_the_targets() {
    let r = pooled(false, Some(1.0), |s| {
        *s = recommended_settings(CameraModel::PhoneTof, false, 350.0)
    });
    eprintln!(
        "phone-tof 350 mm, the recommended chain: precision {:.3}, recall {:.3} (unoccluded \
         {:.3}), median radius error {:.2} mm",
        r.precision, r.recall, r.recall_unoccluded, r.median_radius_error_mm
    );
    assert!(r.precision >= 0.95, "precision {}", r.precision);
    assert!(r.recall >= 0.9, "recall {}", r.recall);
    assert!(
        r.median_radius_error_mm <= 1.0,
        "median radius error {}",
        r.median_radius_error_mm
    );
}

/// A small berry with no found neighbour close by grows to `r_max` as the thesis
/// grows spheres, its centre millimetres too deep to match; no bigger than its outline
/// it is found, and which peaks are berries does not change (docs/VALIDATION.md, "The
/// outline of a berry").
#[test]
fn spheres_within_their_outline_size_the_small_berries() {
    let drops = pooled(false, Some(1.0), |s| {
        s.smooth_max_diff_mm = Some(2.0);
        s.edge_radius_fraction = Some(0.2);
        s.drop_off_mm = Some(5.0);
    });
    let recommended = pooled(false, Some(1.0), |s| {
        *s = recommended_settings(CameraModel::PhoneTof, false, 350.0)
    });
    eprintln!(
        "phone-tof 350 mm, the recommended chain: recall {:.3} growing as the thesis, \
         {:.3} within the outline (precision {:.3} / {:.3}, median radius error {:.2} / \
         {:.2} mm)",
        drops.recall,
        recommended.recall,
        drops.precision,
        recommended.precision,
        drops.median_radius_error_mm,
        recommended.median_radius_error_mm
    );
    assert_adds_recall(&recommended, &drops, OUTLINE_GAIN);
    assert_eq!(recommended.peaks, drops.peaks);
    assert!(
        recommended.precision >= drops.precision,
        "precision {} within the outline, {} without",
        recommended.precision,
        drops.precision
    );
}

/// With the thesis's connectivity (no step cut), where peaks stand out only by the
/// pointed tip: the cut finds the smooth caps of painted berries too, and the
/// difference shrinks (docs/VALIDATION.md).
#[test]
fn painted_berries_give_fewer_peaks() {
    let unpainted = pooled(false, None, |_| {});
    let painted = pooled(true, None, |_| {});
    eprintln!(
        "peaks: unpainted {}, painted {}",
        unpainted.peaks, painted.peaks
    );
    assert!(
        (painted.peaks as f64) < PAINTED_RATIO * unpainted.peaks as f64,
        "painted {} vs unpainted {}",
        painted.peaks,
        unpainted.peaks
    );
}
