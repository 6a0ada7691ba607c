//! Throughput of the A/D stream decode alone: `cargo run --release -p vinescan-dt9836
//! --example bench_stream`. Decodes 12-channel records of 4500 scans (one recording
//! of the default setup) fed in 64 KiB transfers, as the driver reads them, and prints
//! the median of several runs in GB/s of stream bytes.

use std::time::Instant;
use vinescan_dt9836::stream::Deinterleaver;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    const CHANNELS: usize = 12;
    const SCANS: usize = 4500;
    const RECORDS: usize = 200;
    let bytes: Vec<u8> = (0..CHANNELS * SCANS * 2)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    let mut rates = Vec::new();
    let mut checksum = 0i64;
    for _ in 0..9 {
        let t = Instant::now();
        for _ in 0..RECORDS {
            let mut d = Deinterleaver::new(CHANNELS)?;
            d.reserve(SCANS);
            for chunk in bytes.chunks(64 * 1024) {
                d.push(chunk);
            }
            let runs = d.finish()?;
            checksum += i64::from(runs[CHANNELS - 1][SCANS - 1]);
        }
        let s = t.elapsed().as_secs_f64();
        rates.push((bytes.len() * RECORDS) as f64 / s / 1e9);
    }
    rates.sort_by(f64::total_cmp);
    println!(
        "A/D stream decode: median {:.2} GB/s (min {:.2}, max {:.2}) over 9 runs of {} records of {} × {} samples (checksum {checksum})",
        rates[rates.len() / 2],
        rates[0],
        rates[rates.len() - 1],
        RECORDS,
        CHANNELS,
        SCANS
    );
    Ok(())
}
