//! Bench: depth-map peaks (0-dimensional persistence) on a 640 × 480 frame, and
//! sphere growing for 150 berries.
//!
//! `cargo run --release -p vinescan-processing --example bench_peaks`
//!
//! The frame: a background at 600 mm and 150 berries (spheres of 6–10 mm radius at
//! about 350 mm, seen through an ideal 640 × 480 camera with a 58.5° field of view),
//! each with a pointed tip like a ToF camera's; one thread; the finder's buffers are
//! reused as on a live stream. Prints the median and worst time of 50 runs and the
//! peaks found above 3 mm of persistence; then grows spheres for 150 surface points of
//! a bunch (a 70 mm ball of berries about 16 mm apart at 350 mm), median of 20 runs;
//! and the whole `BerryDetector::detect` chain on the frame, median of 30 runs: the
//! thesis's raw map, with a 3 × 3 mean, with the mean and a 1 mm step cut, and the
//! same with a range mask at 450 mm that leaves only the berries' pixels; and the last
//! two with white noise of 1 mm RMS on the depth, and the last of them with the mean
//! within 2 mm of the centre pixel.

use std::time::{Duration, Instant};
use vinescan_processing::berries::{BerryDetector, BerrySettings};
use vinescan_processing::berry_sizing::{grow_spheres, Growing};
use vinescan_processing::depth_peaks::PeakFinder;
use vinescan_protocol::capture::{DepthFrame, Distortion, Extrinsics, Intrinsics};
use vinescan_protocol::time::Timestamp;

/// Uniform numbers in [0, 1) from `seed` (xorshift64).
fn uniforms(mut seed: u64) -> impl FnMut() -> f64 {
    move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn frame() -> Vec<u16> {
    let (w, h) = (640usize, 480usize);
    let f = 320.0 / (58.5f64.to_radians() / 2.0).tan();
    let mut depth = vec![600u16; w * h];
    let mut next = uniforms(0x2545_f491_4f6c_dd1d);
    for _ in 0..150 {
        let (x, y) = ((next() - 0.5) * 300.0, (next() - 0.5) * 220.0);
        let z = 340.0 + 30.0 * next();
        let r = 6.0 + 4.0 * next();
        let (cu, cv, pr) = (320.0 + f * x / z, 240.0 + f * y / z, f * r / z);
        let (u0, u1) = ((cu - pr).max(0.0) as usize, ((cu + pr) as usize).min(w - 1));
        let (v0, v1) = ((cv - pr).max(0.0) as usize, ((cv + pr) as usize).min(h - 1));
        for v in v0..=v1 {
            for u in u0..=u1 {
                let d2 = ((u as f64 - cu).powi(2) + (v as f64 - cv).powi(2)) / (pr * pr);
                if d2 < 1.0 {
                    // The sphere's surface plus a ToF-like pointed tip at the centre.
                    let surface = z - r * (1.0 - d2).sqrt();
                    let tip = 3.0 * (1.0 - d2.sqrt());
                    let i = v * w + u;
                    depth[i] = depth[i].min((surface - tip).round() as u16);
                }
            }
        }
    }
    depth
}

fn main() {
    let depth = frame();
    let mut finder = PeakFinder::new();
    let mut times = Vec::new();
    let mut found = 0;
    for _ in 0..50 {
        let t = Instant::now();
        found = finder.find_peaks(&depth, None, 640, 480, 3, None).len();
        times.push(t.elapsed());
    }
    times.sort_unstable();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    println!(
        "depth peaks, 640x480, 150 berries: median {:.2} ms, min {:.2} ms, max {:.2} ms, {found} peaks with persistence >= 3 mm",
        ms(times[times.len() / 2]),
        ms(times[0]),
        ms(times[times.len() - 1])
    );
    // The whole chain of BerryDetector::detect on the same frame (confidence mask,
    // peaks, closing, edge distance, back-projection, sphere growing), raw and after
    // the 3 × 3 masked mean.
    let frame = DepthFrame {
        acquired_at: Timestamp(0),
        intrinsics: Intrinsics::from_fov(640, 480, 58.5, 46.6),
        distortion: Distortion::None,
        confidence: vec![255; depth.len()],
        depth: depth.clone(),
        depth_unit_mm: 1.0,
        color: None,
        ir: None,
        depth_to_color: Extrinsics::IDENTITY,
    };
    // The same frame with white noise of 1 mm RMS, as the simulator's ToF models give
    // at lab distances: many more local minima than the clean frame.
    let mut noisy = frame.clone();
    let mut uniform = uniforms(0x9e37_79b9_7f4a_7c15);
    for d in &mut noisy.depth {
        // Sum of three uniforms: variance 3/12, scaled to 1 mm RMS.
        let n = (uniform() + uniform() + uniform() - 1.5) * 2.0;
        *d = (f64::from(*d) + n).round().max(1.0) as u16;
    }
    let mut detector = BerryDetector::new();
    let cases = [
        (0u32, None, None),
        (1, None, None),
        (1, Some(1.0), None),
        // The range mask cuts the background, as at the lab: the berries' pixels only.
        (1, Some(1.0), Some(450.0)),
    ];
    for (noise, smooth_px, max_step_mm, max_range_mm) in
        cases.iter().map(|&(a, b, c)| ("clean", a, b, c)).chain([
            ("noise 1 mm", 1, Some(1.0), None),
            ("noise 1 mm", 1, Some(1.0), Some(450.0)),
            ("noise 1 mm, mean within 2 mm", 1, Some(1.0), Some(450.0)),
        ])
    {
        let input = if noise == "clean" { &frame } else { &noisy };
        let smooth_max_diff_mm = noise.contains("within").then_some(2.0);
        let s = BerrySettings {
            smooth_px,
            max_step_mm,
            max_range_mm,
            smooth_max_diff_mm,
            ..BerrySettings::default()
        };
        let mut times = Vec::new();
        let mut n = 0;
        for _ in 0..30 {
            let t = Instant::now();
            n = detector.detect(input, &s).len();
            times.push(t.elapsed());
        }
        times.sort_unstable();
        println!(
            "berry detection (whole chain, {noise}, smooth_px {smooth_px}, max_step_mm {max_step_mm:?}, max_range_mm {max_range_mm:?}), 640x480: median {:.2} ms, min {:.2} ms, max {:.2} ms, {n} berries",
            ms(times[times.len() / 2]),
            ms(times[0]),
            ms(times[times.len() - 1])
        );
    }
    // 150 surface points on a jittered lattice 16 mm apart, the bunch's front half.
    let mut surface = Vec::new();
    'fill: for a in -4i32..=4 {
        for b in -4i32..=4 {
            for c in 0..3i32 {
                if surface.len() == 150 {
                    break 'fill;
                }
                let j = f64::from((a * 7 + b * 13 + c * 5).rem_euclid(5)) - 2.0;
                surface.push([
                    16.0 * f64::from(a) + j,
                    16.0 * f64::from(b) - j,
                    350.0 + 16.0 * f64::from(c),
                ]);
            }
        }
    }
    let mut grow = Vec::new();
    let mut mean_r = 0.0;
    for _ in 0..20 {
        let t = Instant::now();
        let s = grow_spheres(&surface, &Growing::default());
        grow.push(t.elapsed());
        mean_r = s.iter().map(|b| b.r).sum::<f64>() / s.len() as f64;
    }
    grow.sort_unstable();
    println!(
        "sphere growing, {} berries: median {:.2} ms, min {:.2} ms, max {:.2} ms, mean radius {mean_r:.2} mm",
        surface.len(),
        ms(grow[grow.len() / 2]),
        ms(grow[0]),
        ms(grow[grow.len() - 1])
    );
}
