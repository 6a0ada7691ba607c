//! Bench: the OpenNI2 driver's own cost per frame, on Debian's `Dummy` device.
//!
//! `cargo run --release -p vinescan-openni2 --example bench_openni2 [-- FRAMES]`
//!
//! Prints, over FRAMES captures (default 200) after 5 of warm-up:
//! - the driver's delivery time: from OpenNI2 saying the depth frame is ready to the
//!   `DepthFrame` returned (reading, converting, the hop to the async side): what the
//!   driver adds beyond the device's own frame period;
//! - the whole capture, which waits by design for a frame exposed after the call (one to
//!   two frame periods, `assumptions`).

use std::sync::Arc;
use std::time::{Duration, Instant};
use vinescan_drivers::{DepthCamera, SystemClock};
use vinescan_openni2::{Openni2Camera, Openni2Config};
use vinescan_protocol::config::CameraConfig;

fn quantile(v: &mut [Duration], q: f64) -> Duration {
    v.sort_unstable();
    let i = ((v.len() as f64 - 1.0) * q).round() as usize;
    v.get(i).copied().unwrap_or_default()
}

fn ms(d: Duration) -> String {
    format!("{:.3} ms", d.as_secs_f64() * 1e3)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let frames: usize = match std::env::args().nth(1) {
        Some(a) => a.parse()?,
        None => 200,
    };
    let common = CameraConfig {
        width: 320,
        height: 240,
        color: false,
        ..CameraConfig::default()
    };
    let cfg = Openni2Config {
        uri: Some("Dummy".into()),
        ..Openni2Config::default()
    };
    let mut cam = Openni2Camera::new(common, cfg, Arc::new(SystemClock::new()));
    let rt = tokio::runtime::Runtime::new()?;
    let (mut delivery, mut whole) = rt.block_on(async {
        cam.open().await?;
        for _ in 0..5 {
            cam.capture().await?;
        }
        let mut delivery = Vec::with_capacity(frames);
        let mut whole = Vec::with_capacity(frames);
        for _ in 0..frames {
            let t = Instant::now();
            cam.capture().await?;
            whole.push(t.elapsed());
            if let Some(d) = cam.last_delivery() {
                delivery.push(d);
            }
        }
        cam.close().await;
        Ok::<_, vinescan_drivers::DeviceError>((delivery, whole))
    })?;
    println!("openni2 Dummy 320x240 at 30 fps, {frames} captures (frame period 33.333 ms)");
    println!(
        "delivery (frame ready -> DepthFrame returned): median {}, p90 {}, p99 {}, max {}",
        ms(quantile(&mut delivery, 0.5)),
        ms(quantile(&mut delivery, 0.9)),
        ms(quantile(&mut delivery, 0.99)),
        ms(quantile(&mut delivery, 1.0))
    );
    println!(
        "whole capture (call -> frame, waits for a frame exposed after the call): median {}, min {}, max {}",
        ms(quantile(&mut whole, 0.5)),
        ms(quantile(&mut whole, 0.0)),
        ms(quantile(&mut whole, 1.0))
    );
    Ok(())
}
