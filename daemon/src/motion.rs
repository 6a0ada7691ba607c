//! Motion safety: every gantry move goes through [`SafeGantry`], which enforces the
//! configured soft limits and moves only from `Idle` (never in alarm, hold or door),
//! whatever the driver does. Every call is bounded in time (moves and homing by the move
//! deadline, everything else by the command deadline), and the reported arrival is
//! checked against the target.

use crate::devices::within;
use std::sync::Arc;
use std::time::Duration;
use vinescan_drivers::{DeviceError, DeviceInfo, ErrorKind, Gantry, GantryState, GantryStatus};
use vinescan_protocol::capture::{Envelope, Position};

/// What a feed hold the daemon did not send is called, wherever it is found.
pub const HELD_BY_OTHERS: &str = "the controller is in a feed hold the scan did not ask for \
    (an operator's hold, or the controller's hold button); it stays held";

/// Largest accepted difference between the target and the reported arrival, mm.
pub const ARRIVAL_TOLERANCE_MM: f64 = 0.1;

/// A gantry with the daemon's safety rules in front of it. The driver is a handle
/// (every [`Gantry`] method takes `&self`); the wrapper keeps `&mut self` so the engine
/// issues one motion command at a time, and holds after any move it gives up on.
pub struct SafeGantry {
    /// The driver with its name and command deadline, shared with the emergency handle.
    handle: GantryEmergency,
    soft_limits: Envelope,
    move_timeout: Duration,
}

impl SafeGantry {
    /// Wraps `inner`. The soft limits are the config's envelope; a move must also stay
    /// inside the controller's own travel. Moves and homing are bounded by
    /// `move_timeout`, every other call by `command_timeout`.
    pub fn new(
        inner: Box<dyn Gantry>,
        soft_limits: Envelope,
        move_timeout: Duration,
        command_timeout: Duration,
    ) -> Self {
        let info = inner.info();
        Self {
            handle: GantryEmergency {
                name: format!("gantry ({})", info.kind),
                inner: Arc::from(inner),
                command_timeout,
            },
            soft_limits,
            move_timeout,
        }
    }

    /// The controller's own travel.
    pub fn travel(&self) -> Envelope {
        self.handle.inner.travel()
    }

    /// The wrapped device's info.
    pub fn info(&self) -> DeviceInfo {
        self.handle.inner.info()
    }

    /// Device name used in errors.
    pub fn name(&self) -> &str {
        &self.handle.name
    }

    fn err(&self, action: &str, kind: ErrorKind, message: String) -> DeviceError {
        DeviceError::new(self.handle.name.clone(), action, kind, message)
    }

    /// Awaits a controller call within the command deadline.
    async fn bounded<T>(
        &self,
        action: &str,
        call: impl std::future::Future<Output = Result<T, DeviceError>>,
    ) -> Result<T, DeviceError> {
        self.handle.bounded(action, call).await
    }

    /// Checks a target against both envelopes without touching the device.
    pub fn check_target(&self, target: Position) -> Result<(), DeviceError> {
        let action = format!("checking target {target}");
        if !target.x_mm.is_finite() || !target.y_mm.is_finite() {
            return Err(self.err(
                &action,
                ErrorKind::LimitViolation,
                "target is not finite".into(),
            ));
        }
        let e = &self.soft_limits;
        if !e.contains(&target) {
            return Err(self.err(
                &action,
                ErrorKind::LimitViolation,
                format!(
                    "outside the soft limits x {}..{} mm, y {}..{} mm",
                    e.x_min_mm, e.x_max_mm, e.y_min_mm, e.y_max_mm
                ),
            ));
        }
        let t = self.handle.inner.travel();
        if !t.contains(&target) {
            return Err(self.err(
                &action,
                ErrorKind::LimitViolation,
                format!(
                    "outside the controller's travel x {}..{} mm, y {}..{} mm",
                    t.x_min_mm, t.x_max_mm, t.y_min_mm, t.y_max_mm
                ),
            ));
        }
        Ok(())
    }

    /// Refuses to move unless the controller reports `Idle`.
    async fn require_idle(&self, action: &str) -> Result<(), DeviceError> {
        let status = self.read_status().await?;
        match status.state {
            GantryState::Idle => Ok(()),
            GantryState::Alarm { code, message } => Err(self.err(
                action,
                ErrorKind::Alarm,
                format!("controller in alarm ({code:?}): {message}"),
            )),
            GantryState::Hold { .. } => {
                Err(self.err(action, ErrorKind::DeviceFault, HELD_BY_OTHERS.into()))
            }
            GantryState::Door => Err(self.err(
                action,
                ErrorKind::NotReady,
                "the controller reports its safety door open; refusing to move".into(),
            )),
            other @ (GantryState::Sleep | GantryState::Check) => Err(self.err(
                action,
                ErrorKind::DeviceFault,
                format!("controller is {other:?} and will not move until reset; refusing to move"),
            )),
            other => Err(self.err(
                action,
                ErrorKind::Busy,
                format!("controller is not idle ({other:?}); refusing to move"),
            )),
        }
    }

    /// Homes the gantry (bounded by the move timeout). Homing starts from `Idle` or an
    /// alarm; a controller in any other state (the hold an aborted or timed-out move
    /// left behind, a dropped move still running, sleep) is reset first (bounded by the
    /// command deadline): homing establishes the position the reset may lose.
    pub async fn home(&mut self) -> Result<Position, DeviceError> {
        let state = self.read_status().await?.state;
        if !matches!(state, GantryState::Idle | GantryState::Alarm { .. }) {
            tracing::info!("{}: resetting before homing ({state:?})", self.handle.name);
            self.bounded("resetting before homing", self.handle.inner.reset())
                .await?;
        }
        match tokio::time::timeout(self.move_timeout, self.handle.inner.home()).await {
            Ok(r) => r,
            Err(_) => {
                let _ = self.hold().await;
                Err(self.err(
                    "homing",
                    ErrorKind::Timeout,
                    format!("not idle after {:?}", self.move_timeout),
                ))
            }
        }
    }

    /// Moves to `target` if it is inside the limits and the controller is not in alarm;
    /// returns the reported position once idle there.
    pub async fn move_to(
        &mut self,
        target: Position,
        feed_mm_min: f64,
    ) -> Result<Position, DeviceError> {
        self.check_target(target)?;
        let action = format!("moving to {target}");
        self.require_idle(&action).await?;
        let reached = match self.move_watching_holds(target, feed_mm_min).await {
            Ok(r) => r?,
            Err(MoveStopped::Deadline) => {
                let _ = self.hold().await;
                return Err(self.err(
                    &action,
                    ErrorKind::Timeout,
                    format!("not idle after {:?}; held", self.move_timeout),
                ));
            }
            Err(MoveStopped::HeldByOthers) => {
                return Err(self.err(&action, ErrorKind::DeviceFault, HELD_BY_OTHERS.into()));
            }
        };
        if reached.distance_to(&target) > ARRIVAL_TOLERANCE_MM {
            let _ = self.hold().await;
            return Err(self.err(
                &action,
                ErrorKind::DeviceFault,
                format!(
                    "controller reports idle at {reached}, {:.3} mm from the target",
                    reached.distance_to(&target)
                ),
            ));
        }
        Ok(reached)
    }

    /// Awaits the driver's move within the move deadline, watching the status for a
    /// feed hold nobody here asked for (during a move this wrapper never holds).
    async fn move_watching_holds(
        &self,
        target: Position,
        feed_mm_min: f64,
    ) -> Result<Result<Position, DeviceError>, MoveStopped> {
        let mut status = self.handle.inner.watch_status();
        status.mark_unchanged();
        let moving = self.handle.inner.move_to(target, feed_mm_min);
        tokio::pin!(moving);
        let deadline = tokio::time::sleep(self.move_timeout);
        tokio::pin!(deadline);
        let mut watching = true;
        loop {
            tokio::select! {
                r = &mut moving => return Ok(r),
                () = &mut deadline => return Err(MoveStopped::Deadline),
                changed = status.changed(), if watching => {
                    if changed.is_err() {
                        watching = false; // the driver dropped its sender: rely on the move
                    } else if matches!(status.borrow_and_update().state, GantryState::Hold { .. }) {
                        return Err(MoveStopped::HeldByOthers);
                    }
                }
            }
        }
    }

    /// Checks, by asking the controller, that it is idle where the scan left it (within
    /// the arrival tolerance): a carriage that drifted, a controller that stopped
    /// answering or went into alarm between the move and the recording is a fault.
    pub async fn confirm_at(&mut self, target: Position) -> Result<Position, DeviceError> {
        let action = format!("checking the carriage is still at {target}");
        let status = self.read_status().await?;
        match status.state {
            GantryState::Idle => {}
            GantryState::Alarm { code, message } => {
                return Err(self.err(
                    &action,
                    ErrorKind::Alarm,
                    format!("controller in alarm ({code:?}): {message}"),
                ))
            }
            GantryState::Hold { .. } => {
                return Err(self.err(&action, ErrorKind::DeviceFault, HELD_BY_OTHERS.into()))
            }
            other => {
                return Err(self.err(
                    &action,
                    ErrorKind::DeviceFault,
                    format!("controller is {other:?}, not idle, without being asked to move"),
                ))
            }
        }
        let off = status.position.distance_to(&target);
        if off > ARRIVAL_TOLERANCE_MM {
            let _ = self.hold().await;
            return Err(self.err(
                &action,
                ErrorKind::DeviceFault,
                format!(
                    "the carriage drifted to {} ({off:.3} mm away) without being asked to move; held",
                    status.position
                ),
            ));
        }
        Ok(status.position)
    }

    /// Jogs to `target` if it is inside the limits and the controller is idle; returns
    /// once the jog has ended (idle again), bounded by the move deadline.
    pub async fn jog(
        &mut self,
        target: Position,
        feed_mm_min: f64,
    ) -> Result<GantryStatus, DeviceError> {
        self.check_target(target)?;
        let action = format!("jogging to {target}");
        self.require_idle(&action).await?;
        let mut status = self.handle.inner.watch_status();
        self.bounded(&action, self.handle.inner.jog(target, feed_mm_min))
            .await?;
        // Ended: not jogging any more, once the jog was seen under way or the carriage
        // is at the target (a fast controller may finish before its first report).
        let mut seen_jog = false;
        let ended = tokio::time::timeout(
            self.move_timeout,
            status.wait_for(|s| match s.state {
                GantryState::Jog | GantryState::Moving => {
                    seen_jog = true;
                    false
                }
                GantryState::Idle => {
                    seen_jog || s.position.distance_to(&target) <= ARRIVAL_TOLERANCE_MM
                }
                _ => true,
            }),
        )
        .await;
        match ended {
            Ok(_) => self.read_status().await,
            Err(_) => {
                let _ = self
                    .bounded("cancelling the jog", self.handle.inner.jog_cancel())
                    .await;
                Err(self.err(
                    &action,
                    ErrorKind::Timeout,
                    format!(
                        "the jog had not ended after {:?}; cancelled",
                        self.move_timeout
                    ),
                ))
            }
        }
    }

    /// Cycle resume after a hold (bounded by the command deadline).
    pub async fn cycle_resume(&mut self) -> Result<(), DeviceError> {
        self.bounded("resuming", self.handle.inner.cycle_resume())
            .await
    }

    /// A handle that can hold or e-stop the gantry while something else (a scan) is
    /// using this wrapper.
    pub fn emergency(&self) -> GantryEmergency {
        self.handle.clone()
    }

    /// Current status (bounded by the command deadline).
    pub async fn status(&mut self) -> Result<GantryStatus, DeviceError> {
        self.read_status().await
    }

    async fn read_status(&self) -> Result<GantryStatus, DeviceError> {
        self.bounded("reading status", self.handle.inner.status())
            .await
    }

    /// Feed hold (bounded by the command deadline).
    pub async fn hold(&mut self) -> Result<(), DeviceError> {
        self.handle.hold().await
    }

    /// Opens or re-opens the controller (bounded by the command deadline).
    pub async fn open(&mut self) -> Result<(), DeviceError> {
        self.bounded("opening", self.handle.inner.open()).await
    }

    /// Clears an alarm that kept the position (bounded by the command deadline).
    pub async fn unlock(&mut self) -> Result<(), DeviceError> {
        self.bounded("unlocking", self.handle.inner.unlock()).await
    }
}

/// Why [`SafeGantry::move_watching_holds`] gave up on a move.
enum MoveStopped {
    /// The move deadline passed.
    Deadline,
    /// A feed hold appeared that this wrapper did not send.
    HeldByOthers,
}

/// Hold and emergency stop, usable while a scan owns the [`SafeGantry`]: both act at
/// once on the controller, whatever the scan is doing (the scan then sees a hold or an
/// alarm it did not ask for and suspends).
#[derive(Clone)]
pub struct GantryEmergency {
    inner: Arc<dyn Gantry>,
    name: String,
    command_timeout: Duration,
}

impl GantryEmergency {
    /// Awaits a controller call within the command deadline.
    async fn bounded<T>(
        &self,
        action: &str,
        call: impl std::future::Future<Output = Result<T, DeviceError>>,
    ) -> Result<T, DeviceError> {
        within(self.name.clone(), action, self.command_timeout, call).await
    }

    /// Feed hold (bounded by the command deadline).
    pub async fn hold(&self) -> Result<(), DeviceError> {
        self.bounded("holding", self.inner.hold()).await
    }

    /// Emergency stop: a feed hold, then a reset (each bounded by the command
    /// deadline). The reset is sent even if the hold failed. The controller is then in
    /// alarm until an operator re-homes it (or unlocks it, if it kept its position).
    pub async fn estop(&self) -> Result<(), DeviceError> {
        let held = self.hold().await;
        self.bounded("resetting (emergency stop)", self.inner.reset())
            .await?;
        if let Err(e) = held {
            tracing::warn!("emergency stop: the hold before the reset failed: {e}");
        }
        Ok(())
    }

    /// The latest status the driver has, without asking the controller.
    pub fn latest(&self) -> GantryStatus {
        self.inner.watch_status().borrow().clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use async_trait::async_trait;
    use std::sync::{Arc, Mutex};

    /// What a [`Scripted`] gantry does and what it was asked, shared with the test.
    #[derive(Default)]
    struct Script {
        moves: Vec<Position>,
        holds: usize,
        alarm: bool,
        short_by: f64,
        pos: Position,
        /// `status` and `hold` never answer.
        hang: bool,
        /// `move_to` never ends.
        endless_moves: bool,
        /// Reported instead of idle (until a reset, which reports an e-stop alarm).
        state: Option<GantryState>,
        resets: usize,
    }

    /// A scripted gantry: records moves and holds, can be put in alarm, made to stop
    /// short or to hang.
    struct Scripted {
        script: Arc<Mutex<Script>>,
        status: tokio::sync::watch::Sender<GantryStatus>,
    }

    impl Scripted {
        fn script(&self) -> std::sync::MutexGuard<'_, Script> {
            self.script.lock().unwrap()
        }
    }

    #[async_trait]
    impl Gantry for Scripted {
        fn info(&self) -> DeviceInfo {
            DeviceInfo {
                role: "gantry".into(),
                kind: "mock".into(),
                model: "m".into(),
                serial: None,
                firmware: None,
            }
        }
        fn travel(&self) -> Envelope {
            Envelope {
                x_min_mm: 0.0,
                x_max_mm: 1000.0,
                y_min_mm: 0.0,
                y_max_mm: 1000.0,
            }
        }
        fn watch_status(&self) -> tokio::sync::watch::Receiver<GantryStatus> {
            self.status.subscribe()
        }
        async fn home(&self) -> Result<Position, DeviceError> {
            let mut s = self.script();
            s.pos = Position::default();
            s.state = None;
            Ok(s.pos)
        }
        async fn move_to(&self, t: Position, _f: f64) -> Result<Position, DeviceError> {
            let endless = {
                let mut s = self.script();
                s.moves.push(t);
                s.pos = Position::new(t.x_mm - s.short_by, t.y_mm);
                s.endless_moves
            };
            if endless {
                std::future::pending::<()>().await;
            }
            Ok(self.script().pos)
        }
        async fn status(&self) -> Result<GantryStatus, DeviceError> {
            let (hang, alarm, position, state) = {
                let s = self.script();
                (s.hang, s.alarm, s.pos, s.state.clone())
            };
            if hang {
                std::future::pending::<()>().await;
            }
            let state = if let Some(state) = state {
                state
            } else if alarm {
                GantryState::Alarm {
                    code: vinescan_drivers::AlarmCode::HardLimit,
                    message: "ALARM:1 hard limit".into(),
                }
            } else {
                GantryState::Idle
            };
            Ok(GantryStatus { state, position })
        }
        async fn hold(&self) -> Result<(), DeviceError> {
            let hang = {
                let mut s = self.script();
                s.holds += 1;
                s.hang
            };
            if hang {
                std::future::pending::<()>().await;
            }
            Ok(())
        }
        async fn cycle_resume(&self) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn jog(&self, _t: Position, _f: f64) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn jog_cancel(&self) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn set_work_offset(&self, _w: Position) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn open(&self) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn unlock(&self) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn reset(&self) -> Result<(), DeviceError> {
            let mut s = self.script();
            s.resets += 1;
            s.state = Some(GantryState::Alarm {
                code: vinescan_drivers::AlarmCode::EStop,
                message: "reset".into(),
            });
            Ok(())
        }
    }

    fn scripted(script: Script) -> (SafeGantry, Arc<Mutex<Script>>) {
        let soft = Envelope {
            x_min_mm: 10.0,
            x_max_mm: 1400.0,
            y_min_mm: 10.0,
            y_max_mm: 900.0,
        };
        let script = Arc::new(Mutex::new(script));
        let g = SafeGantry::new(
            Box::new(Scripted {
                script: Arc::clone(&script),
                status: tokio::sync::watch::Sender::new(GantryStatus {
                    state: GantryState::Idle,
                    position: Position::default(),
                }),
            }),
            soft,
            Duration::from_secs(5),
            Duration::from_secs(2),
        );
        (g, script)
    }

    fn guarded(alarm: bool, short_by: f64) -> SafeGantry {
        guarded_hanging(alarm, short_by, false)
    }

    fn guarded_hanging(alarm: bool, short_by: f64, hang: bool) -> SafeGantry {
        scripted(Script {
            alarm,
            short_by,
            hang,
            ..Script::default()
        })
        .0
    }

    #[tokio::test]
    async fn soft_limits_refuse_before_the_device_is_asked() {
        let mut g = guarded(false, 0.0);
        let e = g
            .move_to(Position::new(5.0, 100.0), 1000.0)
            .await
            .unwrap_err();
        assert_eq!(e.kind, ErrorKind::LimitViolation);
        assert!(e.message.contains("soft limits"), "{e}");
        let e = g
            .move_to(Position::new(1200.0, 100.0), 1000.0)
            .await
            .unwrap_err();
        assert!(e.message.contains("travel"), "{e}");
        let e = g
            .move_to(Position::new(f64::NAN, 100.0), 1000.0)
            .await
            .unwrap_err();
        assert_eq!(e.kind, ErrorKind::LimitViolation);
        assert!(g.move_to(Position::new(500.0, 500.0), 1000.0).await.is_ok());
    }

    #[tokio::test]
    async fn alarm_blocks_motion() {
        let mut g = guarded(true, 0.0);
        let e = g
            .move_to(Position::new(500.0, 500.0), 1000.0)
            .await
            .unwrap_err();
        assert_eq!(e.kind, ErrorKind::Alarm);
    }

    /// The real deadline path, on paused tokio time: a controller that never answers
    /// is a timeout after the command deadline, for status, hold and moves alike.
    #[tokio::test(start_paused = true)]
    async fn a_hung_controller_times_out_at_the_command_deadline() {
        let mut g = guarded_hanging(false, 0.0, true);
        let t0 = tokio::time::Instant::now();
        let e = g.hold().await.unwrap_err();
        assert_eq!(e.kind, ErrorKind::Timeout);
        assert!(e.message.contains("2s"), "{e}");
        assert_eq!(t0.elapsed(), Duration::from_secs(2));
        let e = g
            .move_to(Position::new(500.0, 500.0), 1000.0)
            .await
            .unwrap_err();
        assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
    }

    #[tokio::test]
    async fn stopping_short_of_the_target_is_a_fault() {
        let mut g = guarded(false, 0.5);
        let e = g
            .move_to(Position::new(500.0, 500.0), 1000.0)
            .await
            .unwrap_err();
        assert_eq!(e.kind, ErrorKind::DeviceFault);
    }

    #[tokio::test]
    async fn a_carriage_that_drifted_or_is_held_after_a_move_is_a_fault() {
        let (mut g, script) = scripted(Script::default());
        let target = Position::new(500.0, 500.0);
        g.move_to(target, 1000.0).await.unwrap();
        assert!(g.confirm_at(target).await.is_ok());
        script.lock().unwrap().pos = Position::new(500.0, 500.5);
        let e = g.confirm_at(target).await.unwrap_err();
        assert_eq!(e.kind, ErrorKind::DeviceFault);
        assert!(e.message.contains("drifted"), "{e}");
        assert!(script.lock().unwrap().holds >= 1, "held after the drift");
        script.lock().unwrap().pos = target;
        script.lock().unwrap().state = Some(GantryState::Hold { complete: true });
        let e = g.confirm_at(target).await.unwrap_err();
        assert!(e.message.contains("did not ask for"), "{e}");
        // A move refused in that hold is not retried by itself (not `busy`).
        let e = g
            .move_to(Position::new(10.0, 10.0), 1000.0)
            .await
            .unwrap_err();
        assert_eq!(e.kind, ErrorKind::DeviceFault, "{e}");
    }

    /// A move that does not end within the move deadline is a timeout, and the gantry
    /// is held (on paused tokio time).
    #[tokio::test(start_paused = true)]
    async fn a_move_past_its_deadline_is_held() {
        let (mut g, script) = scripted(Script {
            endless_moves: true,
            ..Script::default()
        });
        let t0 = tokio::time::Instant::now();
        let e = g
            .move_to(Position::new(500.0, 500.0), 1000.0)
            .await
            .unwrap_err();
        assert_eq!(e.kind, ErrorKind::Timeout, "{e}");
        assert!(e.message.contains("held"), "{e}");
        assert_eq!(t0.elapsed(), Duration::from_secs(5));
        let s = script.lock().unwrap();
        assert_eq!((s.moves.len(), s.holds), (1, 1));
    }

    /// A hold left behind by an aborted move is reset before homing; an idle or
    /// alarmed controller homes without a reset.
    #[tokio::test]
    async fn homing_resets_a_held_controller_first() {
        let (mut g, script) = scripted(Script {
            state: Some(GantryState::Hold { complete: true }),
            ..Script::default()
        });
        assert_eq!(g.home().await.unwrap(), Position::default());
        assert_eq!(script.lock().unwrap().resets, 1);
        g.home().await.unwrap();
        assert_eq!(script.lock().unwrap().resets, 1, "idle: no reset");
        let e = g
            .move_to(Position::new(500.0, 500.0), 1000.0)
            .await
            .map(|_| ());
        assert!(e.is_ok(), "{e:?}");
        script.lock().unwrap().state = Some(GantryState::Hold { complete: true });
        let e = g
            .move_to(Position::new(500.0, 500.0), 1000.0)
            .await
            .unwrap_err();
        // Moves only from idle; a hold nobody here sent is a fault, not `busy` (which
        // the engine would retry by itself).
        assert_eq!(e.kind, ErrorKind::DeviceFault, "moves only from idle: {e}");
    }
}
