//! The berry detector on simulated bunches with exact ground truth
//! (`vinescan berries --sim-bunch`): what holds over several seeds at the lab distance
//! with the phone's ToF camera, and that painted berries give fewer peaks.
//!
//! The targets (precision ≥ 0.95, recall ≥ 0.9 over visible centres, median
//! radius error ≤ 1 mm) are not all met: these tests assert what the detector does reach
//! (with a 3 × 3 masked mean before the peak search, a 2 mm persistence threshold and
//! no sphere overlap allowed),
//! so that a regression shows; `docs/VALIDATION.md` gives the causes.
//!
//! Figures and the full table: `docs/VALIDATION.md`
//! (`cargo run --release -p vinescan --example berry_sweep`).

use vinescan::sim_bunch_ops::{default_bias_and_range, evaluate};
use vinescan_processing::berries::BerrySettings;
use vinescan_processing::berry_score::median;
use vinescan_simulator::{BunchSpec, CameraModel};

const SEEDS: u64 = 8;
/// What the detector reaches on seeds 1..=8 (measured: see the test's output), with a
/// margin.
const PRECISION: f64 = 0.9;
const RECALL: f64 = 0.35;
const MEDIAN_RADIUS_MM: f64 = 1.2;
/// Painted bunches give fewer peaks than this fraction of the unpainted ones' count.
const PAINTED_RATIO: f64 = 0.85;

struct Pooled {
    precision: f64,
    recall: f64,
    median_radius_error_mm: f64,
    peaks: usize,
}

fn pooled(model: CameraModel, painted: bool, distance: f64) -> Pooled {
    let (bias, range) = default_bias_and_range(model, painted, distance);
    let mut s = BerrySettings {
        max_range_mm: Some(range),
        berry_bias_mm: bias,
        smooth_px: 1,
        min_persistence_mm: 2.0,
        ..BerrySettings::default()
    };
    // The simulated berries are rigid spheres that touch: no overlap is right for them
    // (the thesis's 0.5 is for squashed Chardonnay).
    s.growing.overlap_allowed = 0.0;
    let spec = BunchSpec {
        distance_mm: distance,
        ..BunchSpec::default()
    };
    let (mut p, mut r, mut errors, mut peaks) = (0.0, 0.0, Vec::new(), 0);
    for seed in 1..=SEEDS {
        let e = evaluate(seed, model, painted, &spec, &s);
        p += e.score.precision().unwrap_or(0.0);
        r += e.score.recall().unwrap_or(0.0);
        peaks += e.found.len();
        errors.extend(e.score.radius_errors);
    }
    Pooled {
        precision: p / SEEDS as f64,
        recall: r / SEEDS as f64,
        median_radius_error_mm: median(&errors).unwrap_or(f64::INFINITY),
        peaks,
    }
}

#[test]
fn phone_tof_at_lab_distance_counts_and_sizes_the_visible_berries() {
    let p = pooled(CameraModel::PhoneTof, false, 350.0);
    eprintln!(
        "phone-tof 350 mm: precision {:.3}, recall {:.3}, median radius error {:.2} mm, {} peaks",
        p.precision, p.recall, p.median_radius_error_mm, p.peaks
    );
    assert!(p.precision >= PRECISION, "precision {}", p.precision);
    assert!(p.recall >= RECALL, "recall {}", p.recall);
    assert!(
        p.median_radius_error_mm <= MEDIAN_RADIUS_MM,
        "median radius error {}",
        p.median_radius_error_mm
    );
}

#[test]
fn painted_berries_give_fewer_peaks() {
    let unpainted = pooled(CameraModel::PhoneTof, false, 350.0);
    let painted = pooled(CameraModel::PhoneTof, true, 350.0);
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
