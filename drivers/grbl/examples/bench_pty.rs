//! Benchmark of the GRBL driver against the emulator over a real pseudo-terminal:
//! command round trips (`?` status, and a G-code line with its `ok`), and the status
//! rate during a move with status round trips running alongside.
//!
//! `cargo run --release -p vinescan-grbl --example bench_pty`

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use vinescan_drivers::Gantry;
use vinescan_grbl::{GrblConfig, GrblGantry};
use vinescan_protocol::capture::Position;
use vinescan_protocol::config::WorldConfig;
use vinescan_simulator::{GrblEmulator, GrblEmulatorConfig, SharedWorld, SimClock, World};

fn percentile(v: &mut [Duration], p: f64) -> Duration {
    v.sort();
    let i = ((v.len() as f64 - 1.0) * p).round() as usize;
    v[i]
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = tempfile::tempdir()?;
    let pty = dir.path().join("grbl");
    let clock = Arc::new(SimClock::starting_now(1.0));
    let world: SharedWorld = Arc::new(Mutex::new(World::new(
        &WorldConfig::default(),
        1,
        vinescan_drivers::Clock::now(clock.as_ref()),
    )));
    let mut e = GrblEmulatorConfig::new(&pty);
    e.homing_seek_mm_min = 100_000.0;
    e.max_rate_mm_min = [100_000.0; 2];
    let _emulator = GrblEmulator::start(&e, world, clock)?;
    // One G-code line and its `ok` through the driver's link (the streaming layer
    // under the gantry), 1000 times.
    let n = 1000;
    {
        let (link, _events) = vinescan_grbl::link::Link::open(&pty.display().to_string(), 115_200)?;
        link.realtime(vinescan_grbl::link::realtime::RESET)?;
        tokio::time::sleep(Duration::from_millis(200)).await;
        let mut one = Vec::with_capacity(n);
        for _ in 0..n {
            let t = Instant::now();
            link.send("G21").await?;
            one.push(t.elapsed());
        }
        println!(
            "round trip one line `G21` → ok:  median {:.3} ms, p99 {:.3} ms ({n} lines)",
            ms(percentile(&mut one, 0.5)),
            ms(percentile(&mut one, 0.99))
        );
        link.close(Duration::from_secs(2)).await;
    }
    let mut c = GrblConfig::new(&pty);
    c.origin_mm = e.origin_mm;
    let g = GrblGantry::new(c.clone());
    g.open().await?;
    g.home().await?;

    let mut status = Vec::with_capacity(n);
    for _ in 0..n {
        let t = Instant::now();
        g.status().await?;
        status.push(t.elapsed());
    }
    let mut line = Vec::with_capacity(n);
    for i in 0..n {
        let t = Instant::now();
        g.set_work_offset(Position::new(f64::from(i as u32 % 7), 0.0))
            .await?;
        line.push(t.elapsed());
    }
    println!(
        "round trip `?` → status report: median {:.3} ms, p99 {:.3} ms ({n} calls)",
        ms(percentile(&mut status, 0.5)),
        ms(percentile(&mut status, 0.99))
    );
    println!(
        "set_work_offset (G10, then `$#` read back: two lines): median {:.3} ms, p99 {:.3} ms ({n} calls)",
        ms(percentile(&mut line, 0.5)),
        ms(percentile(&mut line, 0.99))
    );

    // Real-time moves of 600 mm at 6000 mm/min (about 6 s each, one way and back):
    // first the driver's own polling alone, then with `?` round trips asked alongside.
    for (target, alongside) in [(800.0, false), (200.0, true)] {
        let mut watch = g.watch_status();
        let mover = g.clone();
        let started = Instant::now();
        let mv =
            tokio::spawn(async move { mover.move_to(Position::new(target, target), 6000.0).await });
        let counter = tokio::spawn(async move {
            let mut updates = 0u32;
            while watch.changed().await.is_ok() {
                updates += 1;
                if watch.borrow().state == vinescan_drivers::GantryState::Idle {
                    break;
                }
            }
            updates
        });
        let mut during = Vec::new();
        while !mv.is_finished() {
            if alongside {
                let t = Instant::now();
                g.status().await?;
                during.push(t.elapsed());
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        mv.await??;
        let took = started.elapsed();
        let rate = f64::from(counter.await?) / took.as_secs_f64();
        if alongside {
            println!(
                "move of {:.1} s with `?` asked every 20 ms alongside: round trips median {:.3} ms, p99 {:.3} ms ({} calls), {rate:.1} status updates/s",
                took.as_secs_f64(),
                ms(percentile(&mut during, 0.5)),
                ms(percentile(&mut during, 0.99)),
                during.len()
            );
        } else {
            println!(
                "move of {:.1} s, the driver polling alone (status_poll_hz = {}): {rate:.1} status updates/s published",
                took.as_secs_f64(),
                c.status_poll_hz
            );
        }
    }
    Ok(())
}
