//! The polling task of one open port: sends `?` at the configured rate, reads every
//! event from the link, keeps the motion bookkeeping, and publishes the status.

use super::{lock, Inner, IDLE_GRACE};
use crate::config::secs;
use crate::link::{realtime, Event, Link};
use crate::report::{alarm_text, MachineState, Report, StatusReport};
use std::sync::Weak;
use tokio::sync::mpsc;
use tokio::time::Instant;
use vinescan_drivers::{AlarmCode, GantryState};
use vinescan_protocol::capture::Position;

/// The trait's state from a report's, with the alarm the driver remembers.
fn gantry_state(s: MachineState, alarm: Option<u8>, homing_enabled: bool) -> GantryState {
    match s {
        MachineState::Idle => GantryState::Idle,
        MachineState::Run => GantryState::Moving,
        MachineState::Hold(0) => GantryState::Hold { complete: true },
        MachineState::Hold(_) => GantryState::Hold { complete: false },
        MachineState::Jog => GantryState::Jog,
        MachineState::Door(_) => GantryState::Door,
        MachineState::Check => GantryState::Check,
        MachineState::Home => GantryState::Homing,
        MachineState::Sleep => GantryState::Sleep,
        MachineState::Alarm => match alarm {
            Some(n) => GantryState::Alarm {
                code: AlarmCode::from_grbl(n),
                message: format!("ALARM:{n} ({})", alarm_text(n)),
            },
            None if homing_enabled => GantryState::Alarm {
                code: AlarmCode::HomingRequired,
                message: "homing required after start-up or reset ($H)".into(),
            },
            None => GantryState::Alarm {
                code: AlarmCode::Other(0),
                message: "alarm without a code".into(),
            },
        },
    }
}

/// The polling task of one open port: sends `?`, reads every event, publishes.
pub(super) async fn pump(
    inner: Weak<Inner>,
    session: u64,
    link: Link,
    mut events: mpsc::UnboundedReceiver<Event>,
) {
    let Some(cfg) = inner.upgrade().map(|i| i.cfg.clone()) else {
        return;
    };
    let stall_after = secs(cfg.status_timeout_s);
    let mut last_report = Instant::now();
    let mut next_poll = Instant::now();
    loop {
        let event = tokio::select! {
            e = events.recv() => e,
            _ = tokio::time::sleep_until(next_poll) => {
                let Some(inner) = inner.upgrade() else { return };
                let (active, moving) = {
                    let sh = lock(&inner.shared);
                    (sh.session == session, sh.motion.is_some() || sh.homing)
                };
                if !active {
                    return;
                }
                let busy = moving
                    || !matches!(inner.seen.borrow().state, Some(MachineState::Idle) | None);
                if link.realtime(realtime::STATUS).is_err() {
                    continue;
                }
                next_poll = Instant::now() + cfg.poll_period(busy);
                let homing = lock(&inner.shared).homing;
                if homing {
                    // Some boards do not answer `?` while homing: not a stall.
                    last_report = Instant::now();
                }
                let quiet = last_report.elapsed();
                if !homing && quiet > stall_after {
                    inner.seen.send_if_modified(|s| {
                        let new = s.stalled.is_none();
                        s.stalled = Some(quiet);
                        new
                    });
                }
                continue;
            }
        };
        let Some(inner) = inner.upgrade() else { return };
        if lock(&inner.shared).session != session {
            return;
        }
        match event {
            None => return,
            Some(Event::Closed(e)) => {
                {
                    let mut sh = lock(&inner.shared);
                    sh.link = None;
                    sh.motion = None;
                    sh.homing = false;
                }
                inner.seen.send_modify(|s| s.closed = Some(e));
                return;
            }
            Some(Event::Unreadable(e)) => {
                // A line lost to noise: a status report is replaced by the next poll; a
                // lost `ok` ends its command's wait in a timeout.
                tracing::warn!("GRBL sent a line the driver cannot read ({e}); ignored");
            }
            Some(Event::Report(line, Report::Status(r))) => {
                last_report = Instant::now();
                on_status(&inner, line, &r);
            }
            Some(Event::Report(_, Report::Alarm(n))) => {
                let homing_enabled = {
                    let mut sh = lock(&inner.shared);
                    sh.alarm = Some(n);
                    sh.motion = None;
                    sh.homing = false;
                    sh.homing_enabled
                };
                inner.status.send_modify(|s| {
                    s.state = gantry_state(MachineState::Alarm, Some(n), homing_enabled)
                });
                inner.seen.send_modify(|s| {
                    s.alarm_seq += 1;
                    s.last_alarm = Some(n);
                    s.state = Some(MachineState::Alarm);
                });
            }
            Some(Event::Report(_, Report::Banner(version))) => {
                {
                    let mut sh = lock(&inner.shared);
                    sh.motion = None;
                    sh.homing = false;
                    sh.firmware = Some(format!("Grbl {version}"));
                    sh.needs_reset = false;
                }
                last_report = Instant::now();
                inner.seen.send_modify(|s| {
                    s.banner_seq += 1;
                    s.stalled = None;
                });
            }
            Some(Event::Report(_, Report::Message(m))) => {
                if m == "Reset to continue" {
                    lock(&inner.shared).needs_reset = true;
                }
            }
            Some(Event::Report(..)) => {}
        }
    }
}

fn on_status(inner: &Inner, line: u64, r: &StatusReport) {
    let Some(state) = r.state else { return };
    let origin = inner.cfg.origin_mm;
    let tol = inner.cfg.arrival_tolerance_mm;
    let (gstate, machine, ended) = {
        let mut sh = lock(&inner.shared);
        if let Some(w) = &r.wco {
            sh.wco = Some(w.clone());
        }
        if state != MachineState::Alarm {
            sh.alarm = None;
        }
        let machine = r.machine_xy(sh.wco.as_deref());
        let mut ended = false;
        if let Some(m) = &mut sh.motion {
            if state != MachineState::Idle {
                m.seen_busy = true;
            } else {
                let at = match (m.target, machine) {
                    (Some(t), Some(p)) => (t[0] - p[0]).hypot(t[1] - p[1]) <= tol,
                    _ => false,
                };
                ended = at || m.seen_busy || m.since.elapsed() > IDLE_GRACE;
            }
        }
        if ended {
            sh.motion = None;
            if sh.homing {
                // `$H` not answered yet: homing goes on.
                ended = false;
            }
        }
        if state == MachineState::Alarm {
            sh.motion = None;
        }
        (
            gantry_state(state, sh.alarm, sh.homing_enabled),
            machine,
            ended,
        )
    };
    inner.status.send_if_modified(|s| {
        let mut changed = s.state != gstate;
        s.state = gstate;
        if let Some(m) = machine {
            let p = Position::new(m[0] - origin[0], m[1] - origin[1]);
            changed |= s.position != p;
            s.position = p;
        }
        changed
    });
    inner.seen.send_modify(|s| {
        s.status_seq += 1;
        s.status_line = line;
        s.state = Some(state);
        if machine.is_some() {
            s.machine = machine;
        }
        s.stalled = None;
        if ended {
            s.motion_seq += 1;
        }
    });
}
