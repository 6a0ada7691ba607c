//! The firmware state machine: bytes in ([`GrblCore::receive`]), bytes out
//! ([`GrblCore::take_output`]), simulated time ([`GrblCore::advance`]). No I/O, no
//! threads, no clock: the pty server and the tests drive it.

use super::config::GrblEmulatorConfig;
use super::faults::GrblFault;
use super::gcode::{self, Block, Distance, NonModal};
use super::motion::{self, Move};
use super::settings::Settings;
use crate::emulator_faults::{self, RandomFaults};
use std::collections::VecDeque;
use std::time::Duration;

/// The banner after power-up and every soft reset.
pub const BANNER: &str = "Grbl 1.1h ['$' for help]";
/// Bytes the RX buffer holds; more are lost.
pub const RX_BUFFER_SIZE: usize = 127;
/// Planner blocks available to queued motion.
pub const PLANNER_BLOCKS: usize = 15;
/// Longest line; longer ones are `error:11`.
pub const LINE_BUFFER_SIZE: usize = 80;
/// The firmware's pause after an alarm, simulated time: lines wait, `?` is answered.
pub const ALARM_PAUSE: Duration = Duration::from_millis(50);

const EPS_MM: f64 = 1e-6;

/// The controller's state, as its status report names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    /// `Idle`.
    Idle,
    /// `Run`.
    Run,
    /// `Hold:0` (complete) or `Hold:1` (decelerating).
    Hold {
        /// Whether the carriage has come to rest.
        complete: bool,
    },
    /// `Jog`.
    Jog,
    /// `Home`.
    Home,
    /// `Alarm`.
    Alarm,
    /// `Door:1` (stopped, ajar) or `Door:2` (decelerating).
    Door {
        /// Whether the carriage has come to rest.
        complete: bool,
    },
    /// `Check`.
    Check,
    /// `Sleep`.
    Sleep,
}

impl State {
    /// The status-report word.
    pub fn name(self) -> &'static str {
        match self {
            State::Idle => "Idle",
            State::Run => "Run",
            State::Hold { complete: true } => "Hold:0",
            State::Hold { complete: false } => "Hold:1",
            State::Jog => "Jog",
            State::Home => "Home",
            State::Alarm => "Alarm",
            State::Door { complete: true } => "Door:1",
            State::Door { complete: false } => "Door:2",
            State::Check => "Check",
            State::Sleep => "Sleep",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct PlanBlock {
    to: [f64; 2],
    /// Feed, mm/s, before the per-axis limits.
    feed: f64,
    jog: bool,
}

/// A line taken from the RX buffer that waits before its `ok`.
#[derive(Debug, Clone, PartialEq)]
enum Pending {
    /// Motion waiting for planner room.
    Plan(PlanBlock),
    /// A block to execute once motion has ended (G4, G10, G54..G59).
    Sync(Block),
    /// Dwelling, seconds left.
    Dwell(f64),
    /// The homing cycle runs.
    Homing,
    /// Soft-limit violation while moving: hold first, then `ALARM:2`.
    SoftLimit,
}

#[derive(Debug, Clone, PartialEq)]
struct Modal {
    rapid: bool,
    coord: usize,
    inches: bool,
    incremental: bool,
    feed_mm_min: f64,
    spindle: u8,
    coolant: u8,
    tool: f64,
    speed: f64,
}

impl Default for Modal {
    fn default() -> Self {
        Modal {
            rapid: true,
            coord: 0,
            inches: false,
            incremental: false,
            feed_mm_min: 0.0,
            spindle: 5,
            coolant: 9,
            tool: 0.0,
            speed: 0.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Comment {
    None,
    Paren,
    Semi,
}

/// What the server must do besides moving bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Event {
    /// Close the master (`reopen`: serve again on a fresh pty, from power-up).
    HangUp {
        /// Serve again.
        reopen: bool,
    },
}

/// The emulated GRBL 1.1 firmware.
#[derive(Debug)]
pub struct GrblCore {
    cfg: GrblEmulatorConfig,
    settings: Settings,
    state: State,
    /// Carriage position, machine mm.
    pos: [f64; 2],
    /// End of the last queued block, machine mm (the parser's position).
    planned: [f64; 2],
    current: Option<(Move, bool)>,
    planner: VecDeque<PlanBlock>,
    pending: Option<Pending>,
    homing_phase: u8,
    jog_cancelling: bool,
    critical: bool,
    pause: f64,
    modal: Modal,
    coords: [[f64; 2]; 6],
    g92: [f64; 2],
    rx: VecDeque<u8>,
    line: Vec<u8>,
    overflow: bool,
    comment: Comment,
    reset_after_line: bool,
    out: Vec<u8>,
    reports: u64,
    pins: String,
    stall: Option<Option<f64>>,
    lines: u64,
    /// Counted faults with the line count at which they fire.
    faults: Vec<(u64, GrblFault)>,
    /// Faults drawn after each line.
    random: RandomFaults<GrblFault>,
    drop_ok: u32,
    garble: u32,
    events: Vec<Event>,
    lost_bytes: u64,
}

fn fmt_axis(v: f64, inches: bool) -> String {
    if inches {
        format!("{:.4}", v / 25.4)
    } else {
        format!("{v:.3}")
    }
}

impl GrblCore {
    /// Powers up: banner, and with homing enabled the `Alarm` state and its unlock
    /// message. The carriage is at `machine_pos_mm` (the world's position plus
    /// `origin_mm`); its faults are armed.
    pub fn new(cfg: &GrblEmulatorConfig, machine_pos_mm: [f64; 2]) -> GrblCore {
        let mut c = GrblCore {
            cfg: cfg.clone(),
            settings: Settings::from_config(cfg),
            state: State::Idle,
            pos: machine_pos_mm,
            planned: machine_pos_mm,
            current: None,
            planner: VecDeque::new(),
            pending: None,
            homing_phase: 0,
            jog_cancelling: false,
            critical: false,
            pause: 0.0,
            modal: Modal::default(),
            coords: [[0.0; 2]; 6],
            g92: [0.0; 2],
            rx: VecDeque::new(),
            line: Vec::new(),
            overflow: false,
            comment: Comment::None,
            reset_after_line: false,
            out: Vec::new(),
            reports: 0,
            pins: String::new(),
            stall: None,
            lines: 0,
            faults: Vec::new(),
            random: RandomFaults::new(&cfg.faults),
            drop_ok: 0,
            garble: 0,
            events: Vec::new(),
            lost_bytes: 0,
        };
        c.power_up();
        for f in emulator_faults::counted(&cfg.faults) {
            c.faults.push((f.after_lines(), f.clone()));
        }
        c.fire_faults();
        c
    }

    /// Power-up as after a hang-up: everything but the position and settings forgotten,
    /// position lost when homing is enabled.
    pub fn power_up(&mut self) {
        self.flush_all();
        self.stall = None;
        self.critical = false;
        self.pins.clear();
        self.coords = [[0.0; 2]; 6];
        self.state = if self.settings.flag(22) {
            State::Alarm
        } else {
            State::Idle
        };
        self.banner();
    }

    fn flush_all(&mut self) {
        self.current = None;
        self.planner.clear();
        self.pending = None;
        self.homing_phase = 0;
        self.jog_cancelling = false;
        self.rx.clear();
        self.line.clear();
        self.overflow = false;
        self.comment = Comment::None;
        self.reset_after_line = false;
        self.planned = self.pos;
        self.modal = Modal::default();
        self.g92 = [0.0; 2];
        self.reports = 0;
        self.pause = 0.0;
    }

    fn banner(&mut self) {
        self.out.extend_from_slice(b"\r\n");
        self.emit(BANNER);
        if self.state == State::Alarm {
            self.emit("[MSG:'$H'|'$X' to unlock]");
        }
    }

    fn emit(&mut self, line: &str) {
        if line == "ok" && self.drop_ok > 0 {
            self.drop_ok -= 1;
            return;
        }
        if self.garble > 0 {
            self.garble -= 1;
            let keep = line.len() / 2;
            self.out.extend_from_slice(&line.as_bytes()[..keep]);
            self.out.extend_from_slice(b"\xfe#\x07%");
        } else {
            self.out.extend_from_slice(line.as_bytes());
        }
        self.out.extend_from_slice(b"\r\n");
    }

    fn status_reply(&mut self, code: u8) {
        if code == 0 {
            self.emit("ok");
        } else {
            self.emit(&format!("error:{code}"));
        }
    }

    /// Everything the firmware has sent since the last call.
    pub fn take_output(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.out)
    }

    /// Server events since the last call.
    pub fn take_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    /// The state.
    pub fn state(&self) -> State {
        self.state
    }

    /// Carriage position, machine mm, on the step grid.
    pub fn machine_position(&self) -> [f64; 2] {
        let q = |v: f64, s: f64| (v * s).round() / s;
        [
            q(self.pos[0], self.settings.get(100)),
            q(self.pos[1], self.settings.get(101)),
        ]
    }

    /// The settings.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// Bytes lost to a full RX buffer so far.
    pub fn lost_bytes(&self) -> u64 {
        self.lost_bytes
    }

    /// Bytes waiting in the RX buffer.
    pub fn rx_len(&self) -> usize {
        self.rx.len()
    }

    /// Whether simulated time matters now: motion, queued motion about to start, a
    /// dwell, homing, an alarm pause or a timed status stall. A completed hold is not.
    pub fn busy(&self) -> bool {
        self.moving()
            || !self.planner.is_empty() && matches!(self.state, State::Run | State::Jog)
            || self.pause > 0.0
            || matches!(self.stall, Some(Some(_)))
    }

    /// Whether the carriage moves or a dwell runs (the rig clock advances meanwhile).
    pub fn moving(&self) -> bool {
        self.current
            .as_ref()
            .is_some_and(|(m, _)| !m.profile_done())
            || matches!(self.pending, Some(Pending::Dwell(_)))
    }

    /// Random faults fired so far (the config's entries with a `probability`).
    pub fn random_faults_fired(&self) -> u64 {
        self.random.fired()
    }

    /// Arms `fault` after `after_lines` more lines (0 = now).
    pub fn inject(&mut self, fault: GrblFault) {
        self.faults.push((self.lines + fault.after_lines(), fault));
        self.fire_faults();
    }

    fn fire_faults(&mut self) {
        let mut i = 0;
        while i < self.faults.len() {
            if self.faults[i].0 > self.lines {
                i += 1;
                continue;
            }
            let (_, f) = self.faults.remove(i);
            match f {
                GrblFault::DropReply { .. } => self.drop_ok = self.drop_ok.saturating_add(1),
                GrblFault::GarbleLine { .. } => self.garble = self.garble.saturating_add(1),
                GrblFault::StallStatus { duration_ms, .. } => {
                    self.stall = Some(duration_ms.map(|ms| ms as f64 / 1000.0));
                }
                GrblFault::Alarm { code, .. } => {
                    if code == 1 {
                        self.pins = "X".into();
                    }
                    self.alarm(code);
                }
                GrblFault::HangUp { reopen, .. } => self.events.push(Event::HangUp { reopen }),
            }
        }
    }

    /// Raises `ALARM:code`: motion stops dead, queued motion and waiting lines are
    /// dropped. Codes 1 and 2 are critical: only a soft reset continues.
    fn alarm(&mut self, code: u8) {
        self.current = None;
        self.planner.clear();
        self.pending = None;
        self.homing_phase = 0;
        self.jog_cancelling = false;
        self.planned = self.pos;
        self.state = State::Alarm;
        self.emit(&format!("ALARM:{code}"));
        if code == 1 || code == 2 {
            self.critical = true;
            self.emit("[MSG:Reset to continue]");
        }
        self.pause = ALARM_PAUSE.as_secs_f64();
    }

    fn soft_reset(&mut self) {
        let moving = matches!(
            self.state,
            State::Run
                | State::Jog
                | State::Home
                | State::Hold { complete: false }
                | State::Door { complete: false }
        );
        if self.state == State::Home {
            self.emit("ALARM:6");
        } else if moving {
            self.emit("ALARM:3");
        }
        let alarm = moving || matches!(self.state, State::Alarm | State::Sleep);
        self.flush_all();
        self.critical = false;
        self.pins.clear();
        if let Some(None) = self.stall {
            self.stall = None;
        }
        self.state = if alarm && self.settings.flag(22) || moving {
            State::Alarm
        } else {
            State::Idle
        };
        if moving {
            self.pause = ALARM_PAUSE.as_secs_f64();
        }
        self.banner();
    }

    /// Bytes from the serial line. Real-time commands act at once; other bytes go to the
    /// RX buffer, or are lost when it is full; then lines are taken while the planner has
    /// room.
    pub fn receive(&mut self, bytes: &[u8]) {
        for &b in bytes {
            match b {
                b'?' => self.status_request(),
                b'!' => self.feed_hold(false),
                b'~' => self.cycle_resume(),
                0x18 => self.soft_reset(),
                0x84 => self.feed_hold(true),
                0x85 => self.jog_cancel(),
                0x80..=0xff => {}
                _ => {
                    if self.rx.len() >= RX_BUFFER_SIZE {
                        self.lost_bytes += 1;
                    } else {
                        self.rx.push_back(b);
                        if b == b'\n' || b == b'\r' {
                            // The main loop drains the buffer faster than a UART fills
                            // it unless something blocks it.
                            self.pump();
                        }
                    }
                }
            }
        }
        self.pump();
    }

    fn status_request(&mut self) {
        if self.state == State::Home || self.stall.is_some() {
            return;
        }
        let report = self.status_line();
        self.emit(&report);
    }

    /// The status report the next `?` gets (advances the WCO/Ov counter).
    fn status_line(&mut self) -> String {
        let inches = self.settings.flag(13);
        let mask = self.settings.get(10) as i64;
        let m = self.machine_position();
        let wco = self.wco();
        let mut s = format!("<{}|", self.state.name());
        let (p, word) = if mask & 1 == 1 {
            (m, "MPos")
        } else {
            ([m[0] - wco[0], m[1] - wco[1]], "WPos")
        };
        s += &format!(
            "{word}:{},{},{}",
            fmt_axis(p[0], inches),
            fmt_axis(p[1], inches),
            fmt_axis(0.0, inches)
        );
        if mask & 2 == 2 {
            s += &format!(
                "|Bf:{},{}",
                self.planner_available(),
                RX_BUFFER_SIZE + 1 - self.rx.len()
            );
        }
        let speed = self.current.as_ref().map_or(0.0, |(m, _)| m.speed()) * 60.0;
        s += &format!("|FS:{},{}", speed.round() as i64, self.modal.speed as i64);
        let mut pins = self.pins.clone();
        if matches!(self.state, State::Door { .. }) {
            pins.push('D');
        }
        if !pins.is_empty() {
            s += &format!("|Pn:{pins}");
        }
        match self.reports % 10 {
            0 => {
                s += &format!(
                    "|WCO:{},{},{}",
                    fmt_axis(wco[0], inches),
                    fmt_axis(wco[1], inches),
                    fmt_axis(0.0, inches)
                )
            }
            1 => s += "|Ov:100,100,100",
            _ => {}
        }
        self.reports += 1;
        s.push('>');
        s
    }

    fn wco(&self) -> [f64; 2] {
        let c = self.coords[self.modal.coord];
        [c[0] + self.g92[0], c[1] + self.g92[1]]
    }

    fn planner_available(&self) -> usize {
        PLANNER_BLOCKS.saturating_sub(self.planner.len() + usize::from(self.current.is_some()))
    }

    fn feed_hold(&mut self, door: bool) {
        match self.state {
            State::Run | State::Hold { .. } | State::Door { .. } if door => {
                if let Some((m, _)) = &mut self.current {
                    m.hold();
                }
                self.state = State::Door {
                    complete: self.current.is_none(),
                };
            }
            State::Idle if door => self.state = State::Door { complete: true },
            State::Run => {
                if let Some((m, _)) = &mut self.current {
                    m.hold();
                }
                self.state = State::Hold {
                    complete: self.current.is_none(),
                };
            }
            State::Idle => self.state = State::Hold { complete: true },
            State::Jog => self.jog_cancel(),
            _ => {}
        }
    }

    fn cycle_resume(&mut self) {
        if matches!(
            self.state,
            State::Hold { complete: true } | State::Door { complete: true }
        ) {
            if let Some((m, _)) = &mut self.current {
                m.resume();
            }
            self.state = if self.current.is_some() || !self.planner.is_empty() {
                State::Run
            } else {
                State::Idle
            };
            self.start_next();
        }
    }

    fn jog_cancel(&mut self) {
        if self.state != State::Jog {
            return;
        }
        self.planner.retain(|b| !b.jog);
        if matches!(
            self.pending,
            Some(Pending::Plan(PlanBlock { jog: true, .. }))
        ) {
            self.pending = None;
            self.emit("ok");
        }
        match &mut self.current {
            Some((m, true)) => {
                m.hold();
                self.jog_cancelling = true;
            }
            _ => self.state = State::Idle,
        }
    }

    /// Plays `dt` of simulated time: motion, dwell, alarm pause, stalled status.
    pub fn advance(&mut self, dt: Duration) {
        let mut t = dt.as_secs_f64();
        self.pause = (self.pause - t).max(0.0);
        if let Some(Some(left)) = &mut self.stall {
            *left -= t;
            if *left <= 0.0 {
                self.stall = None;
            }
        }
        self.pump();
        let mut guard = 0;
        while t > 0.0 && guard < 10_000 {
            guard += 1;
            if let Some(Pending::Dwell(left)) = &mut self.pending {
                if *left > t {
                    *left -= t;
                    break;
                }
                t -= *left;
                self.pending = None;
                self.emit("ok");
                self.pump();
                continue;
            }
            if self.current.is_none() && !self.start_next() {
                break;
            }
            let Some((m, _)) = &mut self.current else {
                break;
            };
            t = m.advance(t);
            self.pos = m.position();
            if self.check_hard_limits() {
                break;
            }
            let Some((m, jog)) = &self.current else {
                break;
            };
            if !m.profile_done() {
                continue;
            }
            let jog = *jog;
            if !m.done() {
                // A hold (or jog cancel) has come to rest.
                if self.jog_cancelling {
                    self.jog_cancelling = false;
                    self.current = None;
                    self.planned = self.pos;
                    self.state = State::Idle;
                } else {
                    self.state = match self.state {
                        State::Door { .. } => State::Door { complete: true },
                        _ => State::Hold { complete: true },
                    };
                    if self.pending == Some(Pending::SoftLimit) {
                        self.alarm(2);
                    }
                }
                break;
            }
            self.current = None;
            if self.state == State::Home {
                self.homing_step();
            } else if self.planner.is_empty() {
                if matches!(self.state, State::Run | State::Jog) {
                    self.state = State::Idle;
                }
            } else if jog && self.state == State::Jog {
                // Next jog block follows.
            }
            self.pump();
        }
        self.pump();
    }

    /// True when a hard limit tripped.
    fn check_hard_limits(&mut self) -> bool {
        let travel = [self.settings.get(130), self.settings.get(131)];
        let out = (0..2).any(|i| self.pos[i] > EPS_MM || self.pos[i] < -travel[i] - EPS_MM);
        if !out {
            return false;
        }
        for (i, t) in travel.iter().enumerate() {
            self.pos[i] = self.pos[i].clamp(-t, 0.0);
        }
        if self.settings.flag(21) {
            self.pins = "X".into();
            self.alarm(1);
            true
        } else {
            false
        }
    }

    /// Starts the next queued block if the state lets motion run.
    fn start_next(&mut self) -> bool {
        if self.current.is_some() {
            return true;
        }
        if !matches!(self.state, State::Run | State::Jog | State::Idle) {
            return false;
        }
        let Some(b) = self.planner.pop_front() else {
            return false;
        };
        self.begin(b);
        self.state = if b.jog { State::Jog } else { State::Run };
        true
    }

    fn begin(&mut self, b: PlanBlock) {
        let rates = [self.settings.get(110) / 60.0, self.settings.get(111) / 60.0];
        let acc = [self.settings.get(120), self.settings.get(121)];
        let probe = Move::new(self.pos, b.to, 1.0, 1.0);
        let (vmax, a) = motion::limits(probe.dir(), rates, acc);
        let v = b.feed.min(vmax);
        self.current = Some((Move::new(self.pos, b.to, v, a), b.jog));
    }

    fn homing_step(&mut self) {
        let pull = self.settings.get(27);
        match self.homing_phase {
            1 => {
                self.homing_phase = 2;
                let b = PlanBlock {
                    to: [-pull, -pull],
                    feed: self.settings.get(24) / 60.0,
                    jog: false,
                };
                self.begin(b);
            }
            _ => {
                self.homing_phase = 0;
                self.pos = [-pull, -pull];
                self.planned = self.pos;
                self.state = State::Idle;
                self.pending = None;
                self.emit("ok");
            }
        }
    }

    /// Takes lines from the RX buffer while nothing blocks.
    fn pump(&mut self) {
        loop {
            if self.critical || self.pause > 0.0 || self.state == State::Sleep {
                return;
            }
            if let Some(p) = self.pending.clone() {
                match p {
                    Pending::Plan(b) => {
                        if self.planner_available() == 0 {
                            return;
                        }
                        self.pending = None;
                        self.queue(b);
                        self.emit("ok");
                    }
                    Pending::Sync(block) => {
                        if self.current.is_some() || !self.planner.is_empty() {
                            return;
                        }
                        self.pending = None;
                        let r = self.exec_sync(&block);
                        if self.pending.is_none() {
                            self.status_reply(r);
                        }
                        continue;
                    }
                    _ => return,
                }
            }
            let Some(line) = self.next_line() else {
                return;
            };
            self.lines += 1;
            for f in self.random.draw() {
                self.faults.push((self.lines, f));
            }
            let code = if self.overflow {
                self.overflow = false;
                11
            } else {
                self.execute(&line)
            };
            if self.pending.is_none() && code != 255 {
                self.status_reply(code);
            }
            if self.reset_after_line {
                self.reset_after_line = false;
                self.flush_all();
                self.state = State::Idle;
                self.banner();
            }
            self.fire_faults();
        }
    }

    /// Reads characters from the RX buffer into the line buffer as GRBL does (spaces and
    /// control characters dropped, comments stripped, upper-cased); a whole line, or
    /// `None` when the buffer runs dry first.
    fn next_line(&mut self) -> Option<Vec<u8>> {
        while let Some(c) = self.rx.pop_front() {
            if c == b'\n' || c == b'\r' {
                self.comment = Comment::None;
                return Some(std::mem::take(&mut self.line));
            }
            match self.comment {
                Comment::Paren => {
                    if c == b')' {
                        self.comment = Comment::None;
                    }
                    continue;
                }
                Comment::Semi => continue,
                Comment::None => {}
            }
            match c {
                b'(' => self.comment = Comment::Paren,
                b';' => self.comment = Comment::Semi,
                c if c <= b' ' || c == 0x7f => {}
                c => {
                    if self.line.len() >= LINE_BUFFER_SIZE {
                        self.overflow = true;
                    } else {
                        self.line.push(c.to_ascii_uppercase());
                    }
                }
            }
        }
        None
    }

    /// Executes one line; the GRBL status code (255 = no reply: an alarm took over).
    fn execute(&mut self, line: &[u8]) -> u8 {
        if line.is_empty() {
            return 0;
        }
        if line[0] == b'$' {
            return self.system(&line[1..]);
        }
        match self.state {
            State::Alarm | State::Jog | State::Sleep => return 9,
            _ => {}
        }
        match gcode::parse(line, false) {
            Ok(b) => self.exec_gcode(b),
            Err(e) => e,
        }
    }

    fn idle_or_alarm(&self) -> bool {
        matches!(self.state, State::Idle | State::Alarm)
    }

    fn system(&mut self, cmd: &[u8]) -> u8 {
        match cmd {
            b"" => {
                self.emit(
                    "[HLP:$$ $# $G $I $N $x=val $Nx=line $J=line $SLP $C $X $H ~ ! ? ctrl-x]",
                );
                0
            }
            b"$" => {
                if matches!(self.state, State::Run | State::Hold { .. } | State::Jog) {
                    return 8;
                }
                for l in self.settings.lines() {
                    self.emit(&l);
                }
                0
            }
            b"G" => {
                let m = &self.modal;
                let s = format!(
                    "[GC:G{} G{} G17 G{} G{} G94 M{} M{} T{} F{} S{}]",
                    if m.rapid { 0 } else { 1 },
                    54 + m.coord,
                    if m.inches { 20 } else { 21 },
                    if m.incremental { 91 } else { 90 },
                    m.spindle,
                    m.coolant,
                    m.tool as i64,
                    m.feed_mm_min.round() as i64,
                    m.speed as i64,
                );
                self.emit(&s);
                0
            }
            b"C" => {
                if self.state == State::Check {
                    self.emit("[MSG:Disabled]");
                    self.reset_after_line = true;
                } else if self.state == State::Idle {
                    self.state = State::Check;
                    self.emit("[MSG:Enabled]");
                } else {
                    return 8;
                }
                0
            }
            b"X" => {
                if self.state == State::Alarm {
                    self.emit("[MSG:Caution: Unlocked]");
                    self.state = State::Idle;
                }
                0
            }
            _ if cmd.starts_with(b"J=") => {
                if !matches!(self.state, State::Idle | State::Jog) {
                    return 8;
                }
                self.jog(&cmd[2..])
            }
            _ if !self.idle_or_alarm() => 8,
            b"#" => {
                let inches = self.settings.flag(13);
                let f = |p: [f64; 2]| {
                    format!(
                        "{},{},{}",
                        fmt_axis(p[0], inches),
                        fmt_axis(p[1], inches),
                        fmt_axis(0.0, inches)
                    )
                };
                for i in 0..6 {
                    let l = format!("[G{}:{}]", 54 + i, f(self.coords[i]));
                    self.emit(&l);
                }
                let l = [
                    format!("[G28:{}]", f([0.0; 2])),
                    format!("[G30:{}]", f([0.0; 2])),
                    format!("[G92:{}]", f(self.g92)),
                    format!("[TLO:{}]", fmt_axis(0.0, inches)),
                    format!("[PRB:{}:0]", f([0.0; 2])),
                ];
                for l in l {
                    self.emit(&l);
                }
                0
            }
            b"H" => {
                if !self.settings.flag(22) {
                    return 5;
                }
                self.state = State::Home;
                self.homing_phase = 1;
                self.pending = Some(Pending::Homing);
                self.begin(PlanBlock {
                    to: [0.0, 0.0],
                    feed: self.settings.get(25) / 60.0,
                    jog: false,
                });
                0
            }
            b"I" => {
                self.emit("[VER:1.1h.20190825:]");
                self.emit(&format!("[OPT:V,{PLANNER_BLOCKS},{}]", RX_BUFFER_SIZE + 1));
                0
            }
            b"N" => {
                self.emit("$N0=");
                self.emit("$N1=");
                0
            }
            b"SLP" => {
                self.flush_all();
                self.state = State::Sleep;
                self.emit("[MSG:Sleeping]");
                0
            }
            b"RST=$" | b"RST=*" => {
                self.settings = Settings::from_config(&self.cfg);
                self.emit("[MSG:Restoring defaults]");
                0
            }
            b"RST=#" => {
                self.coords = [[0.0; 2]; 6];
                self.emit("[MSG:Restoring defaults]");
                0
            }
            _ => {
                let mut i = 0;
                let Some(n) = gcode::read_number(cmd, &mut i) else {
                    return 2;
                };
                if cmd.get(i) != Some(&b'=') {
                    return 3;
                }
                i += 1;
                let Some(v) = gcode::read_number(cmd, &mut i) else {
                    return 2;
                };
                if i != cmd.len() {
                    return 2;
                }
                match self.settings.set(n, v) {
                    Ok(()) => 0,
                    Err(e) => e,
                }
            }
        }
    }

    fn within_travel(&self, p: [f64; 2]) -> bool {
        let travel = [self.settings.get(130), self.settings.get(131)];
        (0..2).all(|i| p[i] <= EPS_MM && p[i] >= -travel[i] - EPS_MM)
    }

    fn target(&self, b: &Block, inches: bool, incremental: bool, machine: bool) -> [f64; 2] {
        let k = if inches { 25.4 } else { 1.0 };
        let wco = self.wco();
        let mut t = self.planned;
        for i in 0..2 {
            if let Some(v) = b.xy[i] {
                t[i] = if machine {
                    v * k
                } else if incremental {
                    self.planned[i] + v * k
                } else {
                    v * k + wco[i]
                };
            }
        }
        t
    }

    fn jog(&mut self, line: &[u8]) -> u8 {
        let b = match gcode::parse(line, true) {
            Ok(b) => b,
            Err(e) => return e,
        };
        let inches = b.inches.unwrap_or(self.modal.inches);
        let incremental = b
            .distance
            .map_or(self.modal.incremental, |d| d == Distance::Incremental);
        let machine = b.non_modal == Some(NonModal::Absolute);
        let Some(f) = b.f else {
            return 22;
        };
        if !b.xy.iter().any(Option::is_some) {
            return 26;
        }
        let to = self.target(&b, inches, incremental && !machine, machine);
        if self.settings.flag(20) && !self.within_travel(to) {
            return 15;
        }
        let feed = f * if inches { 25.4 } else { 1.0 } / 60.0;
        if feed <= 0.0 {
            return 22;
        }
        self.plan(PlanBlock {
            to,
            feed,
            jog: true,
        });
        0
    }

    /// Queues `b` now or marks it pending for planner room. A block that moves no
    /// axis by a whole step is dropped, as GRBL's planner drops empty blocks (the line
    /// still gets its `ok`, the state stays as it is).
    fn plan(&mut self, b: PlanBlock) {
        let steps = [self.settings.get(100), self.settings.get(101)];
        let empty =
            (0..2).all(|i| (b.to[i] * steps[i]).round() == (self.planned[i] * steps[i]).round());
        if empty {
            return;
        }
        self.planned = b.to;
        if self.planner_available() == 0 {
            self.pending = Some(Pending::Plan(b));
        } else {
            self.queue(b);
        }
    }

    fn queue(&mut self, b: PlanBlock) {
        self.planner.push_back(b);
        if self.state == State::Idle {
            self.start_next();
        }
    }

    fn exec_gcode(&mut self, b: Block) -> u8 {
        let needs_sync = matches!(
            b.non_modal,
            Some(NonModal::Dwell) | Some(NonModal::SetCoord)
        ) || b.coord.is_some_and(|c| c != self.modal.coord);
        if needs_sync
            && self.state != State::Check
            && (self.current.is_some() || !self.planner.is_empty())
        {
            self.pending = Some(Pending::Sync(b));
            return 0;
        }
        self.exec_sync(&b)
    }

    /// Executes a block whose synchronisation (if any) is done.
    fn exec_sync(&mut self, b: &Block) -> u8 {
        let mut m = self.modal.clone();
        if let Some(i) = b.inches {
            m.inches = i;
        }
        let k = if m.inches { 25.4 } else { 1.0 };
        if let Some(f) = b.f {
            m.feed_mm_min = f * k;
        }
        if let Some(s) = b.spindle {
            m.spindle = s;
        }
        if let Some(c) = b.coolant {
            m.coolant = c;
        }
        if let Some(t) = b.t {
            m.tool = t;
        }
        if let Some(s) = b.s {
            m.speed = s;
        }
        if let Some(d) = b.distance {
            m.incremental = d == Distance::Incremental;
        }
        if let Some(c) = b.coord {
            m.coord = c;
        }
        if let Some(r) = b.motion {
            m.rapid = !r;
        }
        let axes = b.xy.iter().any(Option::is_some);
        let machine = b.non_modal == Some(NonModal::Absolute);
        let motion = match b.non_modal {
            Some(NonModal::SetCoord) | Some(NonModal::SetOffset) => false,
            _ => axes,
        };
        if motion && !m.rapid && m.feed_mm_min <= 0.0 {
            return 22;
        }
        let check = self.state == State::Check;
        // Commit the modal state, then the non-modal action, then the motion.
        let old_coord = self.modal.coord;
        if m.coord != old_coord
            || matches!(
                b.non_modal,
                Some(NonModal::SetCoord | NonModal::SetOffset | NonModal::ClearOffset)
            )
        {
            // GRBL sends `WCO:` in the next report whenever it changes.
            self.reports = 0;
        }
        self.modal = m.clone();
        match b.non_modal {
            Some(NonModal::Dwell) => {
                let secs = b.p.unwrap_or(0.0);
                if !check && secs > 0.0 {
                    self.pending = Some(Pending::Dwell(secs));
                }
                return 0;
            }
            Some(NonModal::SetCoord) => {
                let l = b.l.unwrap_or(2.0);
                let p = b.p.unwrap_or(0.0) as usize;
                let idx = if p == 0 { old_coord } else { p - 1 };
                for i in 0..2 {
                    if let Some(v) = b.xy[i] {
                        let v = v * k;
                        self.coords[idx][i] = if l == 20.0 {
                            // Current position becomes `v` in that system.
                            self.planned[i] - v - self.g92[i]
                        } else if m.incremental {
                            self.coords[idx][i] + v
                        } else {
                            v
                        };
                    }
                }
                return 0;
            }
            Some(NonModal::SetOffset) => {
                let c = self.coords[self.modal.coord];
                for (i, w) in b.xy.iter().enumerate() {
                    if let Some(v) = w {
                        self.g92[i] = self.planned[i] - c[i] - v * k;
                    }
                }
                return 0;
            }
            Some(NonModal::ClearOffset) => self.g92 = [0.0; 2],
            _ => {}
        }
        if !motion {
            return 0;
        }
        let to = self.target(b, m.inches, m.incremental && !machine, machine);
        if self.settings.flag(20) && !self.within_travel(to) {
            if self.current.is_some() && !check {
                self.pending = Some(Pending::SoftLimit);
                if let Some((mv, _)) = &mut self.current {
                    mv.hold();
                }
                self.state = State::Hold { complete: false };
            } else {
                self.alarm(2);
            }
            return 255;
        }
        if check {
            self.planned = to;
            return 0;
        }
        let feed = if m.rapid {
            f64::INFINITY
        } else {
            m.feed_mm_min / 60.0
        };
        self.plan(PlanBlock {
            to,
            feed,
            jog: false,
        });
        0
    }
}
