//! Motion safety: every gantry move goes through [`SafeGantry`], which enforces the
//! configured soft limits and moves only from `Idle` (never in alarm, hold or door),
//! whatever the driver does. Every call is bounded in time (moves and homing by the move
//! deadline, everything else by the command deadline), and the reported arrival is
//! checked against the target.

use crate::devices::within;
use std::time::Duration;
use vinescan_drivers::{DeviceError, DeviceInfo, ErrorKind, Gantry, GantryState, GantryStatus};
use vinescan_protocol::capture::{Envelope, Position};

/// Largest accepted difference between the target and the reported arrival, mm.
pub const ARRIVAL_TOLERANCE_MM: f64 = 0.1;

/// A gantry with the daemon's safety rules in front of it.
pub struct SafeGantry {
    inner: Box<dyn Gantry>,
    name: String,
    soft_limits: Envelope,
    move_timeout: Duration,
    command_timeout: Duration,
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
            name: format!("gantry ({})", info.kind),
            inner,
            soft_limits,
            move_timeout,
            command_timeout,
        }
    }

    /// The controller's own travel.
    pub fn travel(&self) -> Envelope {
        self.inner.travel()
    }

    /// The wrapped device's info.
    pub fn info(&self) -> DeviceInfo {
        self.inner.info()
    }

    /// Device name used in errors.
    pub fn name(&self) -> &str {
        &self.name
    }

    fn err(&self, action: &str, kind: ErrorKind, message: String) -> DeviceError {
        DeviceError::new(self.name.clone(), action, kind, message)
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
        let t = self.inner.travel();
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
    async fn require_idle(&mut self, action: &str) -> Result<(), DeviceError> {
        let status = self.status().await?;
        match status.state {
            GantryState::Idle => Ok(()),
            GantryState::Alarm { code, message } => Err(self.err(
                action,
                ErrorKind::Alarm,
                format!("controller in alarm ({code:?}): {message}"),
            )),
            other => Err(self.err(
                action,
                ErrorKind::Busy,
                format!("controller is not idle ({other:?}); refusing to move"),
            )),
        }
    }

    /// Homes the gantry (bounded by the move timeout).
    pub async fn home(&mut self) -> Result<Position, DeviceError> {
        match tokio::time::timeout(self.move_timeout, self.inner.home()).await {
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
        let reached =
            match tokio::time::timeout(self.move_timeout, self.inner.move_to(target, feed_mm_min))
                .await
            {
                Ok(r) => r?,
                Err(_) => {
                    let _ = self.hold().await;
                    return Err(self.err(
                        &action,
                        ErrorKind::Timeout,
                        format!("not idle after {:?}; held", self.move_timeout),
                    ));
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

    /// Current status (bounded by the command deadline).
    pub async fn status(&mut self) -> Result<GantryStatus, DeviceError> {
        within(
            self.name.clone(),
            "reading status",
            self.command_timeout,
            self.inner.status(),
        )
        .await
    }

    /// Feed hold (bounded by the command deadline).
    pub async fn hold(&mut self) -> Result<(), DeviceError> {
        within(
            self.name.clone(),
            "holding",
            self.command_timeout,
            self.inner.hold(),
        )
        .await
    }

    /// Opens or re-opens the controller (bounded by the command deadline).
    pub async fn open(&mut self) -> Result<(), DeviceError> {
        within(
            self.name.clone(),
            "opening",
            self.command_timeout,
            self.inner.open(),
        )
        .await
    }

    /// Clears an alarm that kept the position (bounded by the command deadline).
    pub async fn unlock(&mut self) -> Result<(), DeviceError> {
        within(
            self.name.clone(),
            "unlocking",
            self.command_timeout,
            self.inner.unlock(),
        )
        .await
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use async_trait::async_trait;

    /// A scripted gantry: records moves, can be put in alarm or made to stop short.
    struct Scripted {
        moves: Vec<Position>,
        alarm: bool,
        short_by: f64,
        pos: Position,
        hang: bool,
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
        async fn home(&mut self) -> Result<Position, DeviceError> {
            self.pos = Position::default();
            Ok(self.pos)
        }
        async fn move_to(&mut self, t: Position, _f: f64) -> Result<Position, DeviceError> {
            self.moves.push(t);
            self.pos = Position::new(t.x_mm - self.short_by, t.y_mm);
            Ok(self.pos)
        }
        async fn status(&mut self) -> Result<GantryStatus, DeviceError> {
            if self.hang {
                std::future::pending::<()>().await;
            }
            let state = if self.alarm {
                GantryState::Alarm {
                    code: vinescan_drivers::AlarmCode::HardLimit,
                    message: "ALARM:1 hard limit".into(),
                }
            } else {
                GantryState::Idle
            };
            Ok(GantryStatus {
                state,
                position: self.pos,
            })
        }
        async fn hold(&mut self) -> Result<(), DeviceError> {
            if self.hang {
                std::future::pending::<()>().await;
            }
            Ok(())
        }
        async fn open(&mut self) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn unlock(&mut self) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn reset(&mut self) -> Result<(), DeviceError> {
            Ok(())
        }
    }

    fn guarded(alarm: bool, short_by: f64) -> SafeGantry {
        guarded_hanging(alarm, short_by, false)
    }

    fn guarded_hanging(alarm: bool, short_by: f64, hang: bool) -> SafeGantry {
        let soft = Envelope {
            x_min_mm: 10.0,
            x_max_mm: 1400.0,
            y_min_mm: 10.0,
            y_max_mm: 900.0,
        };
        SafeGantry::new(
            Box::new(Scripted {
                moves: vec![],
                alarm,
                short_by,
                pos: Position::default(),
                hang,
            }),
            soft,
            Duration::from_secs(5),
            Duration::from_secs(2),
        )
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
}
