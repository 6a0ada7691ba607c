//! The driver against the DT9836 board emulator behind the USB seam: the conformance
//! suite, a recording like the simulated DAQ's, and recovery from each USB fault on the
//! next acquisition.

#![allow(clippy::unwrap_used)]

use std::sync::{Arc, Mutex};
use vinescan_drivers::{conformance, AcquisitionSetup, Daq, ErrorKind};
use vinescan_dt9836::{Dt9836Config, Dt9836Daq};
use vinescan_protocol::config::Config;
use vinescan_simulator::{Dt9836Emulator, Dt9836EmulatorConfig, Dt9836Fault, SimClock, World};

struct Rig {
    emulator: Dt9836Emulator,
    daq: Dt9836Daq,
    cfg: Config,
}

fn rig(faults: Vec<Dt9836Fault>) -> Rig {
    let mut cfg = Config::with_rig("sim");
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
            reenumerate_ms: 50,
            faults: faults.into_iter().map(Into::into).collect(),
            ..Default::default()
        },
        world,
        clock.clone(),
        7,
    )
    .unwrap();
    let config = Dt9836Config {
        command_timeout_s: 0.5,
        stream_margin_s: 0.2,
        ..Default::default()
    };
    let daq = Dt9836Daq::new(config, emulator.bus(), clock);
    Rig { emulator, daq, cfg }
}

async fn ready(r: &mut Rig) {
    r.daq.open().await.unwrap();
    r.daq
        .configure(&AcquisitionSetup::from_config(&r.cfg.acquisition))
        .await
        .unwrap();
    let a = &r.cfg.acquisition;
    let w = a.chirp.to_waveform(a.dac_channels, a.dac_volts_per_count());
    r.daq.load_waveform(&w).await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_driver_conforms_against_the_emulator() {
    let mut r = rig(vec![]);
    let setup = AcquisitionSetup::from_config(&r.cfg.acquisition);
    let impossible = AcquisitionSetup {
        adc_sample_rate_hz: 220_000.0,
        ..setup.clone()
    };
    let a = &r.cfg.acquisition;
    let w = a.chirp.to_waveform(a.dac_channels, a.dac_volts_per_count());
    conformance::check_daq(&mut r.daq, &setup, &impossible, &w)
        .await
        .unwrap();
    assert!(r.emulator.sim_acquisitions() >= 2);
}

/// After each fault the failed acquisition is an error of the fault's kind, and the
/// next one (after a re-open where the board went away) is whole.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_usb_fault_fails_one_acquisition_and_the_next_is_whole() {
    let cases = [
        (
            Dt9836Fault::Stall {
                endpoint: 0x82,
                after_transfers: 0,
            },
            ErrorKind::Protocol,
        ),
        (
            Dt9836Fault::Stall {
                endpoint: 0x01,
                after_transfers: 0,
            },
            ErrorKind::Protocol,
        ),
        (
            Dt9836Fault::Babble { after_transfers: 0 },
            ErrorKind::Protocol,
        ),
        (
            Dt9836Fault::ShortTransfer { after_transfers: 0 },
            ErrorKind::Timeout,
        ),
        (
            Dt9836Fault::FifoOverflow { after_transfers: 0 },
            ErrorKind::DeviceFault,
        ),
        (
            Dt9836Fault::Reenumerate { after_transfers: 0 },
            ErrorKind::Disconnected,
        ),
    ];
    for (fault, kind) in cases {
        let mut r = rig(vec![]);
        ready(&mut r).await;
        r.daq.acquire().await.unwrap();
        r.emulator.inject(fault.clone());
        let e = r.daq.acquire().await.unwrap_err();
        assert_eq!(e.kind, kind, "{fault:?}: {e}");
        if kind == ErrorKind::Disconnected {
            tokio::time::sleep(std::time::Duration::from_millis(100)).await;
            ready(&mut r).await;
        }
        let f = r
            .daq
            .acquire()
            .await
            .unwrap_or_else(|e| panic!("{fault:?}: then {e}"));
        assert_eq!(f.samples.len(), 12 * 4500, "{fault:?}");
    }
}
