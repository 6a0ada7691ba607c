//! Bench: the berry detector on simulated phone-ToF frames (640 × 480, bunches at
//! 350 mm, seeds 1..=SEEDS, default 10), one thread, the detector's buffers reused as on
//! a live stream.
//!
//! `cargo run --release -p vinescan --example bench_berries [SEEDS] [RUNS]`
//!
//! Each frame is rendered once, then `BerryDetector::detect` is timed RUNS times
//! (default 20) per frame for each chain: the thesis's (raw map, 3 mm, 7 px edge filter),
//! the base recommended one (3 × 3 mean, 3 mm, step 1 mm, overlap 0), and that with the
//! mean within 2 mm, the edge filter at 0.2 of the radius and drops over 5 mm counted,
//! the full chain of `docs/VALIDATION.md`. Prints the median and the worst of all the timings of a chain, and the
//! berries found per frame. The target: under 10 ms a frame on one core.

use std::time::{Duration, Instant};
use vinescan::sim_bunch_ops::{default_bias_and_range, recommended_settings, render};
use vinescan_processing::berries::{BerryDetector, BerrySettings};
use vinescan_simulator::{BunchSpec, CameraModel};

fn main() {
    let arg = |i: usize, default: u64| {
        std::env::args()
            .nth(i)
            .and_then(|s| s.parse().ok())
            .unwrap_or(default)
            .max(1)
    };
    let (seeds, runs) = (arg(1, 10), arg(2, 20));
    let model = CameraModel::PhoneTof;
    let spec = BunchSpec {
        distance_mm: 350.0,
        ..BunchSpec::default()
    };
    let frames: Vec<_> = (1..=seeds)
        .map(|seed| render(seed, model, false, &spec).frame)
        .collect();
    let (berry_bias_mm, range) = default_bias_and_range(model, false, 350.0);
    let thesis = BerrySettings {
        max_range_mm: Some(range),
        berry_bias_mm,
        ..BerrySettings::default()
    };
    let mut base = BerrySettings {
        smooth_px: 1,
        max_step_mm: Some(1.0),
        ..thesis
    };
    base.growing.overlap_allowed = 0.0;
    let recommended = recommended_settings(model, false, 350.0);
    let full = BerrySettings {
        outline_drop_mm: None,
        ..recommended
    };
    println!(
        "berry detection, phone-tof 640x480 at 350 mm, {seeds} frames x {runs} runs, one thread"
    );
    for (name, s) in [
        ("thesis chain (raw map, 3 mm, 7 px)", thesis),
        ("3 x 3 mean, 3 mm, step 1 mm, overlap 0", base),
        (
            "the same, mean within 2 mm, edge 0.2 r_px, drops over 5 mm",
            full,
        ),
        (
            "the recommended chain: the same, spheres within their outline",
            recommended,
        ),
    ] {
        let mut detector = BerryDetector::new();
        let mut times: Vec<Duration> = Vec::new();
        for f in &frames {
            for _ in 0..runs {
                let t = Instant::now();
                let n = detector.detect(f, &s).len();
                times.push(t.elapsed());
                std::hint::black_box(n);
            }
        }
        times.sort_unstable();
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        let per_frame: usize = frames.iter().map(|f| detector.detect(f, &s).len()).sum();
        println!(
            "{name}: median {:.2} ms, min {:.2} ms, max {:.2} ms; {:.1} berries a frame",
            ms(times[times.len() / 2]),
            ms(times[0]),
            ms(times[times.len() - 1]),
            per_frame as f64 / frames.len() as f64
        );
    }
}
