//! A scripted GRBL 1.1 peer on the master end of a pty, for the tests: banner, `$$`,
//! one reply per line (after a chosen delay), status replies, a straight-line motion
//! model with hold/resume, jog cancel and soft reset. Not an emulator: just enough
//! to exercise the driver, with knobs to misbehave.

use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the peer does.
#[derive(Debug, Clone)]
pub struct Script {
    /// `$$` lines, `(number, value)`.
    pub settings: Vec<(u16, String)>,
    /// Delay before each reply.
    pub ack_delay: Duration,
    /// Lines starting with this get no reply at all.
    pub no_reply_to: Option<String>,
    /// Lines starting with the prefix get `error:N`.
    pub errors: Vec<(String, u8)>,
    /// Whether `?` is answered.
    pub answer_status: bool,
    /// Homing enabled: starts (and resets) in `Alarm`.
    pub homing: bool,
    /// Hang up after this many lines.
    pub hang_up_after_lines: Option<usize>,
    /// Stop answering `?` once a motion line arrives.
    pub mute_on_motion: bool,
    /// Report `WPos` (never `WCO`) with this G54 offset instead of `MPos`.
    pub wpos_g54: Option<[f64; 2]>,
    /// Trip a hard limit (`ALARM:1`, critical) on the first motion line.
    pub hard_limit_on_motion: bool,
}

impl Default for Script {
    fn default() -> Self {
        Self {
            settings: vec![
                (10, "1".into()),
                (20, "0".into()),
                (21, "0".into()),
                (22, "0".into()),
                (100, "80.000".into()),
                (101, "80.000".into()),
                (110, "20000.000".into()),
                (111, "20000.000".into()),
                (120, "500.000".into()),
                (121, "500.000".into()),
                (130, "100.000".into()),
                (131, "100.000".into()),
            ],
            ack_delay: Duration::ZERO,
            no_reply_to: None,
            errors: Vec::new(),
            answer_status: true,
            homing: false,
            hang_up_after_lines: None,
            mute_on_motion: false,
            wpos_g54: None,
            hard_limit_on_motion: false,
        }
    }
}

/// What the peer saw.
#[derive(Debug, Default, Clone)]
pub struct Log {
    /// Every byte received, in order.
    pub bytes: Vec<u8>,
    /// Every complete line received.
    pub lines: Vec<String>,
    /// Most bytes of lines received and not yet answered, at any time.
    pub max_unanswered: usize,
    /// Index into `lines` at the moment each `?` arrived (lines received before it).
    pub status_queries_after_lines: Vec<usize>,
}

/// A running peer.
pub struct Peer {
    /// The pty slave path the driver opens.
    pub path: String,
    /// What it saw.
    pub log: Arc<Mutex<Log>>,
    /// Keeps the slave end open (so the master never reads EIO between opens).
    _slave: TTYPort,
    stop: Arc<Mutex<bool>>,
}

impl Peer {
    /// Starts a peer with `script`.
    pub fn start(script: Script) -> Peer {
        // The slave end is kept open but never locked, so the driver can open it by
        // path with its usual exclusive lock.
        let (mut master, slave) = TTYPort::pair().expect("pty pair");
        master
            .set_timeout(Duration::from_millis(1))
            .expect("timeout");
        let path = slave.name().expect("pty name");
        let log = Arc::new(Mutex::new(Log::default()));
        let stop = Arc::new(Mutex::new(false));
        let (l, s) = (log.clone(), stop.clone());
        std::thread::spawn(move || Machine::new(script, l, s).run(&mut master));
        Peer {
            path,
            log,
            _slave: slave,
            stop,
        }
    }

    /// A copy of the log.
    pub fn log(&self) -> Log {
        self.log.lock().expect("log").clone()
    }

    /// Closes the master end: the driver sees the port hang up.
    pub fn hang_up(&self) {
        *self.stop.lock().expect("stop") = true;
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        self.hang_up();
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum State {
    Idle,
    Run,
    Jog,
    Hold,
    Home,
    Alarm,
}

struct Move {
    from: [f64; 2],
    to: [f64; 2],
    total: f64,
    done: f64,
}

struct Machine {
    script: Script,
    log: Arc<Mutex<Log>>,
    stop: Arc<Mutex<bool>>,
    state: State,
    pos: [f64; 2],
    motion: Option<Move>,
    /// Lines waiting for their reply: (line, bytes, due).
    waiting: std::collections::VecDeque<(String, usize, Instant)>,
    partial: Vec<u8>,
    unanswered: usize,
    last_tick: Instant,
    /// `$H` waiting for the end of homing.
    homing_reply: bool,
    muted: bool,
    out: Vec<u8>,
}

impl Machine {
    fn new(script: Script, log: Arc<Mutex<Log>>, stop: Arc<Mutex<bool>>) -> Self {
        let state = if script.homing {
            State::Alarm
        } else {
            State::Idle
        };
        Self {
            script,
            log,
            stop,
            state,
            pos: [0.0, 0.0],
            motion: None,
            waiting: Default::default(),
            partial: Vec::new(),
            unanswered: 0,
            last_tick: Instant::now(),
            homing_reply: false,
            muted: false,
            out: Vec::new(),
        }
    }

    fn say(&mut self, s: &str) {
        self.out.extend_from_slice(s.as_bytes());
        self.out.extend_from_slice(b"\r\n");
    }

    fn run(mut self, port: &mut TTYPort) {
        let mut buf = [0u8; 256];
        let mut lines_seen = 0usize;
        loop {
            if *self.stop.lock().expect("stop") {
                return;
            }
            if let Ok(n) = port.read(&mut buf) {
                for &b in &buf[..n] {
                    self.byte(b);
                }
            }
            self.tick();
            let now = Instant::now();
            while let Some((_, _, due)) = self.waiting.front() {
                if *due > now || self.homing_reply {
                    break;
                }
                let Some((line, bytes, _)) = self.waiting.pop_front() else {
                    break;
                };
                lines_seen += 1;
                self.unanswered -= bytes;
                self.line(&line);
                // Reply timing of the next line starts now.
                if let Some(next) = self.waiting.front_mut() {
                    next.2 = Instant::now() + self.script.ack_delay;
                }
                if self
                    .script
                    .hang_up_after_lines
                    .is_some_and(|n| lines_seen >= n)
                {
                    let _ = port.write_all(&self.out);
                    return;
                }
            }
            if !self.out.is_empty() {
                let out = std::mem::take(&mut self.out);
                if port.write_all(&out).is_err() {
                    return;
                }
            }
        }
    }

    fn byte(&mut self, b: u8) {
        self.log.lock().expect("log").bytes.push(b);
        match b {
            b'?' => {
                let n = self.log.lock().expect("log").lines.len();
                self.log
                    .lock()
                    .expect("log")
                    .status_queries_after_lines
                    .push(n);
                if self.script.answer_status && !self.muted {
                    let st = match self.state {
                        State::Idle => "Idle",
                        State::Run => "Run",
                        State::Jog => "Jog",
                        State::Hold => "Hold:0",
                        State::Home => "Home",
                        State::Alarm => "Alarm",
                    };
                    let s = match self.script.wpos_g54 {
                        None => format!(
                            "<{st}|MPos:{:.3},{:.3},0.000|Bf:15,128|FS:0,0>",
                            self.pos[0], self.pos[1]
                        ),
                        Some(o) => format!(
                            "<{st}|WPos:{:.3},{:.3},0.000|Bf:15,128|FS:0,0>",
                            self.pos[0] - o[0],
                            self.pos[1] - o[1]
                        ),
                    };
                    self.say(&s);
                }
            }
            b'!' => {
                if matches!(self.state, State::Run) {
                    self.state = State::Hold;
                } else if self.state == State::Jog {
                    self.motion = None;
                    self.state = State::Idle;
                }
            }
            b'~' => {
                if self.state == State::Hold {
                    self.state = State::Run;
                }
            }
            0x85 => {
                if self.state == State::Jog {
                    self.motion = None;
                    self.state = State::Idle;
                }
            }
            0x18 => {
                let moving = matches!(self.state, State::Run | State::Jog | State::Hold);
                // GRBL keeps an alarm through a reset.
                let alarmed = self.state == State::Alarm;
                self.motion = None;
                self.waiting.clear();
                self.partial.clear();
                self.unanswered = 0;
                self.homing_reply = false;
                if moving {
                    self.say("ALARM:3");
                }
                self.say("");
                self.say("Grbl 1.1h ['$' for help]");
                if moving || alarmed || self.script.homing {
                    self.state = State::Alarm;
                    self.say("[MSG:'$H'|'$X' to unlock]");
                } else {
                    self.state = State::Idle;
                }
            }
            b'\n' => {
                let line = String::from_utf8_lossy(&self.partial).to_string();
                let bytes = self.partial.len() + 1;
                self.unanswered += 1;
                self.partial.clear();
                self.log.lock().expect("log").lines.push(line.clone());
                let due = if self.waiting.is_empty() {
                    Instant::now() + self.script.ack_delay
                } else {
                    Instant::now() + Duration::from_secs(3600)
                };
                self.waiting.push_back((line, bytes, due));
            }
            _ => {
                self.partial.push(b);
                self.unanswered += 1;
            }
        }
        let mut log = self.log.lock().expect("log");
        log.max_unanswered = log.max_unanswered.max(self.unanswered);
    }

    fn tick(&mut self) {
        let now = Instant::now();
        let dt = (now - self.last_tick).as_secs_f64();
        self.last_tick = now;
        if self.state == State::Home {
            if let Some(m) = &mut self.motion {
                m.done += dt;
                if m.done >= m.total {
                    self.motion = None;
                    self.pos = [0.0, 0.0];
                    self.state = State::Idle;
                    self.homing_reply = false;
                    self.say("ok");
                }
            }
            return;
        }
        if !matches!(self.state, State::Run | State::Jog) {
            return;
        }
        let Some(m) = &mut self.motion else {
            self.state = State::Idle;
            return;
        };
        m.done = (m.done + dt).min(m.total);
        let f = if m.total > 0.0 { m.done / m.total } else { 1.0 };
        self.pos = [
            m.from[0] + (m.to[0] - m.from[0]) * f,
            m.from[1] + (m.to[1] - m.from[1]) * f,
        ];
        if f >= 1.0 {
            self.motion = None;
            self.state = State::Idle;
        }
    }

    fn line(&mut self, line: &str) {
        if let Some(p) = &self.script.no_reply_to {
            if line.starts_with(p.as_str()) {
                return;
            }
        }
        if let Some((_, code)) = self
            .script
            .errors
            .iter()
            .find(|(p, _)| line.starts_with(p.as_str()))
        {
            let s = format!("error:{code}");
            self.say(&s);
            return;
        }
        if line == "$$" {
            for (n, v) in self.script.settings.clone() {
                self.say(&format!("${n}={v}"));
            }
            self.say("ok");
            return;
        }
        if line == "$I" {
            self.say("[VER:1.1h.20190830:]");
            self.say("[OPT:V,15,128]");
            self.say("ok");
            return;
        }
        if line == "$#" {
            let o = self.script.wpos_g54.unwrap_or([0.0, 0.0]);
            self.say(&format!("[G54:{:.3},{:.3},0.000]", o[0], o[1]));
            for g in ["G55", "G56", "G57", "G58", "G59", "G28", "G30", "G92"] {
                self.say(&format!("[{g}:0.000,0.000,0.000]"));
            }
            self.say("[TLO:0.000]");
            self.say("[PRB:0.000,0.000,0.000:0]");
            self.say("ok");
            return;
        }
        if line == "$H" {
            self.state = State::Home;
            self.motion = Some(Move {
                from: self.pos,
                to: [0.0, 0.0],
                total: 0.05,
                done: 0.0,
            });
            self.homing_reply = true;
            return;
        }
        if line == "$X" {
            if self.state == State::Alarm {
                self.state = State::Idle;
            }
            self.say("ok");
            return;
        }
        if self.state == State::Alarm && !line.starts_with('$') {
            self.say("error:9");
            return;
        }
        let jog = line.starts_with("$J=");
        if line.split_whitespace().any(|w| w == "G1") || jog {
            let word = |c: char| {
                line.split_whitespace()
                    .chain(line.split('='))
                    .find_map(|w| w.strip_prefix(c).and_then(|v| v.parse::<f64>().ok()))
            };
            let (Some(x), Some(y), Some(f)) = (word('X'), word('Y'), word('F')) else {
                self.say("error:26");
                return;
            };
            self.muted |= self.script.mute_on_motion;
            let dist = (x - self.pos[0]).hypot(y - self.pos[1]);
            self.motion = Some(Move {
                from: self.pos,
                to: [x, y],
                total: dist / f * 60.0,
                done: 0.0,
            });
            self.state = if jog { State::Jog } else { State::Run };
            if self.script.hard_limit_on_motion {
                self.script.hard_limit_on_motion = false;
                self.say("ok");
                self.motion = None;
                self.state = State::Alarm;
                self.say("ALARM:1");
                self.say("[MSG:Reset to continue]");
                return;
            }
        }
        self.say("ok");
    }
}
