//! [`TemperSensor`]: the [`EnvSensor`] over any [`HidTransport`].

use crate::assumptions::{FIRMWARE_GAP, FIRMWARE_MAX_REPORTS, KNOWN_FIRMWARE, TEMPERATURE_RANGE_C};
use crate::config::TemperConfig;
use crate::error::TemperError;
use crate::report::{self, Query};
use crate::transport::{HidDeviceInfo, HidTransport};
use async_trait::async_trait;
use std::future::Future;
use std::sync::Arc;
use std::time::Duration;
use vinescan_drivers::{Clock, DeviceError, DeviceInfo, DriverError, EnvSensor, ErrorKind};
use vinescan_protocol::capture::EnvReading;

/// The name in [`DeviceError`]s.
const DEVICE: &str = "env (temper)";

/// Time granted beyond a deadline before the driver cuts a transport call off itself
/// (longer than the transports' own grace, so their own error wins).
pub const DEADLINE_GRACE: Duration = Duration::from_millis(500);

/// Most stale reports discarded before a query.
const MAX_DRAINED: usize = 16;

/// The model name reported before the device has said its own.
pub const MODEL: &str = "PCsensor TEMPerHUM";

/// A TEMPerHUM thermometer/hygrometer on a HID transport.
///
/// Not `Clone`: it owns its transport. Every method takes `&mut self`, so calls never
/// overlap on the device.
pub struct TemperSensor {
    cfg: TemperConfig,
    transport: Box<dyn HidTransport>,
    clock: Arc<dyn Clock>,
    opened: Option<Opened>,
}

#[derive(Debug, Clone)]
struct Opened {
    device: HidDeviceInfo,
    firmware: String,
}

impl std::fmt::Debug for TemperSensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TemperSensor")
            .field("cfg", &self.cfg)
            .field("opened", &self.opened)
            .finish_non_exhaustive()
    }
}

impl TemperSensor {
    /// A sensor on `transport`, stamping readings with `clock` (no I/O yet).
    pub fn new(cfg: TemperConfig, transport: Box<dyn HidTransport>, clock: Arc<dyn Clock>) -> Self {
        Self {
            cfg,
            transport,
            clock,
            opened: None,
        }
    }

    /// A sensor on the real HID backend ([`crate::HidapiTransport`]).
    #[cfg(feature = "hidapi")]
    pub fn with_hidapi(cfg: TemperConfig, clock: Arc<dyn Clock>) -> Self {
        Self::new(cfg, Box::new(crate::HidapiTransport::new()), clock)
    }

    /// The settings.
    pub fn config(&self) -> &TemperConfig {
        &self.cfg
    }

    /// The firmware name the stick reported at open, while open.
    pub fn firmware(&self) -> Option<&str> {
        self.opened.as_ref().map(|o| o.firmware.as_str())
    }

    /// The device opened, while open.
    pub fn device(&self) -> Option<&HidDeviceInfo> {
        self.opened.as_ref().map(|o| &o.device)
    }

    /// Opens the stick the config names and checks its firmware is one whose reports
    /// this driver decodes ([`KNOWN_FIRMWARE`]). The whole call is bounded by
    /// `open_timeout_s`, each report by `read_timeout_s`.
    ///
    /// Cancel safety: cancel-safe; a cancelled open leaves the sensor closed.
    pub async fn open_device(&mut self) -> Result<(), TemperError> {
        self.close();
        self.cfg
            .validate()
            .map_err(|e| TemperError::Invalid(format!("config: {e}")))?;
        let limit = self.cfg.open_timeout();
        let result = match tokio::time::timeout(limit, self.open_steps()).await {
            Ok(r) => r,
            Err(_) => Err(TemperError::NoReply {
                what: format!("opening USB HID {}", self.cfg.target()),
                waited: limit,
            }),
        };
        match result {
            Ok(opened) => {
                self.opened = Some(opened);
                Ok(())
            }
            Err(e) => {
                self.close();
                Err(e)
            }
        }
    }

    async fn open_steps(&mut self) -> Result<Opened, TemperError> {
        let target = self.cfg.target();
        let limit = self.cfg.open_timeout();
        let what = format!("opening USB HID {target}");
        let device = within(limit, &what, self.transport.open(&target, limit)).await?;
        self.drain().await?;
        let first = self.query(Query::Firmware).await?;
        let mut bytes = first;
        for _ in 1..FIRMWARE_MAX_REPORTS {
            let next = within(
                FIRMWARE_GAP,
                "the firmware query",
                self.transport.read_report(FIRMWARE_GAP),
            )
            .await?;
            match next {
                Some(r) => bytes.extend_from_slice(&r),
                None => break,
            }
        }
        let firmware = report::parse_firmware(&bytes)?;
        if !report::firmware_is_known(&firmware) {
            return Err(TemperError::UnsupportedFirmware {
                firmware,
                known: KNOWN_FIRMWARE.join("…, ") + "…",
            });
        }
        Ok(Opened { device, firmware })
    }

    /// One reading: drains stale reports, sends the reading query, decodes the first
    /// reply and adds the calibration offsets (a calibrated temperature outside the
    /// stick's −40…85 °C is [`TemperError::OutOfRange`]; the humidity is clamped to
    /// 0–100 %). Stamped when the reply arrives. A
    /// disconnect closes the sensor (call [`TemperSensor::open_device`] again).
    ///
    /// Cancel safety: cancel-safe; a reply that arrives after a cancel is drained by
    /// the next call.
    pub async fn read_reading(&mut self) -> Result<EnvReading, TemperError> {
        if self.opened.is_none() {
            return Err(TemperError::NotOpen);
        }
        let result = self.read_steps().await;
        if let Err(e) = &result {
            if e.kind() == ErrorKind::Disconnected {
                self.close();
            }
        }
        result
    }

    async fn read_steps(&mut self) -> Result<EnvReading, TemperError> {
        self.drain().await?;
        let reply = self.query(Query::Reading).await?;
        let acquired_at = self.clock.now();
        let r = report::parse_reading(&reply)?;
        let temperature_c = r.temperature_c + self.cfg.temperature_offset_c;
        let (lo, hi) = TEMPERATURE_RANGE_C;
        if !(lo..=hi).contains(&temperature_c) {
            return Err(TemperError::OutOfRange {
                quantity: "temperature",
                value: format!(
                    "{temperature_c} °C (with the offset {} °C)",
                    self.cfg.temperature_offset_c
                ),
                range: format!("{lo} to {hi} °C"),
            });
        }
        Ok(EnvReading {
            acquired_at,
            temperature_c,
            relative_humidity_pct: r
                .relative_humidity_pct
                .map(|h| (h + self.cfg.humidity_offset_pct).clamp(0.0, 100.0)),
        })
    }

    /// Sends `q` and waits for the first report after it.
    async fn query(&mut self, q: Query) -> Result<Vec<u8>, TemperError> {
        let t = self.cfg.read_timeout();
        within(t, q.name(), self.transport.write_report(&q.report(), t)).await?;
        match within(t, q.name(), self.transport.read_report(t)).await? {
            Some(r) => Ok(r),
            None => Err(TemperError::NoReply {
                what: q.name().to_owned(),
                waited: t,
            }),
        }
    }

    /// Discards the reports already queued (a second probe's, a late reply).
    async fn drain(&mut self) -> Result<(), TemperError> {
        for _ in 0..MAX_DRAINED {
            let r = within(
                Duration::ZERO,
                "discarding stale reports",
                self.transport.read_report(Duration::ZERO),
            )
            .await?;
            if r.is_none() {
                return Ok(());
            }
        }
        Err(TemperError::BadReport {
            reason: format!("the sensor keeps sending unasked reports (over {MAX_DRAINED})"),
            bytes: String::from("(discarded)"),
        })
    }

    fn close(&mut self) {
        self.opened = None;
        self.transport.close();
    }
}

/// Runs a transport call, cutting it off at `deadline` + [`DEADLINE_GRACE`].
async fn within<T>(
    deadline: Duration,
    what: &str,
    call: impl Future<Output = Result<T, TemperError>>,
) -> Result<T, TemperError> {
    match tokio::time::timeout(deadline.saturating_add(DEADLINE_GRACE), call).await {
        Ok(r) => r,
        Err(_) => Err(TemperError::NoReply {
            what: what.to_owned(),
            waited: deadline,
        }),
    }
}

#[async_trait]
impl EnvSensor for TemperSensor {
    fn info(&self) -> DeviceInfo {
        let device = self.opened.as_ref().map(|o| &o.device);
        DeviceInfo {
            role: "env".into(),
            kind: "temper".into(),
            model: device
                .and_then(|d| d.product.clone())
                .filter(|p| !p.trim().is_empty())
                .map_or_else(|| MODEL.to_owned(), |p| format!("{MODEL} ({p})")),
            serial: device
                .and_then(|d| d.serial.clone())
                .or_else(|| self.cfg.serial.clone()),
            firmware: self.firmware().map(str::to_owned),
        }
    }

    async fn open(&mut self) -> Result<(), DeviceError> {
        self.open_device()
            .await
            .map_err(|e| DeviceError::from_driver(DEVICE, "opening", e))
    }

    async fn read(&mut self) -> Result<EnvReading, DeviceError> {
        self.read_reading()
            .await
            .map_err(|e| DeviceError::from_driver(DEVICE, "reading temperature", e))
    }
}
