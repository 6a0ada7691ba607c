//! Median wall-clock cost of one simulated depth frame per camera model, at time scale 0:
//! `cargo run --release -p vinescan-simulator --example bench_camera [frames]`.
//!
//! Two figures per model: the frame at 640 × 480 (the model's error character on a
//! Kinect-V1-sized image, [`vinescan_simulator::camera_model::render_depth`]) and a
//! whole `capture` at the model's own resolution (world snapshot, ray-cast, model,
//! no colour). The vine at the gantry centre, indoors. Not a test: timings depend on the
//! machine; the target is under 10 ms per frame at 640 × 480.

use rand::rngs::SmallRng;
use rand::SeedableRng;
use std::time::Instant;
use vinescan_drivers::{Clock, DepthCamera, Gantry};
use vinescan_protocol::capture::{Intrinsics, Position};
use vinescan_protocol::config::Config;
use vinescan_simulator::camera_model::render_depth;
use vinescan_simulator::{lock_world, CameraModel, Lighting, SimCameraSettings, SimRig};

fn median_ms(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2] * 1e3
}

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let n: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(30)
        .max(1);
    let mut cfg = Config::with_rig("bench");
    cfg.sim.time_scale = 0.0;
    cfg.devices.camera.color = false;
    let centre = Position::new(
        cfg.sim.world.gantry_centre_x_mm,
        cfg.sim.world.gantry_centre_y_mm,
    );
    let k640 = Intrinsics::from_fov(640, 480, 58.5, 46.6);
    println!("{n} frames per figure, median ms/frame");
    println!(
        "{:<13} {:>12} {:>12} {:>14} {:>10}",
        "model", "640x480", "own size", "", "valid %"
    );
    for model in CameraModel::ALL {
        let settings = SimCameraSettings {
            model,
            lighting: Lighting::Indoor,
            ir: false,
            painted: false,
        };
        let mut rig = SimRig::with_camera_settings(&cfg, settings)?;
        rig.gantry.move_to(centre, 3000.0).await?;
        let snap = lock_world(&rig.world()).snapshot(rig.clock.now());
        let cam = rig.camera.position_mm();
        let mut rng = SmallRng::seed_from_u64(1);
        let mut t640 = Vec::with_capacity(n);
        let mut valid = 0usize;
        for _ in 0..n {
            let t = Instant::now();
            let (d, _) = render_depth(&snap, &k640, cam, settings, &mut rng);
            t640.push(t.elapsed().as_secs_f64());
            valid = d.iter().filter(|&&x| x > 0).count();
        }
        let mut town = Vec::with_capacity(n);
        let mut size = (0, 0);
        for _ in 0..n {
            let t = Instant::now();
            let f = rig.camera.capture().await?;
            town.push(t.elapsed().as_secs_f64());
            size = (f.intrinsics.width, f.intrinsics.height);
        }
        println!(
            "{:<13} {:>12.2} {:>12.2} {:>14} {:>10.1}",
            model.name(),
            median_ms(t640),
            median_ms(town),
            format!("({}x{})", size.0, size.1),
            100.0 * valid as f64 / (640.0 * 480.0),
        );
    }
    Ok(())
}
