//! The driver registry: which drivers this build has for each role, chosen by the device
//! table's `kind`, each with its settings parsed from the table's driver keys; and which
//! emulators `[emulators]` asks for.
//!
//! Adding a driver: a crate under `drivers/` owning its config struct (serde, unknown
//! keys rejected, `validate` naming `devices.<role>.<key>`), a variant here, and its arm
//! in [`crate::devices::Devices::open`]. Adding an emulator: its config struct in
//! `simulator/`, a field of [`Emulators`], and its start in `Devices::open`.

use serde::de::DeserializeOwned;
use vinescan_protocol::config::{Config, ConfigError, DriverKind, DriverSettings};

/// The DAQ's driver.
#[derive(Debug, Clone, PartialEq)]
pub enum DaqDriver {
    /// The simulated DT9836.
    Sim,
    /// A Data Translation DT9836 over USB (`vinescan-dt9836`).
    Dt9836(Box<vinescan_dt9836::Dt9836Config>),
}

/// The gantry's driver.
#[derive(Debug, Clone, PartialEq)]
pub enum GantryDriver {
    /// The simulated gantry.
    Sim,
    /// A GRBL 1.1 controller on a serial port (`vinescan-grbl`).
    Grbl(Box<vinescan_grbl::GrblConfig>),
}

/// The depth camera's driver.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraDriver {
    /// The simulated camera, imitating the camera model its keys `model` and `lighting`
    /// name (`vinescan_simulator::camera_model`).
    Sim(vinescan_simulator::SimCameraSettings),
    /// A V4L2 depth camera, e.g. a RealSense D415 (`vinescan-v4l2`).
    V4l2(Box<vinescan_v4l2::V4l2Config>),
    /// An OpenNI2 device (`vinescan-openni2`; feature `openni2`).
    #[cfg(feature = "openni2")]
    Openni2(Box<vinescan_openni2::Openni2Config>),
    /// No camera.
    None,
}

/// The camera drivers this build has.
pub const CAMERA_KINDS: &[&str] = &[
    "sim",
    "none",
    vinescan_v4l2::KIND,
    #[cfg(feature = "openni2")]
    "openni2",
];

/// The environment sensor's driver.
#[derive(Debug, Clone, PartialEq)]
pub enum EnvDriver {
    /// The simulated thermometer.
    Sim,
    /// A PCsensor TEMPerHUM USB HID stick (`vinescan-temper`).
    Temper(Box<vinescan_temper::TemperConfig>),
}

/// The fan's driver.
#[derive(Debug, Clone, PartialEq)]
pub enum FanDriver {
    /// The simulated fan.
    Sim,
    /// No fan.
    None,
}

/// The driver of every role, with its settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Drivers {
    /// `[devices.daq]`.
    pub daq: DaqDriver,
    /// `[devices.gantry]`.
    pub gantry: GantryDriver,
    /// `[devices.camera]`.
    pub camera: CameraDriver,
    /// `[devices.env]`.
    pub env: EnvDriver,
    /// `[devices.fan]`.
    pub fan: FanDriver,
}

/// The emulators `[emulators]` starts, with their settings.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Emulators {
    /// `[emulators.grbl]`: a GRBL 1.1 board on a pseudo-terminal.
    pub grbl: Option<vinescan_simulator::GrblEmulatorConfig>,
    /// `[emulators.dt9836]`: a DT9836 board behind the USB transport of the `dt9836`
    /// driver (which then talks to it instead of the USB bus).
    pub dt9836: Option<vinescan_simulator::dt9836::Dt9836EmulatorConfig>,
    /// `[emulators.temper]`: a TEMPerHUM stick behind the HID transport of the `temper`
    /// driver.
    pub temper: Option<vinescan_simulator::TemperEmulatorConfig>,
}

/// Emulator names this build has.
pub const EMULATORS: [&str; 3] = ["grbl", "dt9836", "temper"];

impl Drivers {
    /// Chooses every role's driver by its `kind` and parses the driver's keys. An
    /// unknown `kind` names the ones this build has; a key neither the daemon nor the
    /// driver knows, or a driver value out of range, names the key.
    pub fn from_config(cfg: &Config) -> Result<Self, ConfigError> {
        let d = &cfg.devices;
        let daq = match d.daq.kind.as_str() {
            DriverKind::SIM => {
                no_settings("devices.daq", &d.daq.kind, &d.daq.driver).map(|()| DaqDriver::Sim)?
            }
            "dt9836" => {
                let c: vinescan_dt9836::Dt9836Config = settings(
                    "devices.daq",
                    "the `dt9836` driver, besides the table's own (configs/sim.toml)",
                    &d.daq.driver,
                )?;
                c.validate()?;
                DaqDriver::Dt9836(Box::new(c))
            }
            _ => return Err(unknown_kind("devices.daq", &d.daq.kind, &["sim", "dt9836"])),
        };
        let gantry = match d.gantry.kind.as_str() {
            DriverKind::SIM => no_settings("devices.gantry", &d.gantry.kind, &d.gantry.driver)
                .map(|()| GantryDriver::Sim)?,
            "grbl" => {
                let c: vinescan_grbl::GrblConfig = settings(
                    "devices.gantry",
                    "the `grbl` driver, besides the table's own (configs/sim.toml)",
                    &d.gantry.driver,
                )?;
                c.validate()?;
                GantryDriver::Grbl(Box::new(c))
            }
            _ => {
                return Err(unknown_kind(
                    "devices.gantry",
                    &d.gantry.kind,
                    &["sim", "grbl"],
                ))
            }
        };
        let camera = match d.camera.kind.as_str() {
            DriverKind::SIM => CameraDriver::Sim(settings(
                "devices.camera",
                "the `sim` camera: model, lighting; besides the table's own (configs/sim.toml)",
                &d.camera.driver,
            )?),
            DriverKind::NONE => no_settings("devices.camera", &d.camera.kind, &d.camera.driver)
                .map(|()| CameraDriver::None)?,
            vinescan_v4l2::KIND => {
                let c: vinescan_v4l2::V4l2Config = settings(
                    "devices.camera",
                    "the `v4l2` driver, besides the table's own (configs/v4l2-realsense.toml)",
                    &d.camera.driver,
                )?;
                c.validate(&vinescan_v4l2::CameraGeometry::from_config(&d.camera))?;
                if d.camera.color {
                    return Err(ConfigError::new(
                        "devices.camera.color",
                        "the `v4l2` driver streams depth (and IR) but no colour: set \
                         color = false",
                    ));
                }
                CameraDriver::V4l2(Box::new(c))
            }
            #[cfg(feature = "openni2")]
            "openni2" => {
                let c: vinescan_openni2::Openni2Config = settings(
                    "devices.camera",
                    "the `openni2` driver, besides the table's own (configs/openni2-dummy.toml)",
                    &d.camera.driver,
                )?;
                c.validate(d.camera.color)?;
                CameraDriver::Openni2(Box::new(c))
            }
            _ => return Err(unknown_kind("devices.camera", &d.camera.kind, CAMERA_KINDS)),
        };
        let env = match d.env.kind.as_str() {
            DriverKind::SIM => {
                no_settings("devices.env", &d.env.kind, &d.env.driver).map(|()| EnvDriver::Sim)?
            }
            "temper" => {
                let c: vinescan_temper::TemperConfig = settings(
                    "devices.env",
                    "the `temper` driver, besides the table's own (configs/sim.toml)",
                    &d.env.driver,
                )?;
                c.validate()?;
                EnvDriver::Temper(Box::new(c))
            }
            _ => return Err(unknown_kind("devices.env", &d.env.kind, &["sim", "temper"])),
        };
        let fan =
            match d.fan.kind.as_str() {
                DriverKind::SIM => no_settings("devices.fan", &d.fan.kind, &d.fan.driver)
                    .map(|()| FanDriver::Sim)?,
                DriverKind::NONE => no_settings("devices.fan", &d.fan.kind, &d.fan.driver)
                    .map(|()| FanDriver::None)?,
                _ => return Err(unknown_kind("devices.fan", &d.fan.kind, &["sim", "none"])),
            };
        Ok(Self {
            daq,
            gantry,
            camera,
            env,
            fan,
        })
    }
}

impl Emulators {
    /// Parses every `[emulators.<name>]` table; an unknown name names the ones this
    /// build has.
    pub fn from_config(cfg: &Config) -> Result<Self, ConfigError> {
        let mut out = Self::default();
        for (name, table) in &cfg.emulators {
            let key = format!("emulators.{}", name.escape_debug());
            match name.as_str() {
                "grbl" => {
                    let c: vinescan_simulator::GrblEmulatorConfig =
                        settings(&key, "the GRBL emulator", table)?;
                    c.validate()?;
                    out.grbl = Some(c);
                }
                "dt9836" => {
                    behind_driver(
                        &key,
                        "DT9836",
                        "devices.daq",
                        &cfg.devices.daq.kind,
                        "dt9836",
                    )?;
                    let c: vinescan_simulator::dt9836::Dt9836EmulatorConfig =
                        settings(&key, "the DT9836 emulator", table)?;
                    c.validate()?;
                    out.dt9836 = Some(c);
                }
                "temper" => {
                    behind_driver(
                        &key,
                        "TEMPerHUM",
                        "devices.env",
                        &cfg.devices.env.kind,
                        "temper",
                    )?;
                    let c: vinescan_simulator::TemperEmulatorConfig =
                        settings(&key, "the TEMPerHUM emulator", table)?;
                    c.validate().map_err(|e| match e {
                        vinescan_simulator::SimError::Config { key, reason } => {
                            ConfigError::new(key, reason)
                        }
                        other => ConfigError::new(key.clone(), other.to_string()),
                    })?;
                    out.temper = Some(c);
                }
                _ => {
                    return Err(ConfigError::new(
                        key,
                        format!("no such emulator; this build has: {}", list(&EMULATORS)),
                    ))
                }
            }
        }
        Ok(out)
    }
}

/// An emulator that sits behind a driver's transport is reached only through that
/// driver: refuses its table when the role names another.
fn behind_driver(
    key: &str,
    device: &str,
    table: &str,
    kind: &DriverKind,
    driver: &str,
) -> Result<(), ConfigError> {
    if kind.as_str() == driver {
        return Ok(());
    }
    Err(ConfigError::new(
        key,
        format!(
            "the {device} emulator sits behind the `{driver}` driver's transport, and \
             {table}.kind is `{kind}`: set it to \"{driver}\" or remove this table"
        ),
    ))
}

fn list(names: &[&str]) -> String {
    if names.is_empty() {
        "none".into()
    } else {
        names.join(", ")
    }
}

fn unknown_kind(table: &str, kind: &DriverKind, known: &[&str]) -> ConfigError {
    ConfigError::new(
        format!("{table}.kind"),
        format!(
            "no driver `{}`; this build has: {}",
            kind.as_str().escape_debug(),
            list(known)
        ),
    )
}

impl Drivers {
    /// The devices of this rig that are really there: a real driver with no emulator
    /// behind it, as `devices.camera (openni2)`.
    pub fn real_devices(&self, emulators: &Emulators) -> Vec<String> {
        let mut out = Vec::new();
        if let DaqDriver::Dt9836(_) = self.daq {
            if emulators.dt9836.is_none() {
                out.push("devices.daq (dt9836)".to_owned());
            }
        }
        if let GantryDriver::Grbl(_) = self.gantry {
            if emulators.grbl.is_none() {
                out.push("devices.gantry (grbl)".to_owned());
            }
        }
        #[cfg(feature = "openni2")]
        if let CameraDriver::Openni2(_) = self.camera {
            out.push("devices.camera (openni2)".to_owned());
        }
        if let CameraDriver::V4l2(_) = self.camera {
            out.push("devices.camera (v4l2)".to_owned());
        }
        if let EnvDriver::Temper(_) = self.env {
            if emulators.temper.is_none() {
                out.push("devices.env (temper)".to_owned());
            }
        }
        out
    }
}

/// A rig with a device that is really there runs on real time (a
/// [`vinescan_simulator::SimClock::real_time`] clock): its simulated devices, if any,
/// must then wait in real time too, so `sim.time_scale` must be 1.
pub fn check_time_scale(
    cfg: &Config,
    drivers: &Drivers,
    emulators: &Emulators,
) -> Result<(), ConfigError> {
    let real = drivers.real_devices(emulators);
    if !real.is_empty() && cfg.sim.time_scale != 1.0 {
        return Err(ConfigError::new(
            "sim.time_scale",
            format!(
                "is {}, but {} {} really there, so the rig runs on real time: set it to 1 \
                 (only a rig of simulated and emulated devices can run faster or slower)",
                vinescan_protocol::config::bounds::show(cfg.sim.time_scale),
                real.join(", "),
                if real.len() == 1 { "is" } else { "are" }
            ),
        ));
    }
    Ok(())
}

/// A driver without settings of its own: any key left over is unknown.
fn no_settings(table: &str, kind: &DriverKind, s: &DriverSettings) -> Result<(), ConfigError> {
    match s.keys().next() {
        None => Ok(()),
        Some(key) => Err(ConfigError::new(
            format!("{table}.{}", key.escape_debug()),
            format!("unknown key (neither the table's nor one of the `{kind}` driver's, which has none)"),
        )),
    }
}

/// Parses a driver's keys into its config struct; an error names the key.
pub fn settings<T: DeserializeOwned>(
    table: &str,
    whose: &str,
    s: &DriverSettings,
) -> Result<T, ConfigError> {
    let value = serde_json::Value::Object(s.clone().into_iter().collect());
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let key = if path == "." {
            table.to_owned()
        } else {
            format!("{table}.{path}")
        };
        let reason = e.inner().to_string();
        let reason = match reason.strip_prefix("unknown field") {
            Some(rest) => format!("unknown key{rest} (the keys of {whose})"),
            None => reason,
        };
        ConfigError::new(key, reason)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(f: impl FnOnce(&mut Config)) -> Result<Drivers, ConfigError> {
        let mut c = Config::with_rig("t");
        f(&mut c);
        Drivers::from_config(&c)
    }

    #[test]
    fn the_defaults_are_simulated() {
        let d = cfg(|_| {}).unwrap();
        assert_eq!(d.gantry, GantryDriver::Sim);
        assert_eq!(
            d.camera,
            CameraDriver::Sim(vinescan_simulator::SimCameraSettings::default())
        );
    }

    #[test]
    fn the_sim_camera_takes_a_model_and_lighting_and_names_the_known_models() {
        use vinescan_simulator::{CameraModel, Lighting, SimCameraSettings};
        let d = cfg(|c| {
            let s = &mut c.devices.camera.driver;
            s.insert("model".into(), serde_json::json!("kinect-v2"));
            s.insert("lighting".into(), serde_json::json!("sun"));
        })
        .unwrap();
        assert_eq!(
            d.camera,
            CameraDriver::Sim(SimCameraSettings {
                model: CameraModel::KinectV2,
                lighting: Lighting::Sun,
                ir: false,
                painted: false,
            })
        );
        let e = cfg(|c| {
            c.devices
                .camera
                .driver
                .insert("model".into(), serde_json::json!("kinect-v3"));
        })
        .unwrap_err();
        assert_eq!(e.key, "devices.camera.model", "{e}");
        for m in CameraModel::ALL {
            assert!(e.reason.contains(m.name()), "{e}");
        }
        let e = cfg(|c| {
            c.devices
                .camera
                .driver
                .insert("lightning".into(), serde_json::json!("sun"));
        })
        .unwrap_err();
        assert_eq!(e.key, "devices.camera.lightning", "{e}");
        assert!(e.reason.contains("model, lighting"), "{e}");
    }

    #[cfg(feature = "openni2")]
    #[test]
    fn the_openni2_camera_takes_its_own_keys_and_bounds_them() {
        let d = cfg(|c| {
            let cam = &mut c.devices.camera;
            cam.kind = "openni2".into();
            cam.driver.insert("uri".into(), serde_json::json!("Dummy"));
            cam.driver.insert("fps".into(), serde_json::json!(15));
        })
        .unwrap();
        let CameraDriver::Openni2(c) = d.camera else {
            panic!("{:?}", d.camera)
        };
        assert_eq!((c.uri.as_deref(), c.fps), (Some("Dummy"), 15));
        let e = cfg(|c| {
            let cam = &mut c.devices.camera;
            cam.kind = "openni2".into();
            cam.driver.insert("fps".into(), serde_json::json!(0));
        })
        .unwrap_err();
        assert_eq!(e.key, "devices.camera.fps", "{e}");
        let e = cfg(|c| {
            let cam = &mut c.devices.camera;
            cam.kind = "openni2".into();
            cam.driver
                .insert("model".into(), serde_json::json!("kinect-v1"));
        })
        .unwrap_err();
        assert_eq!(e.key, "devices.camera.model", "{e}");
        assert!(e.reason.contains("the `openni2` driver"), "{e}");
    }

    #[test]
    fn a_rig_with_a_real_device_must_run_in_real_time() {
        let check = |f: &dyn Fn(&mut Config)| {
            let mut c = Config::with_rig("t");
            f(&mut c);
            let d = Drivers::from_config(&c).unwrap();
            let e = Emulators::from_config(&c).unwrap();
            (d.real_devices(&e), check_time_scale(&c, &d, &e))
        };
        let (real, ok) = check(&|c| c.sim.time_scale = 0.0);
        assert!(real.is_empty() && ok.is_ok());
        let real_daq = |c: &mut Config| c.devices.daq.kind = "dt9836".into();
        let (real, ok) = check(&|c| real_daq(c));
        assert_eq!(real, ["devices.daq (dt9836)"]);
        assert!(ok.is_ok(), "time_scale defaults to 1");
        let (_, e) = check(&|c| {
            real_daq(c);
            c.sim.time_scale = 0.0;
        });
        let e = e.unwrap_err();
        assert_eq!(e.key, "sim.time_scale");
        assert!(
            e.reason.contains("devices.daq (dt9836) is really there"),
            "{e}"
        );
        // Behind its emulator the same driver is not a real device.
        let (real, ok) = check(&|c| {
            real_daq(c);
            c.sim.time_scale = 0.0;
            c.emulators.insert("dt9836".into(), DriverSettings::new());
        });
        assert!(real.is_empty() && ok.is_ok(), "{real:?}");
    }

    #[test]
    fn a_v4l2_camera_takes_its_own_keys_and_names_a_bad_one() {
        let v4l2 = |c: &mut Config| {
            c.devices.camera.kind = "v4l2".into();
            c.devices.camera.color = false;
        };
        let d = cfg(|c| {
            v4l2(c);
            let s = &mut c.devices.camera.driver;
            s.insert("path".into(), serde_json::json!("/dev/video4"));
            s.insert("depth_unit_mm".into(), serde_json::json!(0.25));
            s.insert("controls".into(), serde_json::json!({"laser_power": 150}));
        })
        .unwrap();
        let CameraDriver::V4l2(v) = d.camera else {
            panic!("{d:?}")
        };
        assert_eq!(v.path, std::path::PathBuf::from("/dev/video4"));
        assert_eq!(v.depth_unit_mm, 0.25);
        assert_eq!(v.controls.get("laser_power"), Some(&150));
        let e = cfg(|c| {
            v4l2(c);
            c.devices
                .camera
                .driver
                .insert("fps".into(), serde_json::json!(500));
        })
        .unwrap_err();
        assert_eq!(e.key, "devices.camera.fps", "{e}");
        let e = cfg(|c| {
            v4l2(c);
            c.devices
                .camera
                .driver
                .insert("model".into(), serde_json::json!("d415"));
        })
        .unwrap_err();
        assert_eq!(e.key, "devices.camera.model", "{e}");
        assert!(e.reason.contains("`v4l2`"), "{e}");
        let e = cfg(|c| c.devices.camera.kind = "v4l2".into()).unwrap_err();
        assert_eq!(e.key, "devices.camera.color", "{e}");
        let e = cfg(|c| c.devices.camera.kind = "uvc".into()).unwrap_err();
        assert!(e.reason.contains("sim, none, v4l2"), "{e}");
        // A V4L2 camera is really there: the rig runs in real time.
        let mut c = Config::with_rig("t");
        v4l2(&mut c);
        c.sim.time_scale = 0.0;
        let d = Drivers::from_config(&c).unwrap();
        let em = Emulators::from_config(&c).unwrap();
        assert_eq!(d.real_devices(&em), ["devices.camera (v4l2)"]);
        let e = check_time_scale(&c, &d, &em).unwrap_err();
        assert_eq!(e.key, "sim.time_scale", "{e}");
    }

    #[test]
    fn an_unknown_kind_names_the_known_ones() {
        let e = cfg(|c| c.devices.daq.kind = "dt9999".into()).unwrap_err();
        assert_eq!(e.key, "devices.daq.kind");
        assert!(
            e.reason.contains("dt9999") && e.reason.contains("sim"),
            "{e}"
        );
        let e = cfg(|c| c.devices.fan.kind = "fast".into()).unwrap_err();
        assert!(e.reason.contains("sim, none"), "{e}");
    }

    #[test]
    fn a_key_the_sim_driver_does_not_have_is_named() {
        let e = cfg(|c| {
            c.devices
                .gantry
                .driver
                .insert("port".into(), serde_json::json!("/dev/ttyACM0"));
        })
        .unwrap_err();
        assert_eq!(e.key, "devices.gantry.port");
        assert!(e.reason.contains("`sim`"), "{e}");
    }

    #[test]
    fn a_grbl_gantry_takes_its_own_keys_and_names_a_bad_one() {
        let d = cfg(|c| {
            c.devices.gantry.kind = "grbl".into();
            c.devices
                .gantry
                .driver
                .insert("port".into(), serde_json::json!("/dev/ttyACM0"));
        })
        .unwrap();
        let GantryDriver::Grbl(g) = d.gantry else {
            panic!("{d:?}")
        };
        assert_eq!(g.port, std::path::PathBuf::from("/dev/ttyACM0"));
        let e = cfg(|c| {
            c.devices.gantry.kind = "grbl".into();
            c.devices
                .gantry
                .driver
                .insert("port".into(), serde_json::json!("/dev/ttyACM0"));
            c.devices
                .gantry
                .driver
                .insert("baud".into(), serde_json::json!(7));
        })
        .unwrap_err();
        assert_eq!(e.key, "devices.gantry.baud", "{e}");
        let e = cfg(|c| c.devices.gantry.kind = "grbl".into()).unwrap_err();
        assert!(e.reason.contains("port"), "{e}");
    }

    #[test]
    fn an_unknown_emulator_is_named() {
        let mut c = Config::with_rig("t");
        c.emulators.insert("nonesuch".into(), DriverSettings::new());
        let e = Emulators::from_config(&c).unwrap_err();
        assert_eq!(e.key, "emulators.nonesuch");
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Port {
        port: String,
        #[serde(default)]
        baud: u32,
    }

    #[test]
    fn driver_settings_errors_name_the_key() {
        let mut s = DriverSettings::new();
        s.insert("port".into(), serde_json::json!("/dev/x"));
        s.insert("baud".into(), serde_json::json!("fast"));
        let e = settings::<Port>("devices.gantry", "the `grbl` driver", &s).unwrap_err();
        assert_eq!(e.key, "devices.gantry.baud", "{e}");
        s.remove("baud");
        s.insert("bauds".into(), serde_json::json!(1));
        let e = settings::<Port>("devices.gantry", "the `grbl` driver", &s).unwrap_err();
        assert!(
            e.reason.contains("bauds") && e.reason.contains("grbl"),
            "{e}"
        );
    }
}
