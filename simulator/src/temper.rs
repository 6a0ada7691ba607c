//! An emulated PCsensor TEMPerHUM stick behind [`vinescan_temper::HidTransport`], in
//! memory: the real [`vinescan_temper::TemperSensor`] talks to it as to the hidapi
//! backend. It answers the firmware query with its firmware name and the reading query
//! with the world's true air temperature ([`crate::World::true_temperature_c`] at the
//! clock's time) and a set relative humidity, encoded by
//! [`vinescan_temper::report::encode_reading`] (hundredths).
//!
//! Faults ([`TemperFault`]), from the config (`faults`, counted in reading queries, or at
//! random at each reading query with `probability` and `seed`) or
//! [`TemperEmulatorHandle::sim_fault_next`]: no reply, a read that hangs, a late reply,
//! a garbage report, an out-of-range value, a missing sensor, a disconnect.
//!
//! Differences from the real stick: no noise, self-heating or lag (the reading is the
//! world's temperature rounded to 0.01 °C); humidity is constant unless set with
//! [`TemperEmulatorHandle::sim_set_humidity`]; a reply takes `reply_time_ms` of
//! simulated time (default 10 ms), the real stick's is not measured; output reports
//! other than the two queries are ignored; a read with nothing queued waits its full
//! timeout (tokio time), as hidapi would; enumeration knows only this one device.

use crate::clock::SimClock;
use crate::emulator_faults::{self, EmulatorFault, RandomFaults};
use crate::world::{self, SharedWorld};
use crate::SimError;
use async_trait::async_trait;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;
use vinescan_drivers::Clock;
use vinescan_temper::report::{self, Query, Reading};
use vinescan_temper::{HidDeviceInfo, HidTarget, HidTransport, TemperError};

/// Prefix of every key in messages.
const KEY: &str = "emulators.temper";

/// What the emulator can do wrong, once, at a reading query.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TemperFault {
    /// The query is swallowed: reads see no report (the driver's `timeout`). Also
    /// `timeout`, its name in the shared vocabulary.
    #[serde(alias = "timeout")]
    NoReply,
    /// The next read never returns by itself (only the caller's deadline ends it).
    Hang,
    /// The reply comes late: the next read waits its timeout and sees nothing, the
    /// reply stays queued (a client must discard it before its next query).
    LateReply,
    /// The reply is 8 bytes of another layout (the driver's `protocol`).
    Garbage,
    /// The reply carries 100.00 °C, beyond the stick's range (`device_fault`).
    OutOfRange,
    /// The reply marks the temperature sensor absent (`device_fault`). Also
    /// `sensor_missing`.
    #[serde(alias = "sensor_missing")]
    SensorAbsent,
    /// The stick is unplugged at this query: writes and reads fail, opening finds
    /// nothing until [`TemperEmulatorHandle::sim_plug`] (`disconnected`).
    Disconnect,
}

/// One planned fault: `kind` at the reading query number `after_queries` (from 0,
/// counted from the emulator's start). In TOML: `{ kind = "garbage", after_queries = 2 }`.
///
/// In a config's `faults` list, `probability` and `seed` instead of `after_queries` fire
/// it at each reading query with that probability ([`crate::emulator_faults`]), as
/// often as it is drawn; one fault a query (a fault set by
/// [`TemperEmulatorHandle::sim_fault_next`] first, then a counted one, then the first
/// random one drawn). Every kind may fire again at a later query but `disconnect`: an
/// unplugged stick gets no queries until [`TemperEmulatorHandle::sim_plug`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemperFaultPlan {
    /// The fault.
    pub kind: TemperFault,
    /// Reading queries answered normally before it.
    #[serde(default)]
    pub after_queries: u64,
}

impl emulator_faults::CountedFault for TemperFaultPlan {
    const COUNT_KEY: &'static str = "after_queries";

    fn check(&self) -> Result<(), String> {
        Ok(())
    }
}

/// `[emulators.temper]`: the emulated stick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemperEmulatorConfig {
    /// USB vendor id it enumerates with (default 0x413d).
    #[serde(default = "default_vendor_id")]
    pub vendor_id: u16,
    /// USB product id (default 0x2107).
    #[serde(default = "default_product_id")]
    pub product_id: u16,
    /// Interface number of its query interface (default 1).
    #[serde(default = "default_interface")]
    pub interface: u8,
    /// Its serial number string (default none, like most sticks).
    #[serde(default)]
    pub serial: Option<String>,
    /// The path enumeration shows (default `/dev/hidraw-temper-emulator`).
    #[serde(default = "default_path")]
    pub path: String,
    /// The firmware name it answers (default `TEMPerX_V3.1`; printable ASCII).
    #[serde(default = "default_firmware")]
    pub firmware: String,
    /// Whether it has a humidity sensor (default true; false: humidity marked absent,
    /// like a TEMPerGold).
    #[serde(default = "yes")]
    pub humidity: bool,
    /// The relative humidity it reports, % (0 to 100; default 50).
    #[serde(default = "default_humidity")]
    pub relative_humidity_pct: f64,
    /// Simulated time a reply takes, ms (0 to 1000; default 10).
    #[serde(default = "default_reply_time_ms")]
    pub reply_time_ms: f64,
    /// Planned faults: at a reading query's number, or at random.
    #[serde(default)]
    pub faults: Vec<EmulatorFault<TemperFaultPlan>>,
}

fn default_vendor_id() -> u16 {
    vinescan_temper::config::DEFAULT_VENDOR_ID
}
fn default_product_id() -> u16 {
    vinescan_temper::config::DEFAULT_PRODUCT_ID
}
fn default_interface() -> u8 {
    vinescan_temper::assumptions::DEFAULT_INTERFACE
}
fn default_path() -> String {
    "/dev/hidraw-temper-emulator".into()
}
fn default_firmware() -> String {
    "TEMPerX_V3.1".into()
}
fn yes() -> bool {
    true
}
fn default_humidity() -> f64 {
    50.0
}
fn default_reply_time_ms() -> f64 {
    10.0
}

impl Default for TemperEmulatorConfig {
    fn default() -> Self {
        Self {
            vendor_id: default_vendor_id(),
            product_id: default_product_id(),
            interface: default_interface(),
            serial: None,
            path: default_path(),
            firmware: default_firmware(),
            humidity: true,
            relative_humidity_pct: default_humidity(),
            reply_time_ms: default_reply_time_ms(),
            faults: Vec::new(),
        }
    }
}

impl TemperEmulatorConfig {
    /// Checks every value, naming the key (`emulators.temper.firmware`, …).
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |key: &str, reason: String| SimError::Config {
            key: format!("{KEY}.{key}"),
            reason,
        };
        let f = &self.firmware;
        if f.trim().is_empty() || !f.bytes().all(|b| (0x20..0x7f).contains(&b)) {
            return Err(bad(
                "firmware",
                format!("must be printable ASCII, not empty (got {f:?})"),
            ));
        }
        let rh = self.relative_humidity_pct;
        if !(rh.is_finite() && (0.0..=100.0).contains(&rh)) {
            return Err(bad(
                "relative_humidity_pct",
                format!("must be 0 to 100 (got {rh})"),
            ));
        }
        let t = self.reply_time_ms;
        if !(t.is_finite() && (0.0..=1000.0).contains(&t)) {
            return Err(bad("reply_time_ms", format!("must be 0 to 1000 (got {t})")));
        }
        emulator_faults::check_fault_list(KEY, &self.faults).map_err(|e| SimError::Config {
            key: e.key,
            reason: e.reason,
        })
    }

    fn device_info(&self) -> HidDeviceInfo {
        HidDeviceInfo {
            path: self.path.clone(),
            vendor_id: self.vendor_id,
            product_id: self.product_id,
            interface: Some(i32::from(self.interface)),
            serial: self.serial.clone(),
            manufacturer: Some("PCsensor (emulated)".into()),
            product: Some("TEMPerHUM emulator".into()),
        }
    }
}

#[derive(Debug)]
struct State {
    cfg: TemperEmulatorConfig,
    plugged: bool,
    open: bool,
    queue: VecDeque<Vec<u8>>,
    hang_next_read: bool,
    hold_next_read: bool,
    next_fault: Option<TemperFault>,
    /// Faults drawn at each reading query.
    random: RandomFaults<TemperFaultPlan>,
    queries: u64,
}

/// A handle on the emulator's state for tests: faults, plugging, counters. Clones share
/// the one emulator.
#[derive(Debug, Clone)]
pub struct TemperEmulatorHandle {
    state: Arc<Mutex<State>>,
}

fn lock(state: &Mutex<State>) -> MutexGuard<'_, State> {
    state
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl TemperEmulatorHandle {
    /// Makes the next reading query meet `fault` (once; before any planned fault).
    pub fn sim_fault_next(&self, fault: TemperFault) {
        lock(&self.state).next_fault = Some(fault);
    }

    /// Unplugs the stick now.
    pub fn sim_unplug(&self) {
        let mut s = lock(&self.state);
        s.plugged = false;
        s.open = false;
        s.queue.clear();
    }

    /// Plugs the stick back in (it must be opened again).
    pub fn sim_plug(&self) {
        lock(&self.state).plugged = true;
    }

    /// Sets the relative humidity it reports, % (`None`: no humidity sensor).
    pub fn sim_set_humidity(&self, rh: Option<f64>) {
        let mut s = lock(&self.state);
        s.cfg.humidity = rh.is_some();
        if let Some(rh) = rh {
            s.cfg.relative_humidity_pct = rh;
        }
    }

    /// Random faults fired so far (the config's entries with a `probability`), the ones
    /// a query drew but did not use (another fault came first) included.
    pub fn sim_random_faults_fired(&self) -> u64 {
        lock(&self.state).random.fired()
    }

    /// Reading queries received so far.
    pub fn sim_queries(&self) -> u64 {
        lock(&self.state).queries
    }

    /// Reports queued for the client, not yet read.
    pub fn sim_queued(&self) -> usize {
        lock(&self.state).queue.len()
    }

    /// Whether a client has the stick open.
    pub fn sim_is_open(&self) -> bool {
        lock(&self.state).open
    }
}

/// The emulated stick, as a [`HidTransport`].
#[derive(Debug)]
pub struct TemperEmulator {
    world: SharedWorld,
    clock: Arc<SimClock>,
    handle: TemperEmulatorHandle,
}

impl TemperEmulator {
    /// A stick in `world`, on `clock`, plugged in and closed. `cfg` is taken as given
    /// (see [`TemperEmulatorConfig::validate`]).
    pub fn new(world: SharedWorld, clock: Arc<SimClock>, cfg: TemperEmulatorConfig) -> Self {
        Self {
            world,
            clock,
            handle: TemperEmulatorHandle {
                state: Arc::new(Mutex::new(State {
                    random: RandomFaults::new(&cfg.faults),
                    cfg,
                    plugged: true,
                    open: false,
                    queue: VecDeque::new(),
                    hang_next_read: false,
                    hold_next_read: false,
                    next_fault: None,
                    queries: 0,
                })),
            },
        }
    }

    /// A handle for tests (faults, plugging, counters).
    pub fn handle(&self) -> TemperEmulatorHandle {
        self.handle.clone()
    }

    fn state(&self) -> MutexGuard<'_, State> {
        lock(&self.handle.state)
    }

    /// The reply to a reading query, or the fault's effect.
    fn answer_reading(&self, s: &mut State) -> Result<(), TemperError> {
        let n = s.queries;
        s.queries += 1;
        // Drawn at every query, so that the seed alone says which queries fire.
        let random = s.random.draw().first().map(|p| p.kind);
        let planned = emulator_faults::counted(&s.cfg.faults)
            .find(|p| p.after_queries == n)
            .map(|p| p.kind);
        let fault = s.next_fault.take().or(planned).or(random);
        let world_t = world::lock(&self.world).true_temperature_c(self.clock.now());
        let rh = s.cfg.humidity.then_some(s.cfg.relative_humidity_pct);
        let reply = match fault {
            None | Some(TemperFault::LateReply) => report::encode_reading(&Reading {
                temperature_c: world_t,
                relative_humidity_pct: rh,
            })?,
            Some(TemperFault::NoReply) => return Ok(()),
            Some(TemperFault::Hang) => {
                s.hang_next_read = true;
                return Ok(());
            }
            Some(TemperFault::Garbage) => [0x00, 0xde, 0xad, 0xbe, 0xef, 0x55, 0xaa, 0x00],
            Some(TemperFault::OutOfRange) => [0x80, 0x80, 0x27, 0x10, 0x13, 0x88, 0x00, 0x00],
            Some(TemperFault::SensorAbsent) => [0x80, 0x80, 0x4e, 0x20, 0x4e, 0x20, 0x00, 0x00],
            Some(TemperFault::Disconnect) => {
                s.plugged = false;
                s.open = false;
                s.queue.clear();
                return Err(gone(&s.cfg.path));
            }
        };
        s.hold_next_read = fault == Some(TemperFault::LateReply);
        s.queue.push_back(reply.to_vec());
        Ok(())
    }
}

fn gone(path: &str) -> TemperError {
    TemperError::Disconnected {
        device: path.to_owned(),
        reason: "the device is gone (unplugged)".into(),
    }
}

#[async_trait]
impl HidTransport for TemperEmulator {
    async fn open(
        &mut self,
        target: &HidTarget,
        _timeout: Duration,
    ) -> Result<HidDeviceInfo, TemperError> {
        let mut s = self.state();
        let info = s.cfg.device_info();
        if !s.plugged || !target.matches(&info) {
            return Err(TemperError::NotFound {
                wanted: target.to_string(),
            });
        }
        s.open = true;
        s.queue.clear();
        s.hang_next_read = false;
        s.hold_next_read = false;
        Ok(info)
    }

    async fn write_report(&mut self, report: &[u8], _timeout: Duration) -> Result<(), TemperError> {
        let mut s = self.state();
        if !s.plugged {
            return Err(gone(&s.cfg.path));
        }
        if !s.open {
            return Err(TemperError::NotOpen);
        }
        match Query::from_report(report) {
            Some(Query::Firmware) => {
                let reports = report::encode_firmware(&s.cfg.firmware);
                s.queue.extend(reports.iter().map(|r| r.to_vec()));
                Ok(())
            }
            Some(Query::Reading) => self.answer_reading(&mut s),
            None => Ok(()),
        }
    }

    async fn read_report(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TemperError> {
        let waits = !timeout.is_zero();
        let (next, hang, reply_time) = {
            let mut s = self.state();
            if !s.plugged {
                return Err(gone(&s.cfg.path));
            }
            if !s.open {
                return Err(TemperError::NotOpen);
            }
            let hang = waits && std::mem::take(&mut s.hang_next_read);
            // A late reply: this read sees nothing, the reply stays queued.
            let held = waits && std::mem::take(&mut s.hold_next_read);
            let reply_time =
                Duration::try_from_secs_f64(s.cfg.reply_time_ms / 1000.0).unwrap_or(Duration::ZERO);
            let next = if held { None } else { s.queue.pop_front() };
            (next, hang, reply_time)
        };
        if hang {
            std::future::pending::<()>().await;
        }
        match next {
            Some(r) => {
                if waits {
                    self.clock.advance(reply_time.min(timeout)).await;
                }
                Ok(Some(r))
            }
            None => {
                if waits {
                    tokio::time::sleep(timeout).await;
                }
                Ok(None)
            }
        }
    }

    fn close(&mut self) {
        let mut s = self.state();
        s.open = false;
        s.queue.clear();
        s.hang_next_read = false;
        s.hold_next_read = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_config_table_parses_and_is_checked() {
        let c: TemperEmulatorConfig = toml::from_str(
            r#"
            vendor_id = 0x1a86
            product_id = 0xe025
            firmware = "TEMPerGold_V3.3"
            humidity = false
            faults = [{ kind = "garbage", after_queries = 2 }, { kind = "disconnect" }]
            "#,
        )
        .unwrap();
        c.validate().unwrap();
        assert_eq!(c.faults[1].fault.after_queries, 0);
        assert_eq!(c.faults[0].fault.kind, TemperFault::Garbage);
        assert!(toml::from_str::<TemperEmulatorConfig>("bogus = 1").is_err());
        assert!(toml::from_str::<TemperEmulatorConfig>("faults = [{ kind = \"x\" }]").is_err());
        let c = TemperEmulatorConfig {
            relative_humidity_pct: 120.0,
            ..TemperEmulatorConfig::default()
        };
        let e = c.validate().unwrap_err();
        assert!(
            e.to_string()
                .starts_with("emulators.temper.relative_humidity_pct"),
            "{e}"
        );
        let c = TemperEmulatorConfig {
            firmware: "  ".into(),
            ..TemperEmulatorConfig::default()
        };
        assert!(c.validate().is_err());
    }

    fn emulator(cfg: TemperEmulatorConfig) -> TemperEmulator {
        let clock = Arc::new(SimClock::starting_now(0.0));
        let world = Arc::new(Mutex::new(world::World::new(
            &vinescan_protocol::config::WorldConfig::default(),
            1,
            Clock::now(clock.as_ref()),
        )));
        TemperEmulator::new(world, clock, cfg)
    }

    /// Which of 1000 reading queries got garbage from a random `garbage` from `seed`,
    /// and how many times it fired.
    async fn garbled_queries(probability: f64, seed: u64) -> (Vec<bool>, u64) {
        let plan = TemperFaultPlan {
            kind: TemperFault::Garbage,
            after_queries: 0,
        };
        let mut stick = emulator(TemperEmulatorConfig {
            faults: vec![EmulatorFault::random(plan, probability, seed)],
            ..TemperEmulatorConfig::default()
        });
        let t = Duration::from_secs(1);
        let target = HidTarget {
            vendor_id: default_vendor_id(),
            product_id: default_product_id(),
            interface: None,
            serial: None,
            path: None,
        };
        stick.open(&target, t).await.unwrap();
        let mut garbled = Vec::new();
        for _ in 0..1000 {
            stick.write_report(&report::QUERY_READING, t).await.unwrap();
            let r = stick.read_report(t).await.unwrap().expect("a reply");
            garbled.push(report::parse_reading(&r).is_err());
        }
        assert_eq!(stick.handle().sim_queries(), 1000);
        (garbled, stick.handle().sim_random_faults_fired())
    }

    #[tokio::test(start_paused = true)]
    async fn random_faults_from_the_config_follow_their_seed_and_probability() {
        let (a, fired) = garbled_queries(0.3, 1).await;
        assert_eq!(garbled_queries(0.3, 1).await.0, a, "the same seed");
        assert_ne!(garbled_queries(0.3, 2).await.0, a, "another seed");
        let n = a.iter().filter(|g| **g).count() as u64;
        assert_eq!(n, fired, "each firing garbles its own query");
        assert!((240..=360).contains(&n), "{n} of 1000 at p = 0.3");
    }

    #[test]
    fn bad_random_faults_name_their_key() {
        let bad = |faults: &str| {
            let c: TemperEmulatorConfig = toml::from_str(&format!("faults = {faults}")).unwrap();
            match c.validate() {
                Err(SimError::Config { key, .. }) => key,
                other => panic!("{faults}: {other:?}"),
            }
        };
        assert_eq!(
            bad(r#"[{ kind = "hang", after_queries = 1, probability = 0.5 }]"#),
            "emulators.temper.faults[0].probability"
        );
        assert_eq!(
            bad(r#"[{ kind = "hang" }, { kind = "garbage", probability = nan }]"#),
            "emulators.temper.faults[1].probability"
        );
        assert_eq!(
            bad(r#"[{ kind = "garbage", probability = 1.01, seed = 2 }]"#),
            "emulators.temper.faults[0].probability"
        );
    }
}
