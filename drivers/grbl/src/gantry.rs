//! [`GrblGantry`]: the [`Gantry`] trait over a GRBL 1.1 controller.
//!
//! The handle shares the [`Link`] (whose thread keeps GRBL's `ok` accounting) and a
//! tokio task per open port that polls `?`, reads every event, and publishes the
//! status. Calls send lines through the link and wait on what the task saw (status
//! reports, alarms, banners, the port closing), each wait with its own bound.

use crate::config::{secs, Expected, GrblConfig};
use crate::link::{realtime, Link, Reply};
use crate::report::{MachineState, Report};
use crate::GrblError;
use async_trait::async_trait;
use std::collections::BTreeMap;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::Duration;
use tokio::sync::watch;
use tokio::time::Instant;
use vinescan_drivers::{
    AlarmCode, DeviceError, DeviceInfo, DriverError, Gantry, GantryState, GantryStatus,
};
use vinescan_protocol::capture::{Envelope, Position};

#[path = "poll.rs"]
mod poll;
use poll::pump;

const DEVICE: &str = "gantry (grbl)";

/// A move the controller was given and has not finished (so a second one is `busy`
/// even before the status shows it).
#[derive(Debug, Clone, Copy)]
struct Motion {
    /// Machine target, if a point.
    target: Option<[f64; 2]>,
    /// When it was sent.
    since: Instant,
    /// Whether a status report showed the controller busy since.
    seen_busy: bool,
}

/// How long a move may stay `Idle` away from its target before it counts as ended
/// (GRBL starts motion within milliseconds of its `ok`).
const IDLE_GRACE: Duration = Duration::from_millis(1000);

/// How long closing the port may take before a re-open goes ahead anyway.
const CLOSE_WITHIN: Duration = Duration::from_secs(1);

/// What the pump saw, for the calls waiting on it.
#[derive(Debug, Clone, Default)]
struct Seen {
    /// Incremented on every status report.
    status_seq: u64,
    /// Link line number of the last status report.
    status_line: u64,
    /// The last report's state.
    state: Option<MachineState>,
    /// The last known machine position.
    machine: Option<[f64; 2]>,
    /// Incremented on every `ALARM:N`.
    alarm_seq: u64,
    /// The last `ALARM:N`.
    last_alarm: Option<u8>,
    /// Incremented on every banner (the controller restarted).
    banner_seq: u64,
    /// Set when the port closed.
    closed: Option<GrblError>,
    /// Set when no report arrived for `status_timeout_s` (outside homing).
    stalled: Option<Duration>,
    /// Incremented when the pump clears a motion that ended.
    motion_seq: u64,
    /// Incremented on every open: waits on the old port end.
    session: u64,
}

#[derive(Debug)]
struct Shared {
    link: Option<Link>,
    session: u64,
    travel_mm: [f64; 2],
    homing_enabled: bool,
    wco: Option<Vec<f64>>,
    alarm: Option<u8>,
    motion: Option<Motion>,
    homing: bool,
    firmware: Option<String>,
    /// GRBL said `[MSG:Reset to continue]` (a critical alarm): it ignores every line
    /// until a soft reset.
    needs_reset: bool,
}

#[derive(Debug)]
struct Inner {
    cfg: GrblConfig,
    port: String,
    status: watch::Sender<GantryStatus>,
    seen: watch::Sender<Seen>,
    shared: Mutex<Shared>,
    /// Serialises `open` and `reset`.
    open_lock: tokio::sync::Mutex<()>,
}

/// A GRBL 1.1 gantry on a serial port: a cheap handle ([`Clone`]) over the port's
/// link thread and polling task. See the crate docs for the GRBL habits it handles.
#[derive(Debug, Clone)]
pub struct GrblGantry {
    inner: Arc<Inner>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

fn wrap(action: impl Into<String>) -> impl FnOnce(GrblError) -> DeviceError {
    let action = action.into();
    move |e| DeviceError::from_driver(DEVICE, action, e)
}

fn finite(p: &Position) -> bool {
    p.x_mm.is_finite() && p.y_mm.is_finite()
}

impl GrblGantry {
    /// A driver for the controller `cfg` describes. No I/O: the port is opened by
    /// [`Gantry::open`]. `cfg` should have passed [`GrblConfig::validate`].
    pub fn new(cfg: GrblConfig) -> Self {
        let port = cfg.port.display().to_string();
        let travel_mm = cfg.assumed_travel_mm();
        let homing_enabled = cfg.expect.homing.unwrap_or(true);
        let initial = GantryStatus {
            state: GantryState::Alarm {
                code: AlarmCode::HomingRequired,
                message: "not opened yet: position unknown".into(),
            },
            position: Position::default(),
        };
        Self {
            inner: Arc::new(Inner {
                cfg,
                port,
                status: watch::Sender::new(initial),
                seen: watch::Sender::new(Seen::default()),
                shared: Mutex::new(Shared {
                    link: None,
                    session: 0,
                    travel_mm,
                    homing_enabled,
                    wco: None,
                    alarm: None,
                    motion: None,
                    homing: false,
                    firmware: None,
                    needs_reset: false,
                }),
                open_lock: tokio::sync::Mutex::new(()),
            }),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &GrblConfig {
        &self.inner.cfg
    }

    fn link(&self) -> Result<Link, GrblError> {
        lock(&self.inner.shared)
            .link
            .clone()
            .ok_or_else(|| GrblError::NotOpen {
                port: self.inner.port.clone(),
            })
    }

    fn to_machine(&self, p: Position) -> [f64; 2] {
        let o = self.inner.cfg.origin_mm;
        [p.x_mm + o[0], p.y_mm + o[1]]
    }

    fn to_rig(&self, m: [f64; 2]) -> Position {
        let o = self.inner.cfg.origin_mm;
        Position::new(m[0] - o[0], m[1] - o[1])
    }

    fn check_travel(&self, target: Position) -> Result<(), GrblError> {
        if !finite(&target) {
            return Err(GrblError::Invalid(format!(
                "target {target} is not a finite position"
            )));
        }
        let t = self.travel();
        if t.contains(&target) {
            return Ok(());
        }
        Err(GrblError::OutsideTravel {
            target: target.to_string(),
            x_min: t.x_min_mm,
            x_max: t.x_max_mm,
            y_min: t.y_min_mm,
            y_max: t.y_max_mm,
        })
    }

    /// Refuses while GRBL waits for a reset after a critical alarm (it would ignore
    /// the line, and the call would only time out).
    fn check_not_critical(&self) -> Result<(), GrblError> {
        if !lock(&self.inner.shared).needs_reset {
            return Ok(());
        }
        let code = match &self.inner.status.borrow().state {
            GantryState::Alarm { code, .. } => *code,
            _ => AlarmCode::Other(0),
        };
        Err(GrblError::Alarm {
            code,
            message: "the controller ignores commands until it is reset (critical alarm)".into(),
        })
    }

    /// Refuses unless the controller is idle with no motion pending.
    fn check_idle(&self) -> Result<(), GrblError> {
        self.check_not_critical()?;
        let state = self.inner.status.borrow().state.clone();
        match state {
            GantryState::Idle => {}
            GantryState::Alarm { code, message } => {
                return Err(GrblError::Alarm { code, message });
            }
            s => {
                return Err(GrblError::Busy {
                    state: format!("{s:?}"),
                })
            }
        }
        if lock(&self.inner.shared).motion.is_some() {
            return Err(GrblError::Busy {
                state: "finishing a move".into(),
            });
        }
        Ok(())
    }

    /// Sends `line` and waits for its reply within `limit`, ending early on an alarm,
    /// a restart or a closed port.
    async fn send(&self, line: &str, limit: Duration) -> Result<Reply, GrblError> {
        let link = self.link()?;
        let mut seen = self.inner.seen.subscribe();
        let base = seen.borrow_and_update().clone();
        let (id, reply) = link.submit(line)?;
        tokio::pin!(reply);
        let deadline = tokio::time::sleep(limit);
        tokio::pin!(deadline);
        loop {
            tokio::select! {
                r = &mut reply => return r.map_err(|_| self.closed())?,
                _ = &mut deadline => {
                    link.forget(id);
                    return Err(GrblError::NoReply {
                        port: self.inner.port.clone(),
                        line: line.to_owned(),
                        waited: limit,
                    })
                }
                c = seen.changed() => {
                    if c.is_err() {
                        return Err(self.closed());
                    }
                    let s = seen.borrow_and_update().clone();
                    if let Some(e) = s.closed {
                        return Err(e);
                    }
                    if s.alarm_seq != base.alarm_seq {
                        return Err(GrblError::alarm(s.last_alarm.unwrap_or(0)));
                    }
                }
            }
        }
    }

    /// Sends `line` and requires `ok`.
    async fn command(&self, line: &str, limit: Duration) -> Result<Reply, GrblError> {
        let r = self.send(line, limit).await?;
        match r.outcome {
            Ok(()) => Ok(r),
            Err(code) => Err(GrblError::Refused {
                line: line.to_owned(),
                code,
            }),
        }
    }

    fn closed(&self) -> GrblError {
        GrblError::Disconnected {
            port: self.inner.port.clone(),
            reason: "closed".into(),
        }
    }

    /// Waits within `limit` until `f` decides; `on_timeout` otherwise.
    async fn wait<T>(
        &self,
        limit: Duration,
        on_timeout: impl FnOnce() -> GrblError,
        mut f: impl FnMut(&Seen) -> Option<Result<T, GrblError>>,
    ) -> Result<T, GrblError> {
        let mut seen = self.inner.seen.subscribe();
        let deadline = Instant::now() + limit;
        loop {
            if let Some(r) = f(&seen.borrow_and_update()) {
                return r;
            }
            match tokio::time::timeout_at(deadline, seen.changed()).await {
                Ok(Ok(())) => {}
                Ok(Err(_)) => return Err(self.closed()),
                Err(_) => return Err(on_timeout()),
            }
        }
    }

    /// Asks for a status report and waits for it.
    async fn fresh_status(&self) -> Result<GantryStatus, GrblError> {
        self.status_after(0).await
    }

    /// Asks for a status report and waits for one received after link line `after`
    /// (a reply's [`Reply::line`]) as well as after the call.
    async fn status_after(&self, after: u64) -> Result<GantryStatus, GrblError> {
        let base = self.inner.seen.borrow().status_seq;
        let limit = secs(self.inner.cfg.status_timeout_s);
        let port = self.inner.port.clone();
        self.realtime_until(
            realtime::STATUS,
            limit,
            || GrblError::Stalled {
                port,
                waited: limit,
            },
            |s| s.status_seq > base && s.status_line > after,
        )
        .await?;
        Ok(self.inner.status.borrow().clone())
    }

    /// Sends the real-time byte `byte` and waits (within `limit`) until what the driver
    /// has seen satisfies `done`; a closed port ends the wait with its error.
    async fn realtime_until(
        &self,
        byte: u8,
        limit: Duration,
        on_timeout: impl FnOnce() -> GrblError,
        done: impl Fn(&Seen) -> bool,
    ) -> Result<(), GrblError> {
        self.link()?.realtime(byte)?;
        self.wait(limit, on_timeout, |s| {
            if let Some(e) = &s.closed {
                return Some(Err(e.clone()));
            }
            done(s).then_some(Ok(()))
        })
        .await
    }

    async fn do_open(&self) -> Result<(), GrblError> {
        let _serial = self.inner.open_lock.lock().await;
        let cfg = &self.inner.cfg;
        let old = lock(&self.inner.shared).link.take();
        if let Some(old) = old {
            old.close(CLOSE_WITHIN).await;
        }
        let session = {
            let mut sh = lock(&self.inner.shared);
            sh.link = None;
            sh.session += 1;
            sh.motion = None;
            sh.homing = false;
            sh.alarm = None;
            sh.wco = None;
            sh.needs_reset = false;
            sh.session
        };
        self.inner.seen.send_modify(|s| {
            s.closed = None;
            s.stalled = None;
            s.session += 1;
        });
        let port = self.inner.port.clone();
        let baud = cfg.baud;
        let opened = tokio::task::spawn_blocking(move || Link::open(&port, baud))
            .await
            .map_err(|_| GrblError::Disconnected {
                port: self.inner.port.clone(),
                reason: "opening was interrupted".into(),
            })?;
        let (link, events) = opened?;
        lock(&self.inner.shared).link = Some(link.clone());
        tokio::spawn(pump(
            Arc::downgrade(&self.inner),
            session,
            link.clone(),
            events,
        ));
        let r = self.handshake(&link).await;
        if r.is_err() {
            {
                let mut sh = lock(&self.inner.shared);
                if sh.session == session {
                    sh.link = None;
                    sh.session += 1;
                }
            }
            link.close(CLOSE_WITHIN).await;
        }
        r
    }

    async fn handshake(&self, link: &Link) -> Result<(), GrblError> {
        let cfg = &self.inner.cfg;
        let wait_s = secs(cfg.banner_timeout_s);
        let base = self.inner.seen.borrow().clone();
        if cfg.reset_on_open {
            link.realtime(realtime::RESET)?;
            let port = self.inner.port.clone();
            self.wait(
                wait_s,
                || GrblError::NoBanner {
                    port,
                    waited: wait_s,
                },
                |s| {
                    if let Some(e) = &s.closed {
                        return Some(Err(e.clone()));
                    }
                    (s.banner_seq > base.banner_seq).then_some(Ok(()))
                },
            )
            .await?;
        }
        let reply = self.command("$$", secs(cfg.reply_timeout_s)).await?;
        let settings: BTreeMap<u16, String> = reply
            .lines
            .into_iter()
            .filter_map(|r| match r {
                Report::Setting { number, value } => Some((number, value)),
                _ => None,
            })
            .collect();
        for (number, name, want) in cfg.expect.list() {
            let got = settings.get(&number);
            if !got.is_some_and(|v| want.matches(v)) {
                return Err(GrblError::SettingMismatch {
                    number,
                    name,
                    expected: want.to_string(),
                    reported: got.cloned().unwrap_or_else(|| "missing".into()),
                });
            }
        }
        {
            let mut sh = lock(&self.inner.shared);
            let num = |n: u16| settings.get(&n).and_then(|v| v.parse::<f64>().ok());
            if let (Some(x), Some(y)) = (num(130), num(131)) {
                if x > 0.0 && y > 0.0 {
                    sh.travel_mm = [x, y];
                }
            }
            if let Some(h) = settings.get(&22) {
                sh.homing_enabled = Expected::Flag(true).matches(h);
            }
        }
        match self
            .send("G21 G90", secs(cfg.reply_timeout_s))
            .await?
            .outcome
        {
            // Refused in alarm (error:9); GRBL starts in G21 G90 anyway, and every
            // motion line carries them again.
            Ok(()) | Err(9) => {}
            Err(code) => {
                return Err(GrblError::Refused {
                    line: "G21 G90".into(),
                    code,
                })
            }
        }
        self.read_offsets().await?;
        self.read_version().await;
        self.fresh_status().await?;
        Ok(())
    }

    /// Reads the build version from `$I` (`[VER:1.1h.20190830:]`) for
    /// [`Gantry::info`]; a controller that does not answer keeps the banner's.
    async fn read_version(&self) {
        let Ok(reply) = self
            .command("$I", secs(self.inner.cfg.reply_timeout_s))
            .await
        else {
            return;
        };
        let version = reply.lines.iter().find_map(|r| match r {
            Report::Version(v) => v.split(':').next().map(str::to_owned),
            _ => None,
        });
        if let Some(v) = version.filter(|v| !v.is_empty()) {
            lock(&self.inner.shared).firmware = Some(format!("Grbl {v}"));
        }
    }

    /// Reads the work coordinate offset from `$#` (G54 + G92; G54 is GRBL's default
    /// system, the only one this driver uses), so that `WPos`-only reports (`$10=0`)
    /// convert before GRBL's first `WCO:`.
    async fn read_offsets(&self) -> Result<(), GrblError> {
        let reply = self
            .command("$#", secs(self.inner.cfg.reply_timeout_s))
            .await?;
        let find = |name: &str| {
            reply.lines.iter().find_map(|r| match r {
                Report::Parameter {
                    name: n, values, ..
                } if n == name => Some(values.clone()),
                _ => None,
            })
        };
        if let (Some(g54), Some(g92)) = (find("G54"), find("G92")) {
            let wco: Vec<f64> = g54.iter().zip(&g92).map(|(a, b)| a + b).collect();
            if wco.len() >= 2 {
                lock(&self.inner.shared).wco = Some(wco);
            }
        }
        Ok(())
    }

    /// Waits for the pending move to `target` (machine) to end idle there.
    /// Waits until a status report after line `after` shows Idle at `target`. `base` is
    /// what the driver had seen before the move was sent, so an alarm or a reset that
    /// arrived together with the move's `ok` still ends the wait.
    async fn arrive(
        &self,
        target: [f64; 2],
        after: u64,
        bound: Duration,
        base: Seen,
    ) -> Result<Position, GrblError> {
        let tol = self.inner.cfg.arrival_tolerance_mm;
        let at = |m: [f64; 2]| (m[0] - target[0]).hypot(m[1] - target[1]) <= tol;
        let mut seen = self.inner.seen.subscribe();
        let mut deadline = Instant::now() + bound;
        let mut last = Instant::now();
        loop {
            let s = seen.borrow_and_update().clone();
            if let Some(e) = s.closed {
                return Err(e);
            }
            if s.alarm_seq != base.alarm_seq {
                return Err(GrblError::alarm(s.last_alarm.unwrap_or(0)));
            }
            if s.session != base.session {
                return Err(GrblError::Disconnected {
                    port: self.inner.port.clone(),
                    reason: "re-opened during the move".into(),
                });
            }
            if s.banner_seq != base.banner_seq {
                return Err(GrblError::Alarm {
                    code: AlarmCode::AbortCycle,
                    message: "controller reset during the move; position lost, re-home".into(),
                });
            }
            if let Some(waited) = s.stalled {
                return Err(GrblError::Stalled {
                    port: self.inner.port.clone(),
                    waited,
                });
            }
            if s.status_line > after && s.state == Some(MachineState::Alarm) {
                return Err(GrblError::alarm(s.last_alarm.unwrap_or(0)));
            }
            if s.status_line > after && s.state == Some(MachineState::Idle) {
                match s.machine {
                    Some(m) if at(m) => return Ok(self.to_rig(m)),
                    Some(m) if s.motion_seq != base.motion_seq => {
                        return Err(GrblError::MissedTarget {
                            at: self.to_rig(m).to_string(),
                            target: self.to_rig(target).to_string(),
                        })
                    }
                    _ => {}
                }
            }
            let now = Instant::now();
            if matches!(s.state, Some(MachineState::Hold(_) | MachineState::Door(_))) {
                // Time held does not count against the move.
                deadline += now - last;
            }
            last = now;
            let slice = deadline.min(now + Duration::from_millis(250));
            match tokio::time::timeout_at(slice, seen.changed()).await {
                Ok(Ok(())) => {}
                Ok(Err(_)) => return Err(self.closed()),
                Err(_) if Instant::now() >= deadline => {
                    return Err(GrblError::NoReply {
                        port: self.inner.port.clone(),
                        line: "idle at the target".into(),
                        waited: bound,
                    })
                }
                Err(_) => {}
            }
        }
    }

    fn begin_motion(&self, target: Option<[f64; 2]>) {
        lock(&self.inner.shared).motion = Some(Motion {
            target,
            since: Instant::now(),
            seen_busy: false,
        });
    }

    fn end_motion(&self) {
        lock(&self.inner.shared).motion = None;
    }

    async fn do_move(&self, target: Position, feed: f64) -> Result<Position, GrblError> {
        check_feed(feed)?;
        self.check_travel(target)?;
        self.link()?;
        self.check_idle()?;
        let m = self.to_machine(target);
        let line = format!("G21 G90 G53 G1 X{:.3} Y{:.3} F{:.1}", m[0], m[1], feed);
        let from = self.inner.seen.borrow().machine.unwrap_or(m);
        let dist = (m[0] - from[0]).hypot(m[1] - from[1]);
        let bound = secs(dist / feed * 60.0 * 3.0 + 30.0);
        self.begin_motion(Some(m));
        let base = self.inner.seen.borrow().clone();
        let reply = match self
            .command(&line, secs(self.inner.cfg.reply_timeout_s))
            .await
        {
            Ok(r) => r,
            Err(e) => {
                self.end_motion();
                return Err(e);
            }
        };
        // Ask at once rather than at the next poll: a short move may be over already.
        let _ = self.realtime(realtime::STATUS);
        self.arrive(m, reply.line, bound, base).await
    }

    async fn do_home(&self) -> Result<Position, GrblError> {
        self.link()?;
        if self.check_not_critical().is_err() {
            // GRBL reads no line after a hard or soft limit alarm until it is reset;
            // homing is what the reset asks for next, so reset first.
            self.do_reset().await?;
        }
        let state = self.inner.status.borrow().state.clone();
        if !matches!(state, GantryState::Idle | GantryState::Alarm { .. }) {
            return Err(GrblError::Busy {
                state: format!("{state:?}"),
            });
        }
        {
            let mut sh = lock(&self.inner.shared);
            sh.homing = true;
            sh.motion = Some(Motion {
                target: None,
                since: Instant::now(),
                seen_busy: false,
            });
        }
        self.inner.seen.send_modify(|s| s.stalled = None);
        // Homing from now on, even on boards that stay silent until it ends.
        self.inner
            .status
            .send_modify(|s| s.state = GantryState::Homing);
        let r = self
            .command("$H", secs(self.inner.cfg.homing_timeout_s))
            .await;
        {
            let mut sh = lock(&self.inner.shared);
            sh.homing = false;
            sh.motion = None;
            sh.alarm = None;
        }
        let reply = r.map_err(|e| match e {
            GrblError::Flushed { .. } => GrblError::Alarm {
                code: AlarmCode::HomingFail,
                message: "controller reset during homing".into(),
            },
            e => e,
        })?;
        let s = self.status_after(reply.line).await?;
        match s.state {
            GantryState::Idle => Ok(s.position),
            GantryState::Alarm { code, message } => Err(GrblError::Alarm { code, message }),
            other => Err(GrblError::Protocol(format!(
                "homing answered ok but the controller is {other:?}"
            ))),
        }
    }

    async fn do_jog(&self, target: Position, feed: f64) -> Result<(), GrblError> {
        check_feed(feed)?;
        self.check_travel(target)?;
        self.link()?;
        self.check_idle()?;
        let m = self.to_machine(target);
        let line = format!("$J=G53 G21 G90 X{:.3} Y{:.3} F{:.1}", m[0], m[1], feed);
        self.begin_motion(Some(m));
        let r = self
            .command(&line, secs(self.inner.cfg.reply_timeout_s))
            .await;
        if r.is_err() {
            self.end_motion();
        }
        r.map(|_| ())
    }

    async fn do_unlock(&self) -> Result<(), GrblError> {
        self.link()?;
        let state = self.inner.status.borrow().state.clone();
        let GantryState::Alarm { code, message } = state else {
            return Ok(());
        };
        self.check_not_critical()?;
        if code.position_lost() {
            return Err(GrblError::Alarm {
                code,
                message: format!("{message}; the position is lost: home ($H) instead of unlocking"),
            });
        }
        self.command("$X", secs(self.inner.cfg.reply_timeout_s))
            .await?;
        lock(&self.inner.shared).alarm = None;
        self.fresh_status().await.map(|_| ())
    }

    async fn do_reset(&self) -> Result<(), GrblError> {
        let _serial = self.inner.open_lock.lock().await;
        let base = self.inner.seen.borrow().banner_seq;
        let wait_s = secs(self.inner.cfg.banner_timeout_s);
        let port = self.inner.port.clone();
        self.realtime_until(
            realtime::RESET,
            wait_s,
            || GrblError::NoBanner {
                port,
                waited: wait_s,
            },
            |s| s.banner_seq > base,
        )
        .await?;
        self.fresh_status().await.map(|_| ())
    }

    async fn do_work_offset(&self, w: Position) -> Result<(), GrblError> {
        if !finite(&w) {
            return Err(GrblError::Invalid(format!(
                "work position {w} is not finite"
            )));
        }
        self.link()?;
        self.check_idle()?;
        let line = format!("G10 L20 P1 X{:.3} Y{:.3}", w.x_mm, w.y_mm);
        self.command(&line, secs(self.inner.cfg.reply_timeout_s))
            .await?;
        self.read_offsets().await
    }

    fn realtime(&self, byte: u8) -> Result<(), GrblError> {
        self.link()?.realtime(byte)
    }
}

fn check_feed(feed: f64) -> Result<(), GrblError> {
    if feed.is_finite() && feed > 0.0 && feed <= 100_000.0 {
        Ok(())
    } else {
        Err(GrblError::Invalid(format!(
            "feed rate must be above 0 and at most 100000 mm/min, got {feed}"
        )))
    }
}

#[async_trait]
impl Gantry for GrblGantry {
    fn info(&self) -> DeviceInfo {
        DeviceInfo {
            role: "gantry".into(),
            kind: "grbl".into(),
            model: format!("GRBL controller on {}", self.inner.port),
            serial: None,
            firmware: lock(&self.inner.shared).firmware.clone(),
        }
    }

    /// From `$130`/`$131` after open (GRBL's machine space is −travel…0 per axis),
    /// before from `expect.travel_mm` or [`crate::config::DEFAULT_TRAVEL_MM`]; minus
    /// `origin_mm`.
    fn travel(&self) -> Envelope {
        let t = lock(&self.inner.shared).travel_mm;
        let o = self.inner.cfg.origin_mm;
        Envelope {
            x_min_mm: -t[0] - o[0],
            x_max_mm: -o[0],
            y_min_mm: -t[1] - o[1],
            y_max_mm: -o[1],
        }
    }

    fn watch_status(&self) -> watch::Receiver<GantryStatus> {
        self.inner.status.subscribe()
    }

    async fn open(&self) -> Result<(), DeviceError> {
        self.do_open()
            .await
            .map_err(wrap(format!("opening {}", self.inner.port)))
    }

    async fn home(&self) -> Result<Position, DeviceError> {
        self.do_home().await.map_err(wrap("homing"))
    }

    async fn move_to(&self, target: Position, feed_mm_min: f64) -> Result<Position, DeviceError> {
        self.do_move(target, feed_mm_min)
            .await
            .map_err(wrap(format!("moving to {target}")))
    }

    async fn status(&self) -> Result<GantryStatus, DeviceError> {
        match self.fresh_status().await {
            // Some boards do not answer `?` while homing: the last status stands.
            Err(GrblError::Stalled { .. }) if lock(&self.inner.shared).homing => {
                Ok(self.inner.status.borrow().clone())
            }
            r => r.map_err(wrap("reading status")),
        }
    }

    async fn hold(&self) -> Result<(), DeviceError> {
        let idle = self.inner.status.borrow().state == GantryState::Idle
            && lock(&self.inner.shared).motion.is_none();
        if idle {
            // A no-op at rest (GRBL would enter `Hold:0` and want `~`).
            return self.link().map(|_| ()).map_err(wrap("holding"));
        }
        self.realtime(realtime::HOLD).map_err(wrap("holding"))
    }

    async fn cycle_resume(&self) -> Result<(), DeviceError> {
        self.realtime(realtime::RESUME)
            .map_err(wrap("resuming the cycle"))
    }

    async fn jog(&self, target: Position, feed_mm_min: f64) -> Result<(), DeviceError> {
        self.do_jog(target, feed_mm_min)
            .await
            .map_err(wrap(format!("jogging to {target}")))
    }

    async fn jog_cancel(&self) -> Result<(), DeviceError> {
        self.realtime(realtime::JOG_CANCEL)
            .map_err(wrap("cancelling the jog"))
    }

    async fn set_work_offset(&self, work_position: Position) -> Result<(), DeviceError> {
        self.do_work_offset(work_position)
            .await
            .map_err(wrap(format!("setting the work offset to {work_position}")))
    }

    async fn unlock(&self) -> Result<(), DeviceError> {
        self.do_unlock().await.map_err(wrap("unlocking"))
    }

    async fn reset(&self) -> Result<(), DeviceError> {
        self.do_reset().await.map_err(wrap("resetting"))
    }
}

impl DriverError for crate::report::ParseError {
    fn kind(&self) -> vinescan_drivers::ErrorKind {
        vinescan_drivers::ErrorKind::Protocol
    }
}

#[cfg(test)]
#[path = "gantry_tests.rs"]
mod tests;
