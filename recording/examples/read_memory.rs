//! Reads a recording's acoustic recordings with [`ScanFile`] (everything decoded in
//! memory) or [`ScanStream`] (point by point), to compare their peak memory:
//!
//! ```text
//! /usr/bin/time -v cargo run --release -p vinescan-recording --example read_memory -- FILE.mcap whole
//! /usr/bin/time -v cargo run --release -p vinescan-recording --example read_memory -- FILE.mcap stream
//! ```
//!
//! Prints the points and recordings read and the seconds taken.

use std::time::Instant;
use vinescan_recording::{ScanFile, ScanStream};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let (Some(path), Some(how)) = (args.next(), args.next()) else {
        return Err("usage: read_memory FILE.mcap whole|stream".into());
    };
    let started = Instant::now();
    let (points, recordings) = match how.as_str() {
        "whole" => {
            let f = ScanFile::open(&path)?;
            (f.points().len(), f.recordings().count())
        }
        "stream" => {
            let mut s = ScanStream::open(&path)?;
            let mut n = (0, 0);
            for p in s.points() {
                n.0 += 1;
                n.1 += p?.recordings.len();
            }
            n
        }
        other => return Err(format!("`{other}`: expected whole or stream").into()),
    };
    println!(
        "{how}: {points} points, {recordings} recordings in {:.2} s",
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
