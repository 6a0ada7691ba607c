//! # vinescan-drivers
//!
//! The device traits the daemon drives, and the one error vocabulary they share. Real
//! drivers (DT9836 over USB, GRBL over serial, OpenNI2/V4L2 cameras, a HID thermometer)
//! and the simulator implement these traits in their own crates; the daemon holds each
//! device as a trait object chosen by config, so swapping the simulator for hardware is a
//! config change.
//!
//! | trait | real device | one call does |
//! |---|---|---|
//! | [`Daq`] | DT9836 | fire the loaded DAC waveform and record every ADC channel, synchronously |
//! | [`Gantry`] | GRBL 1.1 | move, returning only once idle at the target |
//! | [`DepthCamera`] | OpenNI2 / V4L2 | one depth (+ confidence, colour) capture |
//! | [`EnvSensor`] | HID thermometer | one temperature reading |
//! | [`Fan`] | relay | switch the foliage fan |
//!
//! ## For driver authors
//! - Define one error enum for the crate (`thiserror`, `#[non_exhaustive]`, fields for
//!   port, axis, expected/got) implementing [`DriverError`], and convert it with
//!   [`DeviceError::from_driver`] at the trait boundary, naming the device and action.
//! - Take timestamps from the [`Clock`] you are given, at the moment of acquisition.
//! - Blocking calls (ioctls, libusb) go to `spawn_blocking` or a thread of their own.
//! - Document cancel safety for every method; the daemon cancels only on shutdown and
//!   then calls [`Gantry::hold`].
//! - Run [`conformance`] in your tests against your device emulator (the simulator runs
//!   it in `simulator/tests/conformance.rs`).
//! - Devices are `Send + Sync` (wrap a non-`Sync` handle in a mutex) so the engine can
//!   hold them across awaits on a multi-threaded runtime. Most traits take `&mut self`;
//!   [`Gantry`] takes `&self`: its driver is a handle over a task that owns the port, so
//!   a hold or reset can be sent while a move is in flight.
//!
//! ## For the daemon
//! Every failure maps to an [`ErrorKind`], so one scan policy decides what happens: the
//! scan suspends with the gantry held and the fault published, whatever the device.

mod camera;
mod clock;
pub mod conformance;
mod daq;
mod env;
mod error;
mod fan;
mod gantry;

pub use camera::DepthCamera;
pub use clock::{Clock, SystemClock};
pub use daq::{AcquisitionSetup, Daq, DaqCapabilities};
pub use env::EnvSensor;
pub use error::{DeviceError, DriverError, ErrorKind};
pub use fan::Fan;
pub use gantry::{AlarmCode, Gantry, GantryState, GantryStatus};
pub use vinescan_protocol::capture::DeviceInfo;

/// The message a caught panic carried (`catch_unwind`'s payload), for the drivers and
/// the daemon threads that turn a library's panic into an error: the `&str` or `String`
/// it was raised with, else "no message".
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_owned()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "no message".to_owned()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn assert_send_sync<T: Send + Sync + ?Sized>() {}

    #[test]
    fn panic_messages_are_read_back() {
        let text = |f: fn()| {
            let p = std::panic::catch_unwind(f).unwrap_err();
            panic_message(p.as_ref())
        };
        assert_eq!(text(|| panic!("plain")), "plain");
        assert_eq!(text(|| panic!("formatted {}", 7)), "formatted 7");
        assert_eq!(text(|| std::panic::panic_any(5u8)), "no message");
    }

    #[test]
    fn handles_cross_tasks() {
        assert_send_sync::<Box<dyn Daq>>();
        assert_send_sync::<Box<dyn Gantry>>();
        assert_send_sync::<Box<dyn DepthCamera>>();
        assert_send_sync::<Box<dyn EnvSensor>>();
        assert_send_sync::<Box<dyn Fan>>();
        assert_send_sync::<std::sync::Arc<dyn Clock>>();
        assert_send_sync::<DeviceError>();
    }
}
