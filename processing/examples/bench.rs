//! Benchmark: a synthetic full default scan (216 points × 20 recordings × 12 × 4500 i16)
//! through [`PointProcessor`], all 89 depths, mean and variance.
//!
//! `cargo run --release -p vinescan-processing --example bench [-- MODE [METHOD [THREADS]]]`
//! with MODE `far | near | near-tx` (default `near-tx`), METHOD `correlated | thesis`
//! (default `correlated`), THREADS the worker threads (default 2: the points are
//! independent, each worker has its own processor).
//!
//! Measured 2026-12-15 on the shared 2-core machine (load 2–3 from other builds):
//! near-tx + correlated variance 0.56–0.77 s on 2 threads, 0.76–1.09 s on 1
//! (3.4–5 ms per point single-threaded); near-tx + thesis variance 0.58 s (2 threads);
//! near 0.41 s; far 0.08 s (2 threads), 0.12 s (1; 0.55 ms per point).

use std::time::Instant;
use vinescan_processing::{transmit_reference, PointProcessor, PointSignals};
use vinescan_protocol::config::{ProcessingConfig, ProcessingMode, VarianceMethod};
use vinescan_protocol::waveform::Chirp;

const FS: f64 = 225_000.0;
const N: usize = 4500;
const CH: usize = 12;
const RECORDINGS: usize = 20;
const POINTS: usize = 216;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mode = args
        .first()
        .and_then(|m| ProcessingMode::parse(m))
        .unwrap_or(ProcessingMode::NearTx);
    let method = match args.get(1).map(String::as_str) {
        Some("thesis") => VarianceMethod::Thesis,
        _ => VarianceMethod::Correlated,
    };
    let threads: usize = args.get(2).and_then(|t| t.parse().ok()).unwrap_or(2).max(1);
    let cfg = ProcessingConfig {
        mode,
        variance_method: method,
        ..ProcessingConfig::default()
    };
    // Synthetic recordings: pseudo-random noise plus an echo-like tone burst, distinct
    // per recording (a cheap LCG; content does not change the cost).
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((state >> 48) as i16) / 8
    };
    let recordings: Vec<Vec<i16>> = (0..RECORDINGS * 4)
        .map(|_| (0..CH * N).map(|_| next()).collect())
        .collect();
    let h = transmit_reference(
        &Chirp::default().to_waveform(1, 10.0 / 32768.0),
        FS,
        cfg.notch,
    );
    let per_thread = POINTS.div_ceil(threads);
    let t0 = Instant::now();
    let per_point: Vec<f64> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let (cfg, h, recordings) = (&cfg, h.clone(), &recordings);
                s.spawn(move || {
                    let mut p = PointProcessor::new(cfg, FS, CH, N, h).expect("processor");
                    let mut times = Vec::new();
                    for point in (t * per_thread)..((t + 1) * per_thread).min(POINTS) {
                        // Rotate through the synthetic recordings.
                        let refs: Vec<&[i16]> = (0..RECORDINGS)
                            .map(|r| recordings[(point + r) % recordings.len()].as_slice())
                            .collect();
                        let sig = PointSignals {
                            sample_rate_hz: FS,
                            channel_count: CH,
                            samples_per_channel: N,
                            volts_per_count: 10.0 / 32768.0,
                            temperature_c: 22.0,
                            recordings: &refs,
                        };
                        let t = Instant::now();
                        let out = p.process(&sig).expect("process");
                        std::hint::black_box(out);
                        times.push(t.elapsed().as_secs_f64());
                    }
                    times
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("worker"))
            .collect()
    });
    let total = t0.elapsed().as_secs_f64();
    let mut sorted = per_point.clone();
    sorted.sort_by(f64::total_cmp);
    let mean = per_point.iter().sum::<f64>() / per_point.len() as f64;
    println!(
        "mode {} variance {} threads {threads}: {POINTS} points × {RECORDINGS} recordings × \
         {CH} × {N}: total {:.3} s, per point mean {:.2} ms, median {:.2} ms, max {:.2} ms",
        mode.name(),
        method.name(),
        total,
        mean * 1e3,
        sorted[sorted.len() / 2] * 1e3,
        sorted[sorted.len() - 1] * 1e3
    );
}
