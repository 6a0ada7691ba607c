//! Every line GRBL 1.1 sends, parsed (pure: no I/O).
//!
//! [`parse`] takes one line without its line ending and returns a [`Report`]; a line it
//! cannot read is a [`ParseError`] naming the line and what is wrong, never a panic.
//! [`error_text`] and [`alarm_text`] give the firmware's error and alarm codes in words
//! (GRBL 1.1's `error_codes_en_US.csv` and `alarm_codes_en_US.csv`).

/// A machine state from a status report.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MachineState {
    /// `Idle`.
    Idle,
    /// `Run`.
    Run,
    /// `Hold:0` (stopped, ready to resume) or `Hold:1` (decelerating); the number.
    Hold(u8),
    /// `Jog`.
    Jog,
    /// `Alarm`.
    Alarm,
    /// `Door:0`…`Door:3`; the number.
    Door(u8),
    /// `Check`.
    Check,
    /// `Home`.
    Home,
    /// `Sleep`.
    Sleep,
}

/// The input pins a status report names as triggered (`Pn:`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Pins {
    /// X limit.
    pub x: bool,
    /// Y limit.
    pub y: bool,
    /// Z limit.
    pub z: bool,
    /// Probe.
    pub probe: bool,
    /// Safety door.
    pub door: bool,
    /// Feed-hold button.
    pub hold: bool,
    /// Soft-reset button.
    pub reset: bool,
    /// Cycle-start button.
    pub start: bool,
}

/// A real-time status report `<State|MPos:…|…>`: every field but the state is
/// optional (GRBL sends what `$10` and its refresh counters ask for).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StatusReport {
    /// State (`None` only in [`Default`]).
    pub state: Option<MachineState>,
    /// `MPos:` machine position, 2 or more axes.
    pub mpos: Option<Vec<f64>>,
    /// `WPos:` work position.
    pub wpos: Option<Vec<f64>>,
    /// `WCO:` work coordinate offset (MPos = WPos + WCO).
    pub wco: Option<Vec<f64>>,
    /// `Bf:` planner blocks free, receive-buffer bytes free.
    pub buffer: Option<(u16, u16)>,
    /// `Ln:` line number.
    pub line_number: Option<u32>,
    /// `F:` or the first value of `FS:`, feed rate.
    pub feed: Option<f64>,
    /// Second value of `FS:`, spindle speed.
    pub spindle: Option<f64>,
    /// `Pn:` triggered pins (absent: none).
    pub pins: Option<Pins>,
    /// `Ov:` feed, rapid, spindle overrides, %.
    pub overrides: Option<[u16; 3]>,
    /// `A:` accessory states (letters).
    pub accessories: Option<String>,
}

impl StatusReport {
    /// The machine position's first two axes: `MPos`, or `WPos + WCO` with the
    /// report's own `WCO` or else `last_wco` (GRBL sends `WCO` only now and then).
    pub fn machine_xy(&self, last_wco: Option<&[f64]>) -> Option<[f64; 2]> {
        if let Some(m) = &self.mpos {
            return Some([*m.first()?, *m.get(1)?]);
        }
        let w = self.wpos.as_ref()?;
        let o = self.wco.as_deref().or(last_wco)?;
        Some([w.first()? + o.first()?, w.get(1)? + o.get(1)?])
    }
}

/// One line from the controller.
#[derive(Debug, Clone, PartialEq)]
pub enum Report {
    /// `ok`.
    Ok,
    /// `error:N`.
    Error(u8),
    /// `ALARM:N`.
    Alarm(u8),
    /// `<…>`.
    Status(StatusReport),
    /// `Grbl 1.1h ['$' for help]`: the controller (re)started; the version.
    Banner(String),
    /// `[MSG:…]`.
    Message(String),
    /// `[GC:…]`: parser state.
    ParserState(String),
    /// `[HLP:…]`.
    Help(String),
    /// `[G54:…]` … `[G92:…]`, `[G28:…]`, `[G30:…]`, `[TLO:…]`, `[PRB:…]` (`$#`).
    Parameter {
        /// `G54`, `TLO`, `PRB`, ….
        name: String,
        /// Values.
        values: Vec<f64>,
        /// `PRB`'s success flag.
        success: Option<bool>,
    },
    /// `[VER:…]`: build version and info string.
    Version(String),
    /// `[OPT:…]`: build options.
    Options(String),
    /// `$N=value`.
    Setting {
        /// `N`.
        number: u16,
        /// The value as sent.
        value: String,
    },
    /// `$Nn=line`: a start-up block.
    StartupLine {
        /// `n`.
        number: u8,
        /// The block.
        line: String,
    },
    /// `>line:ok` / `>line:error:N`: a start-up block run.
    StartupRun(String),
    /// `[echo:…]`.
    Echo(String),
}

/// A line the parser cannot read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot read `{line}` from the controller: {reason}")]
pub struct ParseError {
    /// The line (cut to 80 characters).
    pub line: String,
    /// What is wrong.
    pub reason: String,
}

fn bad(line: &str, reason: impl Into<String>) -> ParseError {
    ParseError {
        line: line.chars().take(80).collect(),
        reason: reason.into(),
    }
}

/// Parses one line (without `\r\n`; surrounding whitespace is ignored).
pub fn parse(line: &str) -> Result<Report, ParseError> {
    let l = line.trim();
    if l == "ok" {
        return Ok(Report::Ok);
    }
    if let Some(n) = l.strip_prefix("error:") {
        return code(l, n).map(Report::Error);
    }
    if let Some(n) = l.strip_prefix("ALARM:") {
        return code(l, n).map(Report::Alarm);
    }
    if l.starts_with('<') {
        return status(l).map(Report::Status);
    }
    if let Some(rest) = l.strip_prefix("Grbl ") {
        let version = rest.split_whitespace().next().unwrap_or_default();
        if version.is_empty() {
            return Err(bad(l, "banner without a version"));
        }
        return Ok(Report::Banner(version.to_owned()));
    }
    if l.starts_with('[') {
        return feedback(l);
    }
    if let Some(rest) = l.strip_prefix('$') {
        return setting(l, rest);
    }
    if let Some(rest) = l.strip_prefix('>') {
        return Ok(Report::StartupRun(rest.to_owned()));
    }
    if l.is_empty() {
        return Err(bad(l, "empty line"));
    }
    Err(bad(l, "not a GRBL 1.1 message"))
}

fn code(l: &str, n: &str) -> Result<u8, ParseError> {
    n.parse::<u8>()
        .map_err(|_| bad(l, format!("code `{n}` is not a number 0 to 255")))
}

fn numbers(l: &str, field: &str, s: &str) -> Result<Vec<f64>, ParseError> {
    s.split(',')
        .map(|v| {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(l, format!("{field} value `{v}` is not a number")))
        })
        .collect()
}

fn axes(l: &str, field: &str, s: &str) -> Result<Vec<f64>, ParseError> {
    let v = numbers(l, field, s)?;
    if !(2..=6).contains(&v.len()) {
        return Err(bad(l, format!("{field} has {} axes, not 2 to 6", v.len())));
    }
    Ok(v)
}

fn state(l: &str, s: &str) -> Result<MachineState, ParseError> {
    let (name, sub) = match s.split_once(':') {
        Some((n, c)) => (n, Some(c)),
        None => (s, None),
    };
    let sub_code = |max: u8| -> Result<u8, ParseError> {
        match sub {
            None => Ok(0),
            Some(c) => c
                .parse::<u8>()
                .ok()
                .filter(|v| *v <= max)
                .ok_or_else(|| bad(l, format!("state `{s}`: sub-state must be 0 to {max}"))),
        }
    };
    let no_sub = |st: MachineState| match sub {
        None => Ok(st),
        Some(_) => Err(bad(l, format!("state `{s}` takes no sub-state"))),
    };
    match name {
        "Idle" => no_sub(MachineState::Idle),
        "Run" => no_sub(MachineState::Run),
        "Jog" => no_sub(MachineState::Jog),
        "Alarm" => no_sub(MachineState::Alarm),
        "Check" => no_sub(MachineState::Check),
        "Home" => no_sub(MachineState::Home),
        "Sleep" => no_sub(MachineState::Sleep),
        "Hold" => sub_code(1).map(MachineState::Hold),
        "Door" => sub_code(3).map(MachineState::Door),
        _ => Err(bad(l, format!("unknown state `{s}`"))),
    }
}

fn pair_u16(l: &str, field: &str, s: &str) -> Result<(u16, u16), ParseError> {
    let mut it = s.split(',');
    let mut next = || {
        it.next()
            .and_then(|v| v.parse::<u16>().ok())
            .ok_or_else(|| bad(l, format!("{field} needs two whole numbers, got `{s}`")))
    };
    let r = (next()?, next()?);
    if it.next().is_some() {
        return Err(bad(
            l,
            format!("{field} needs two whole numbers, got `{s}`"),
        ));
    }
    Ok(r)
}

fn status(l: &str) -> Result<StatusReport, ParseError> {
    let body = l
        .strip_prefix('<')
        .and_then(|b| b.strip_suffix('>'))
        .ok_or_else(|| bad(l, "status report not closed by `>` (truncated?)"))?;
    if body.contains('<') || body.contains('>') {
        return Err(bad(l, "two status reports run together"));
    }
    let mut fields = body.split('|');
    let mut r = StatusReport {
        state: Some(state(l, fields.next().unwrap_or_default())?),
        ..StatusReport::default()
    };
    for f in fields {
        let (name, v) = f
            .split_once(':')
            .ok_or_else(|| bad(l, format!("field `{f}` has no `:`")))?;
        match name {
            "MPos" => r.mpos = Some(axes(l, name, v)?),
            "WPos" => r.wpos = Some(axes(l, name, v)?),
            "WCO" => r.wco = Some(axes(l, name, v)?),
            "Bf" => r.buffer = Some(pair_u16(l, name, v)?),
            "Ln" => {
                r.line_number = Some(
                    v.parse()
                        .map_err(|_| bad(l, format!("Ln `{v}` is not a line number")))?,
                )
            }
            "F" => {
                let n = numbers(l, name, v)?;
                if n.len() != 1 {
                    return Err(bad(l, "F takes one value"));
                }
                r.feed = Some(n[0]);
            }
            "FS" => {
                let n = numbers(l, name, v)?;
                if n.len() != 2 {
                    return Err(bad(l, "FS takes two values"));
                }
                r.feed = Some(n[0]);
                r.spindle = Some(n[1]);
            }
            "Pn" => {
                let mut p = Pins::default();
                for c in v.chars() {
                    let slot = match c {
                        'X' => &mut p.x,
                        'Y' => &mut p.y,
                        'Z' => &mut p.z,
                        'P' => &mut p.probe,
                        'D' => &mut p.door,
                        'H' => &mut p.hold,
                        'R' => &mut p.reset,
                        'S' => &mut p.start,
                        _ => return Err(bad(l, format!("unknown pin `{c}`"))),
                    };
                    *slot = true;
                }
                r.pins = Some(p);
            }
            "Ov" => {
                let n: Vec<u16> = v.split(',').filter_map(|x| x.parse().ok()).collect();
                let o: [u16; 3] = n
                    .try_into()
                    .map_err(|_| bad(l, format!("Ov needs three percentages, got `{v}`")))?;
                r.overrides = Some(o);
            }
            "A" => r.accessories = Some(v.to_owned()),
            _ => return Err(bad(l, format!("unknown field `{name}`"))),
        }
    }
    if r.mpos.is_some() && r.wpos.is_some() {
        return Err(bad(l, "both MPos and WPos"));
    }
    Ok(r)
}

fn feedback(l: &str) -> Result<Report, ParseError> {
    let body = l
        .strip_prefix('[')
        .and_then(|b| b.strip_suffix(']'))
        .ok_or_else(|| bad(l, "message not closed by `]` (truncated?)"))?;
    let (tag, v) = body
        .split_once(':')
        .ok_or_else(|| bad(l, "message without a `TAG:`"))?;
    let text = v.to_owned();
    Ok(match tag {
        "MSG" => Report::Message(text),
        "GC" => Report::ParserState(text),
        "HLP" => Report::Help(text),
        "VER" => Report::Version(text),
        "OPT" => Report::Options(text),
        "echo" => Report::Echo(text),
        "G54" | "G55" | "G56" | "G57" | "G58" | "G59" | "G28" | "G30" | "G92" | "TLO" => {
            Report::Parameter {
                name: tag.to_owned(),
                values: numbers(l, tag, v)?,
                success: None,
            }
        }
        "PRB" => {
            let (vals, ok) = v
                .rsplit_once(':')
                .ok_or_else(|| bad(l, "PRB without its success flag"))?;
            let success = match ok {
                "1" => true,
                "0" => false,
                _ => return Err(bad(l, format!("PRB success flag `{ok}` is not 0 or 1"))),
            };
            Report::Parameter {
                name: tag.to_owned(),
                values: numbers(l, tag, vals)?,
                success: Some(success),
            }
        }
        _ => return Err(bad(l, format!("unknown message `[{tag}:`"))),
    })
}

fn setting(l: &str, rest: &str) -> Result<Report, ParseError> {
    let (k, v) = rest
        .split_once('=')
        .ok_or_else(|| bad(l, "`$` line without `=`"))?;
    if let Some(n) = k.strip_prefix('N') {
        let number = n
            .parse::<u8>()
            .map_err(|_| bad(l, format!("start-up line number `{n}`")))?;
        return Ok(Report::StartupLine {
            number,
            line: v.to_owned(),
        });
    }
    let number = k
        .parse::<u16>()
        .map_err(|_| bad(l, format!("setting number `{k}` is not a number")))?;
    if v.is_empty() {
        return Err(bad(l, format!("setting ${number} has no value")));
    }
    Ok(Report::Setting {
        number,
        value: v.to_owned(),
    })
}

/// GRBL 1.1's `error:N` in words.
pub fn error_text(code: u8) -> &'static str {
    match code {
        1 => {
            "expected command letter: G-code words are a letter and a value, the letter was missing"
        }
        2 => "bad number format: a value word is missing or not a number",
        3 => "invalid statement: the `$` system command was not recognised",
        4 => "negative value where a positive one is required",
        5 => "setting disabled: homing is not enabled in the settings",
        6 => "minimum step pulse time must be at least 3 µs",
        7 => "EEPROM read failed: settings restored to defaults",
        8 => "`$` command only valid when idle",
        9 => "G-code locked out during an alarm or a jog",
        10 => "soft limits cannot be enabled without homing",
        11 => "line overflow: too many characters in the line",
        12 => "step rate above 30 kHz",
        13 => "safety door detected as opened",
        14 => "build info or start-up line longer than the EEPROM line",
        15 => "jog target exceeds machine travel",
        16 => "invalid jog command: `=` missing or a forbidden G-code",
        17 => "laser mode requires PWM output",
        20 => "unsupported or invalid G-code command",
        21 => "more than one G-code command from the same modal group",
        22 => "feed rate has not been set or is undefined",
        23 => "G-code command needs an integer value",
        24 => "two G-code commands both need the axis words",
        25 => "a G-code word is repeated in the block",
        26 => "no axis words found where the command needs them",
        27 => "line number out of range",
        28 => "a required value word is missing",
        29 => "work coordinate system not supported (G59.x)",
        30 => "G53 is only allowed with G0 and G1",
        31 => "axis words found where no command uses them",
        32 => "G2/G3 arcs need at least one in-plane axis word",
        33 => "motion target is invalid",
        34 => "arc radius is invalid",
        35 => "G2/G3 arcs need at least one in-plane offset word",
        36 => "unused value words found in the block",
        37 => "G43.1 tool length offset not assigned to the configured axis",
        38 => "tool number above the supported maximum",
        _ => "unknown error code",
    }
}

/// GRBL 1.1's `ALARM:N` in words.
pub fn alarm_text(code: u8) -> &'static str {
    match code {
        1 => "hard limit triggered; position lost, re-home",
        2 => "motion target exceeds machine travel (soft limit); position kept, unlock with $X",
        3 => "reset while in motion; position lost, re-home",
        4 => "probe fail: the probe was not in the expected initial state",
        5 => "probe fail: the probe did not make contact within the travel",
        6 => "homing fail: reset during the homing cycle",
        7 => "homing fail: safety door opened during the homing cycle",
        8 => "homing fail: pull-off did not clear the limit switch",
        9 => "homing fail: limit switch not found within the search distance",
        10 => "homing fail: second switch of a dual axis not found",
        _ => "unknown alarm code",
    }
}

#[cfg(test)]
#[path = "report_tests.rs"]
mod tests;
