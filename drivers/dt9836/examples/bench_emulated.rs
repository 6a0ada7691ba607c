//! Throughput of the emulated acquisition path: the driver, the USB seam and the board
//! emulator (which synthesises each record like the simulated DAQ), 12 × 4500 samples
//! per recording at 225 kHz. `cargo run --release -p vinescan-dt9836 --example
//! bench_emulated`. Prints the A/D data rate in MB/s and as a multiple of real time
//! (12 channels × 225 kHz × 2 bytes = 5.4 MB/s), the median of several runs.

use std::sync::{Arc, Mutex};
use std::time::Instant;
use vinescan_drivers::{AcquisitionSetup, Daq};
use vinescan_dt9836::{Dt9836Config, Dt9836Daq};
use vinescan_protocol::config::Config;
use vinescan_simulator::{Dt9836Emulator, Dt9836EmulatorConfig, SimClock, World};

const REAL_TIME_MB_S: f64 = 12.0 * 225_000.0 * 2.0 / 1e6;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(async {
        let mut cfg = Config::with_rig("bench");
        cfg.sim.time_scale = 0.0;
        let clock = Arc::new(SimClock::starting_now(0.0));
        let world = Arc::new(Mutex::new(World::new(
            &cfg.sim.world,
            1,
            vinescan_drivers::Clock::now(clock.as_ref()),
        )));
        let emulator = Dt9836Emulator::new(
            Dt9836EmulatorConfig {
                firmware_loaded: true,
                ..Default::default()
            },
            world,
            clock.clone(),
            1,
        )?;
        let mut daq = Dt9836Daq::new(Dt9836Config::default(), emulator.bus(), clock);
        daq.open().await?;
        let a = &cfg.acquisition;
        daq.configure(&AcquisitionSetup::from_config(a)).await?;
        daq.load_waveform(&a.chirp.to_waveform(a.dac_channels, a.dac_volts_per_count()))
            .await?;
        const N: usize = 100;
        let bytes_per = (a.adc_channels * a.samples_per_channel * 2) as f64;
        let mut rates = Vec::new();
        for _ in 0..7 {
            let t = Instant::now();
            for _ in 0..N {
                let f = daq.acquire().await?;
                std::hint::black_box(f.samples.len());
            }
            rates.push(bytes_per * N as f64 / t.elapsed().as_secs_f64() / 1e6);
        }
        rates.sort_by(f64::total_cmp);
        let median = rates[rates.len() / 2];
        println!(
            "emulated acquisition ({} ch × {} samples): median {median:.1} MB/s = {:.1}× real time \
             ({REAL_TIME_MB_S} MB/s); min {:.1}, max {:.1} MB/s over 7 runs of {N}",
            a.adc_channels,
            a.samples_per_channel,
            median / REAL_TIME_MB_S,
            rates[0],
            rates[rates.len() - 1]
        );
        Ok::<(), Box<dyn std::error::Error>>(())
    })
}
