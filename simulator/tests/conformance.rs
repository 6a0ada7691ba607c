//! The simulator passes the drivers' conformance suite: the same rules every real
//! driver's tests will run against its device emulator.

#![allow(clippy::unwrap_used)]

use vinescan_drivers::conformance;
use vinescan_drivers::AcquisitionSetup;
use vinescan_protocol::config::Config;
use vinescan_simulator::SimRig;

fn rig() -> (SimRig, Config) {
    let mut cfg = Config::with_rig("sim");
    cfg.sim.time_scale = 0.0;
    (SimRig::from_config(&cfg).unwrap(), cfg)
}

#[tokio::test]
async fn sim_devices_conform_to_the_driver_traits() {
    let (mut rig, cfg) = rig();
    conformance::check_gantry(&rig.gantry, cfg.devices.gantry.feed_rate_mm_min, 0.1)
        .await
        .unwrap();
    let setup = AcquisitionSetup::from_config(&cfg.acquisition);
    // 36 MHz / 225 kHz = 160; 36 MHz / 220 kHz is not an integer.
    let impossible = AcquisitionSetup {
        adc_sample_rate_hz: 220_000.0,
        ..setup.clone()
    };
    let waveform = cfg.acquisition.chirp.to_waveform(
        cfg.acquisition.dac_channels,
        cfg.acquisition.dac_volts_per_count(),
    );
    conformance::check_daq(&mut rig.daq, &setup, &impossible, &waveform)
        .await
        .unwrap();
    conformance::check_camera(&mut rig.camera, rig.clock.as_ref())
        .await
        .unwrap();
    conformance::check_env(&mut rig.env).await.unwrap();
    conformance::check_fan(&mut rig.fan).await.unwrap();
}

/// The gantry's hold check in simulated real time (time scale 1, on paused tokio time):
/// the hold lands while the carriage is really under way.
#[tokio::test(start_paused = true)]
async fn sim_gantry_conforms_in_real_time() {
    let mut cfg = Config::with_rig("sim");
    cfg.sim.time_scale = 1.0;
    let rig = SimRig::from_config(&cfg).unwrap();
    conformance::check_gantry(&rig.gantry, cfg.devices.gantry.feed_rate_mm_min, 0.1)
        .await
        .unwrap();
}

/// Every camera model, in every lighting, with and without infrared (and painted
/// berries), passes the camera
/// contract (its own resolution, complete planes, exposure after the call).
#[tokio::test]
async fn every_sim_camera_model_conforms() {
    use vinescan_simulator::{CameraModel, Lighting, SimCameraSettings};
    let mut cfg = Config::with_rig("sim");
    cfg.sim.time_scale = 0.0;
    for model in CameraModel::ALL {
        for lighting in [Lighting::Indoor, Lighting::Shade, Lighting::Sun] {
            for ir in [false, true] {
                let settings = SimCameraSettings {
                    model,
                    lighting,
                    ir,
                    painted: ir,
                };
                let mut rig = SimRig::with_camera_settings(&cfg, settings).unwrap();
                conformance::check_camera(&mut rig.camera, rig.clock.as_ref())
                    .await
                    .unwrap_or_else(|e| panic!("{settings:?}: {e}"));
            }
        }
    }
}
