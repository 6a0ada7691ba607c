//! Mean wall-clock cost of the simulator's hot calls, at time scale 0:
//! `cargo run --release -p vinescan-simulator --example bench_sim [acquisitions] [captures]
//! [array|simple]` (the echo model, default the config's: array).
//!
//! Not a test: timings depend on the machine. The default scan makes 216 × 20 = 4320
//! acquisitions per phase, so each millisecond of `acquire` costs 4.3 s of the scan.

use std::time::Instant;
use vinescan_drivers::{AcquisitionSetup, Daq, DepthCamera, Fan, Gantry};
use vinescan_protocol::capture::Position;
use vinescan_protocol::config::*;
use vinescan_simulator::SimRig;

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let n_acq: u32 = args.next().map(|a| a.parse()).transpose()?.unwrap_or(2000);
    let n_cap: u32 = args.next().map(|a| a.parse()).transpose()?.unwrap_or(200);
    let mut cfg = Config::with_rig("bench");
    cfg.sim.time_scale = 0.0;
    match args.next().as_deref() {
        Some("simple") => cfg.sim.world.echo_model = EchoModelKind::Simple,
        Some("array") => cfg.sim.world.echo_model = EchoModelKind::Array,
        Some(other) => return Err(format!("unknown echo model `{other}`").into()),
        None => {}
    }
    println!("echo model: {:?}", cfg.sim.world.echo_model);
    let mut rig = SimRig::from_config(&cfg)?;
    rig.daq
        .configure(&AcquisitionSetup::from_config(&cfg.acquisition))
        .await?;
    let w = cfg.acquisition.chirp.to_waveform(
        cfg.acquisition.dac_channels,
        cfg.acquisition.dac_volts_per_count(),
    );
    rig.daq.load_waveform(&w).await?;
    let centre = Position::new(
        cfg.sim.world.gantry_centre_x_mm,
        cfg.sim.world.gantry_centre_y_mm,
    );
    rig.gantry.move_to(centre, 3000.0).await?;

    for fan in [false, true] {
        rig.fan.set_running(fan).await?;
        // Same point: berries cached after the first call (as within one scan point).
        let t = Instant::now();
        let mut check = 0i64;
        for _ in 0..n_acq {
            let f = rig.daq.acquire().await?;
            check += i64::from(f.samples[1000]);
        }
        let same = t.elapsed().as_secs_f64() / f64::from(n_acq) * 1e3;
        // A new gantry point every 20 acquisitions (the default scan), cache rebuilt.
        let t = Instant::now();
        for i in 0..n_acq {
            if i % 20 == 0 {
                let k = f64::from(i / 20 % 24);
                rig.gantry
                    .move_to(
                        Position::new(centre.x_mm - 230.0 + 20.0 * k, centre.y_mm),
                        3000.0,
                    )
                    .await?;
            }
            let f = rig.daq.acquire().await?;
            check += i64::from(f.samples[2000]);
        }
        let moving = t.elapsed().as_secs_f64() / f64::from(n_acq) * 1e3;
        println!(
            "acquire (fan {}): {same:.3} ms/call at one point, {moving:.3} ms/call moving every 20 calls (n = {n_acq}, checksum {check})",
            if fan { "on " } else { "off" }
        );
        rig.gantry.move_to(centre, 3000.0).await?;
    }

    let t = Instant::now();
    let mut hits = 0usize;
    for _ in 0..n_cap {
        let f = rig.camera.capture().await?;
        hits += f.depth.iter().filter(|z| **z > 0).count();
    }
    let cap = t.elapsed().as_secs_f64() / f64::from(n_cap) * 1e3;
    println!(
        "capture: {cap:.3} ms/call (n = {n_cap}, {} depth pixels per frame)",
        hits / n_cap.max(1) as usize
    );
    Ok(())
}
