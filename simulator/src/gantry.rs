//! The simulated 2-axis gantry, a stand-in for the GRBL 1.1 controller.
//!
//! [`SimGantry`] is a cheap handle over a background tokio task that plays the
//! controller's motion (spawned on the first call that needs it, so a rig can be built
//! outside a runtime; spawned again if its runtime went away). Moves follow a symmetric
//! trapezoidal velocity profile along the straight line to the target
//! ([`trapezoid_move_time`]): accelerate at `devices.gantry.acceleration_mm_s2` up to the
//! requested feed, cruise, decelerate; short moves never reach the feed. The task plays
//! the profile in steps of [`MOTION_STEP`] of simulated time: each step advances the
//! simulated clock, puts the world's vine where the carriage now is, and updates the
//! status watch, then sleeps the step scaled by `sim.time_scale` (at scale 0 it only
//! yields, so a move still completes at once in real time, and the clock still advances
//! by the move's full duration). Positions are reported quantised to the thesis gantry's
//! 0.025 mm resolution.
//!
//! Real-time commands act on the motion in flight: [`Gantry::hold`] decelerates along
//! the path to `Hold { complete: false }` then `Hold { complete: true }` (position
//! kept), [`Gantry::cycle_resume`] continues to the target, [`Gantry::jog_cancel`]
//! decelerates a jog to `Idle`, and [`Gantry::reset`] stops at once.
//!
//! Differences from the real device:
//! - No planner buffer: one motion at a time. `move_to`, `jog` and `home` are refused
//!   with `busy` unless the controller is idle (GRBL would queue them), so a jog cannot
//!   be extended by another one while it runs.
//! - `move_to` returns when the simulated motion ends; there is no serial line, so no
//!   `ok` to count, and dropping its future never loses anything.
//! - A hold during homing holds the homing cycle (GRBL ignores `!` while homing; only
//!   a reset stops it), and `cycle_resume` continues it.
//! - A hold while idle is a no-op (GRBL 1.1 enters `Hold:0`, needing `~`).
//! - Alarms come from [`SimGantry::sim_alarm`] (which stops motion at once, as a limit
//!   switch would), from [`Gantry::reset`] and from re-opening after a disconnect (GRBL
//!   resets when its port reopens and, with homing enabled, wants `$H`). A reset during
//!   motion is [`AlarmCode::AbortCycle`] ([`AlarmCode::HomingFail`] while homing), a
//!   reset at rest is [`AlarmCode::EStop`]: this simulator treats every reset as an
//!   e-stop that loses the position, while GRBL keeps it after a reset at rest. Alarms
//!   lock motion until [`Gantry::unlock`] (GRBL `$X`, refused when the position was
//!   lost) or [`Gantry::home`] (GRBL `$H`).
//! - A disconnect ([`SimGantry::sim_disconnect`], or an injected `disconnected` fault)
//!   stops the carriage where it is and ends a pending `move_to` with `disconnected`.
//! - Homing moves to (0, 0) at the configured feed rate, no switch search.
//! - The work offset (`G10 L20 P1`) is only stored ([`SimGantry::sim_work_offset`]):
//!   the trait never sends work coordinates.
//! - The vine does not swing after a move.
//! - Failed calls take no simulated time. The status watch changes on every motion
//!   step (a real driver updates it at its `?` polling rate).

use crate::clock::SimClock;
use crate::faults::FaultInjector;
use crate::world::{self, SharedWorld};
use crate::SimError;
use async_trait::async_trait;
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::Duration;
use tokio::sync::{oneshot, watch, Notify};
use tokio::task::JoinHandle;
use vinescan_drivers::{
    AlarmCode, DeviceError, DeviceInfo, DriverError, ErrorKind, Gantry, GantryState, GantryStatus,
};
use vinescan_protocol::capture::{Envelope, Position};

/// Reported position resolution, mm (thesis ch. 3 §2.1).
pub const RESOLUTION_MM: f64 = 0.025;

/// Simulated time of one step of the motion task.
pub const MOTION_STEP: Duration = Duration::from_millis(20);

const DEVICE: &str = "gantry (sim)";

pub use vinescan_protocol::preflight::trapezoid_move_time;

fn quantise(p: Position) -> Position {
    let q = |v: f64| (v / RESOLUTION_MM).round() * RESOLUTION_MM;
    Position::new(q(p.x_mm), q(p.y_mm))
}

use crate::profile::Profile;

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// One leg of motion along a straight line, played step by step.
#[derive(Debug, Clone)]
struct Segment {
    from: Position,
    dir: [f64; 2],
    profile: Profile,
    /// Simulated duration; the steps add up to exactly this.
    total: Duration,
    elapsed: Duration,
    /// Real instant and simulated elapsed time the real sleeps are measured from, set
    /// at the leg's first step (or when a new task takes it over).
    real_start: Option<(tokio::time::Instant, Duration)>,
}

impl Segment {
    /// From rest at `from` to rest at `to` at up to `feed_mm_min`.
    fn to(from: Position, to: Position, feed_mm_min: f64, accel: f64) -> Segment {
        let length = from.distance_to(&to);
        let dir = if length > 0.0 {
            [
                (to.x_mm - from.x_mm) / length,
                (to.y_mm - from.y_mm) / length,
            ]
        } else {
            [0.0, 0.0]
        };
        Segment {
            from,
            dir,
            profile: Profile::trapezoid(length, feed_mm_min / 60.0, accel),
            total: trapezoid_move_time(length, feed_mm_min, accel),
            elapsed: Duration::ZERO,
            real_start: None,
        }
    }

    fn point(&self, s: f64) -> Position {
        Position::new(
            self.from.x_mm + self.dir[0] * s,
            self.from.y_mm + self.dir[1] * s,
        )
    }

    /// True position and speed now.
    fn now(&self) -> (Position, f64) {
        if self.elapsed >= self.total {
            return (self.point(self.profile.length), 0.0);
        }
        let (s, v) = self.profile.at(self.elapsed.as_secs_f64());
        (self.point(s), v)
    }

    /// The leg that brings this one to rest on its line from where it is now.
    fn stopping(&self, accel: f64) -> Segment {
        let (s, v) = if self.elapsed >= self.total {
            (self.profile.length, 0.0)
        } else {
            self.profile.at(self.elapsed.as_secs_f64())
        };
        let profile = Profile::stop(v, self.profile.length - s, accel);
        Segment {
            from: self.point(s),
            dir: self.dir,
            profile,
            total: profile.duration(),
            elapsed: Duration::ZERO,
            real_start: None,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Move,
    Jog,
    Home,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// On the way to the target.
    Running,
    /// Decelerating to a stop: into a hold (`true`) or, for a cancelled jog, to idle.
    Stopping { hold: bool },
    /// Stopped in a hold, waiting for cycle resume.
    Held,
}

/// The motion in flight.
#[derive(Debug)]
struct Motion {
    kind: Kind,
    /// Quantised target.
    target: Position,
    feed_mm_min: f64,
    phase: Phase,
    seg: Segment,
    /// The pending `move_to` / `home`, if its future is still there.
    done: Option<oneshot::Sender<Result<Position, SimError>>>,
}

impl Motion {
    fn running_state(&self) -> GantryState {
        match self.kind {
            Kind::Move => GantryState::Moving,
            Kind::Jog => GantryState::Jog,
            Kind::Home => GantryState::Homing,
        }
    }

    fn end(&mut self, r: Result<Position, SimError>) {
        if let Some(done) = self.done.take() {
            // A dropped future is not waiting any more: nothing to tell.
            let _ = done.send(r);
        }
    }
}

/// The controller's state, behind one lock.
#[derive(Debug)]
struct Core {
    state: GantryState,
    connected: bool,
    faults: FaultInjector,
    motion: Option<Motion>,
    /// G54 origin in machine coordinates (GRBL `WCO`).
    work_offset: Position,
}

/// What the handle and the motion task share.
#[derive(Debug)]
struct Inner {
    world: SharedWorld,
    clock: Arc<SimClock>,
    travel: Envelope,
    home_feed_mm_min: f64,
    accel_mm_s2: f64,
    core: Mutex<Core>,
    wake: Notify,
    status: watch::Sender<GantryStatus>,
    task: Mutex<Option<JoinHandle<()>>>,
}

/// A simulated gantry carrying the rig's vine: a handle over the task that plays its
/// motion. Dropping the handle stops the task (and the carriage where it is).
pub struct SimGantry {
    inner: Arc<Inner>,
}

impl std::fmt::Debug for SimGantry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimGantry")
            .field("status", &*self.inner.status.borrow())
            .field("travel", &self.inner.travel)
            .finish_non_exhaustive()
    }
}

impl Drop for SimGantry {
    fn drop(&mut self) {
        if let Some(task) = lock(&self.inner.task).take() {
            task.abort();
        }
    }
}

/// How a motion request started.
enum Started {
    /// Nothing to move: already there.
    Done(Position),
    /// Under way; the receiver hears how it ended (none for a jog).
    Pending(Option<oneshot::Receiver<Result<Position, SimError>>>),
    /// An injected hang: the controller never answers; the carriage stays where it is.
    Hang,
}

fn wrap(action: impl Into<String>) -> impl Fn(SimError) -> DeviceError {
    let action = action.into();
    move |e| DeviceError::from_driver(DEVICE, action.clone(), e)
}

fn state_name(s: &GantryState) -> String {
    format!("{s:?}")
}

impl SimGantry {
    pub(crate) fn new(
        world: SharedWorld,
        clock: Arc<SimClock>,
        travel: Envelope,
        home_feed_mm_min: f64,
        accel_mm_s2: f64,
        faults: FaultInjector,
    ) -> Self {
        let position = world::lock(&world).gantry_position();
        let status = watch::Sender::new(GantryStatus {
            state: GantryState::Idle,
            position,
        });
        Self {
            inner: Arc::new(Inner {
                world,
                clock,
                travel,
                home_feed_mm_min,
                accel_mm_s2,
                core: Mutex::new(Core {
                    state: GantryState::Idle,
                    connected: true,
                    faults,
                    motion: None,
                    work_offset: Position::default(),
                }),
                wake: Notify::new(),
                status,
                task: Mutex::new(None),
            }),
        }
    }

    /// Puts the controller in alarm `code` with `reason` (as a limit switch would),
    /// stopping any motion at once (a pending `move_to` fails with `alarm`). Moves fail
    /// with `alarm` until [`Gantry::unlock`] (if the position is kept) or
    /// [`Gantry::home`].
    pub fn sim_alarm(&self, code: AlarmCode, reason: impl Into<String>) {
        let reason = reason.into();
        let mut core = lock(&self.inner.core);
        self.inner.abort_motion(
            &mut core,
            SimError::Alarm {
                reason: reason.clone(),
            },
        );
        core.state = GantryState::Alarm {
            code,
            message: reason,
        };
        self.inner.publish(&core);
    }

    /// Pulls the cable: the carriage stops where it is, a pending `move_to` fails with
    /// `disconnected`, and every call fails with `disconnected` until [`Gantry::open`],
    /// after which the controller wants homing.
    pub fn sim_disconnect(&self) {
        let mut core = lock(&self.inner.core);
        self.inner.disconnect(&mut core);
    }

    /// Makes the next [`Gantry::move_to`] fail with `kind` (once).
    pub fn sim_fail_next(&self, kind: ErrorKind) {
        lock(&self.inner.core).faults.fail_next(kind);
    }

    /// Moves attempted so far, failed ones included (the count `sim.faults` uses).
    pub fn sim_moves(&self) -> u64 {
        lock(&self.inner.core).faults.calls()
    }

    /// The work offset last set by [`Gantry::set_work_offset`]: the G54 origin in
    /// machine coordinates (GRBL's `WCO`), (0, 0) at first.
    pub fn sim_work_offset(&self) -> Position {
        lock(&self.inner.core).work_offset
    }

    /// The world this gantry moves.
    pub fn sim_world(&self) -> SharedWorld {
        Arc::clone(&self.inner.world)
    }

    /// Makes sure the motion task runs in the current runtime.
    fn ensure_task(&self) -> Result<(), SimError> {
        let mut task = lock(&self.inner.task);
        if task.as_ref().is_some_and(|t| !t.is_finished()) {
            return Ok(());
        }
        let rt = tokio::runtime::Handle::try_current()
            .map_err(|e| SimError::MotionTask(format!("cannot start it: {e}")))?;
        *task = Some(rt.spawn(run(Arc::clone(&self.inner))));
        Ok(())
    }

    /// Validates and starts a motion of `kind` to `target`.
    fn start(&self, kind: Kind, target: Position, feed_mm_min: f64) -> Result<Started, SimError> {
        let inner = &self.inner;
        let mut core = lock(&inner.core);
        check_connected(&core)?;
        if kind == Kind::Move {
            match core.faults.check_call() {
                Ok(false) => {}
                Ok(true) => return Ok(Started::Hang),
                Err(e) => {
                    if e.kind() == ErrorKind::Disconnected {
                        inner.disconnect(&mut core);
                    }
                    return Err(e);
                }
            }
        }
        if let GantryState::Alarm { message, .. } = &core.state {
            if kind != Kind::Home {
                return Err(SimError::Alarm {
                    reason: message.clone(),
                });
            }
        }
        if kind != Kind::Home {
            check_travel(&inner.travel, target)?;
            if !(feed_mm_min.is_finite() && feed_mm_min > 0.0) {
                return Err(SimError::InvalidArgument(format!(
                    "feed {feed_mm_min} mm/min must be positive"
                )));
            }
        }
        if !matches!(core.state, GantryState::Idle | GantryState::Alarm { .. }) {
            return Err(SimError::NotIdle {
                state: state_name(&core.state),
            });
        }
        let from = world::lock(&inner.world).gantry_position();
        let target = quantise(target);
        let seg = Segment::to(from, target, feed_mm_min, inner.accel_mm_s2);
        if seg.total.is_zero() {
            world::lock(&inner.world).set_gantry_position(target);
            core.state = GantryState::Idle;
            inner.publish(&core);
            return Ok(Started::Done(target));
        }
        self.ensure_task()?;
        let (done, rx) = if kind == Kind::Jog {
            (None, None)
        } else {
            let (tx, rx) = oneshot::channel();
            (Some(tx), Some(rx))
        };
        let motion = Motion {
            kind,
            target,
            feed_mm_min,
            phase: Phase::Running,
            seg,
            done,
        };
        core.state = motion.running_state();
        core.motion = Some(motion);
        inner.publish(&core);
        inner.wake.notify_one();
        Ok(Started::Pending(rx))
    }

    /// Runs a motion to its end.
    async fn motion(
        &self,
        kind: Kind,
        target: Position,
        feed_mm_min: f64,
    ) -> Result<Position, SimError> {
        match self.start(kind, target, feed_mm_min)? {
            Started::Done(p) => Ok(p),
            Started::Hang => crate::faults::hang().await,
            Started::Pending(None) => Ok(target),
            Started::Pending(Some(rx)) => rx.await.unwrap_or_else(|_| {
                Err(SimError::MotionTask(
                    "it ended before the motion did (its runtime shut down?)".into(),
                ))
            }),
        }
    }
}

fn check_connected(core: &Core) -> Result<(), SimError> {
    if core.connected {
        Ok(())
    } else {
        Err(SimError::Disconnected)
    }
}

fn check_travel(e: &Envelope, t: Position) -> Result<(), SimError> {
    for (axis, v, lo, hi) in [
        ("x", t.x_mm, e.x_min_mm, e.x_max_mm),
        ("y", t.y_mm, e.y_min_mm, e.y_max_mm),
    ] {
        if !v.is_finite() {
            return Err(SimError::InvalidArgument(format!(
                "target {axis} = {v} is not a number"
            )));
        }
        if v < lo - 1e-9 || v > hi + 1e-9 {
            return Err(SimError::OutsideTravel {
                axis,
                target_mm: v,
                min_mm: lo,
                max_mm: hi,
            });
        }
    }
    Ok(())
}

impl Inner {
    /// Sends the current status to the watch (if it changed).
    fn publish(&self, core: &Core) {
        let now = GantryStatus {
            state: core.state.clone(),
            position: world::lock(&self.world).gantry_position(),
        };
        self.status.send_if_modified(|s| {
            let changed = *s != now;
            if changed {
                *s = now;
            }
            changed
        });
    }

    fn place(&self, p: Position) {
        world::lock(&self.world).set_gantry_position(quantise(p));
    }

    /// Ends the motion in flight at once where the carriage is, failing its waiter with
    /// `why`. Returns the motion's kind and whether it was moving.
    fn abort_motion(&self, core: &mut Core, why: SimError) -> Option<(Kind, bool)> {
        let mut m = core.motion.take()?;
        let (p, _) = m.seg.now();
        self.place(p);
        m.end(Err(why));
        Some((m.kind, m.phase != Phase::Held))
    }

    fn disconnect(&self, core: &mut Core) {
        self.abort_motion(core, SimError::Disconnected);
        core.connected = false;
    }

    /// Plays one step of the motion in flight. `None`: nothing to play (idle or held);
    /// otherwise the real instant to wait for (none at time scale 0).
    fn step(&self) -> Option<Option<tokio::time::Instant>> {
        let mut core = lock(&self.core);
        let m = core.motion.as_mut()?;
        if m.phase == Phase::Held {
            return None;
        }
        if m.seg.elapsed >= m.seg.total {
            self.finish(&mut core);
            return Some(None);
        }
        let before = m.seg.elapsed;
        let (start, base) = *m
            .seg
            .real_start
            .get_or_insert_with(|| (tokio::time::Instant::now(), before));
        let dt = MOTION_STEP.min(m.seg.total - m.seg.elapsed);
        m.seg.elapsed += dt;
        self.clock.sim_advance_now(dt);
        let (p, _) = m.seg.now();
        let elapsed = m.seg.elapsed;
        self.place(p);
        self.publish(&core);
        let scale = self.clock.time_scale();
        Some((scale > 0.0).then(|| start + (elapsed - base).mul_f64(scale)))
    }

    /// Ends the current leg if it is over: at the target (idle, the waiter told), in a
    /// completed hold, or idle after a cancelled jog.
    fn finish(&self, core: &mut Core) {
        let Some(m) = core.motion.as_mut() else {
            return;
        };
        if m.phase == Phase::Held || m.seg.elapsed < m.seg.total {
            return;
        }
        match m.phase {
            Phase::Running => {
                let target = m.target;
                world::lock(&self.world).set_gantry_position(target);
                m.end(Ok(target));
                core.motion = None;
                core.state = GantryState::Idle;
            }
            Phase::Stopping { hold: true } => {
                let (p, _) = m.seg.now();
                self.place(p);
                m.phase = Phase::Held;
                core.state = GantryState::Hold { complete: true };
            }
            Phase::Stopping { hold: false } | Phase::Held => {
                let (p, _) = m.seg.now();
                self.place(p);
                core.motion = None;
                core.state = GantryState::Idle;
            }
        }
        self.publish(core);
    }

    /// Starts decelerating the motion in flight: into a hold, or to idle for a jog.
    fn stop(&self, core: &mut Core, jog_only: bool) {
        let Some(m) = core.motion.as_mut() else {
            return;
        };
        if m.phase != Phase::Running || (jog_only && m.kind != Kind::Jog) {
            return;
        }
        let hold = m.kind != Kind::Jog;
        m.seg = m.seg.stopping(self.accel_mm_s2);
        m.phase = Phase::Stopping { hold };
        if hold {
            core.state = GantryState::Hold { complete: false };
        }
        self.publish(core);
        self.wake.notify_one();
    }
}

/// The motion task: plays the motion in flight step by step, sleeps when there is none.
async fn run(inner: Arc<Inner>) {
    if let Some(m) = lock(&inner.core).motion.as_mut() {
        // Taken over from a task whose runtime went away: real time restarts here.
        m.seg.real_start = None;
    }
    loop {
        let wake = inner.wake.notified();
        tokio::pin!(wake);
        match inner.step() {
            None => wake.await,
            Some(until) => {
                match until {
                    Some(t) => {
                        tokio::select! {
                            _ = tokio::time::sleep_until(t) => {}
                            _ = &mut wake => {}
                        }
                    }
                    None => tokio::task::yield_now().await,
                }
                let mut core = lock(&inner.core);
                inner.finish(&mut core);
            }
        }
    }
}

#[async_trait]
impl Gantry for SimGantry {
    fn info(&self) -> DeviceInfo {
        DeviceInfo {
            role: "gantry".into(),
            kind: "sim".into(),
            model: "simulated GRBL 1.1 2-axis gantry".into(),
            serial: Some("SIM-GANTRY-1".into()),
            firmware: Some(env!("CARGO_PKG_VERSION").into()),
        }
    }

    fn travel(&self) -> Envelope {
        self.inner.travel
    }

    fn watch_status(&self) -> watch::Receiver<GantryStatus> {
        self.inner.status.subscribe()
    }

    async fn open(&self) -> Result<(), DeviceError> {
        let mut core = lock(&self.inner.core);
        if !core.connected {
            core.connected = true;
            core.state = GantryState::Alarm {
                code: AlarmCode::HomingRequired,
                message: "reset on reconnect; home to unlock".into(),
            };
            self.inner.publish(&core);
        }
        Ok(())
    }

    async fn home(&self) -> Result<Position, DeviceError> {
        let feed = self.inner.home_feed_mm_min;
        self.motion(Kind::Home, Position::new(0.0, 0.0), feed)
            .await
            .map_err(wrap("homing"))
    }

    async fn move_to(&self, target: Position, feed_mm_min: f64) -> Result<Position, DeviceError> {
        self.motion(Kind::Move, target, feed_mm_min)
            .await
            .map_err(wrap(format!("moving to {target}")))
    }

    async fn status(&self) -> Result<GantryStatus, DeviceError> {
        let core = lock(&self.inner.core);
        check_connected(&core).map_err(wrap("reading status"))?;
        if core.motion.is_some() {
            // A motion whose task's runtime went away goes on in this one.
            let _ = self.ensure_task();
        }
        Ok(GantryStatus {
            state: core.state.clone(),
            position: world::lock(&self.inner.world).gantry_position(),
        })
    }

    async fn hold(&self) -> Result<(), DeviceError> {
        let mut core = lock(&self.inner.core);
        check_connected(&core).map_err(wrap("holding"))?;
        self.inner.stop(&mut core, false);
        Ok(())
    }

    async fn cycle_resume(&self) -> Result<(), DeviceError> {
        let inner = &self.inner;
        let mut core = lock(&inner.core);
        check_connected(&core).map_err(wrap("resuming"))?;
        let Some(m) = core.motion.as_mut() else {
            return Ok(());
        };
        if m.phase != Phase::Held {
            return Ok(());
        }
        let (from, _) = m.seg.now();
        m.seg = Segment::to(from, m.target, m.feed_mm_min, inner.accel_mm_s2);
        m.phase = Phase::Running;
        core.state = m.running_state();
        inner.publish(&core);
        drop(core);
        self.ensure_task().map_err(wrap("resuming"))?;
        inner.wake.notify_one();
        Ok(())
    }

    async fn jog(&self, target: Position, feed_mm_min: f64) -> Result<(), DeviceError> {
        self.start(Kind::Jog, target, feed_mm_min)
            .map(|_| ())
            .map_err(wrap(format!("jogging to {target}")))
    }

    async fn jog_cancel(&self) -> Result<(), DeviceError> {
        let mut core = lock(&self.inner.core);
        check_connected(&core).map_err(wrap("cancelling the jog"))?;
        self.inner.stop(&mut core, true);
        Ok(())
    }

    async fn set_work_offset(&self, work_position: Position) -> Result<(), DeviceError> {
        let w = wrap(format!("setting the work offset to {work_position}"));
        let mut core = lock(&self.inner.core);
        check_connected(&core).map_err(&w)?;
        match &core.state {
            GantryState::Idle => {}
            GantryState::Alarm { message, .. } => {
                return Err(w(SimError::Alarm {
                    reason: message.clone(),
                }))
            }
            other => {
                return Err(w(SimError::NotIdle {
                    state: state_name(other),
                }))
            }
        }
        if !(work_position.x_mm.is_finite() && work_position.y_mm.is_finite()) {
            return Err(w(SimError::InvalidArgument(
                "work position is not finite".into(),
            )));
        }
        let here = world::lock(&self.inner.world).gantry_position();
        core.work_offset = Position::new(
            here.x_mm - work_position.x_mm,
            here.y_mm - work_position.y_mm,
        );
        Ok(())
    }

    async fn unlock(&self) -> Result<(), DeviceError> {
        let mut core = lock(&self.inner.core);
        check_connected(&core).map_err(wrap("unlocking"))?;
        match &core.state {
            GantryState::Alarm { code, message } if code.position_lost() => {
                Err(wrap("unlocking")(SimError::Alarm {
                    reason: format!("{message}: the position was lost"),
                }))
            }
            GantryState::Alarm { .. } => {
                core.state = GantryState::Idle;
                self.inner.publish(&core);
                Ok(())
            }
            _ => Ok(()),
        }
    }

    async fn reset(&self) -> Result<(), DeviceError> {
        let inner = &self.inner;
        let mut core = lock(&inner.core);
        check_connected(&core).map_err(wrap("resetting"))?;
        let aborted = inner.abort_motion(
            &mut core,
            SimError::Alarm {
                reason: "reset during the motion".into(),
            },
        );
        let (code, message) = match aborted {
            Some((Kind::Home, true)) => (AlarmCode::HomingFail, "reset during the homing cycle"),
            Some((_, true)) => (
                AlarmCode::AbortCycle,
                "reset while in motion; position lost",
            ),
            _ => (AlarmCode::EStop, "reset (emergency stop)"),
        };
        core.state = GantryState::Alarm {
            code,
            message: message.into(),
        };
        inner.publish(&core);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positions_are_quantised_to_the_resolution() {
        let p = quantise(Position::new(10.0126, 3.0));
        assert!((p.x_mm - 10.025).abs() < 1e-12 && (p.y_mm - 3.0).abs() < 1e-12);
    }

    #[test]
    fn profiles_cover_their_length_in_the_timed_duration() {
        for (d, feed) in [(500.0, 3000.0), (50.0, 1200.0), (0.5, 3000.0)] {
            let p = Profile::trapezoid(d, feed / 60.0, 200.0);
            let t = trapezoid_move_time(d, feed, 200.0).as_secs_f64();
            assert!((p.duration().as_secs_f64() - t).abs() < 1e-6, "{d} mm");
            assert!((p.at(t).0 - d).abs() < 1e-9 && p.at(t).1.abs() < 1e-9);
            assert!((p.at(t / 2.0).0 - d / 2.0).abs() < 1e-6, "symmetric");
        }
        let s = Profile::stop(50.0, 1000.0, 200.0);
        assert!((s.length - 6.25).abs() < 1e-12 && (s.at(0.25).0 - 6.25).abs() < 1e-12);
        assert!((s.duration().as_secs_f64() - 0.25).abs() < 1e-9);
        let tight = Profile::stop(50.0, 1.0, 200.0);
        assert!(
            (tight.at(1.0).0 - 1.0).abs() < 1e-12,
            "stops within the room"
        );
    }
}
