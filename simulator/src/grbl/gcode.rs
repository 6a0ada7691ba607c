//! Parser for the G-code subset the emulator takes: one cleaned line (upper case, no
//! spaces, no comments) into a [`Block`], or a GRBL status code.
//!
//! Supported: `G0 G1 G4 G10 G17 G20 G21 G53 G54`–`G59 G90 G91 G92 G92.1 G94`, `M3 M4 M5
//! M8 M9` (accepted, nothing spins), words `F L N P S T X Y`. Anything else is
//! `error:20`; `Z` (the gantry has no Z axis) too.

/// Distance of a motion or offset word: absolute or incremental.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Distance {
    /// G90.
    Absolute,
    /// G91.
    Incremental,
}

/// The non-modal command of a block (GRBL's group 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NonModal {
    /// G4 dwell.
    Dwell,
    /// G10 (L2/L20).
    SetCoord,
    /// G53 machine coordinates for this block.
    Absolute,
    /// G92 set offset.
    SetOffset,
    /// G92.1 clear offset.
    ClearOffset,
}

/// One parsed line.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Block {
    /// G0 (`Some(false)`) or G1 (`Some(true)`).
    pub motion: Option<bool>,
    /// Group 0 command.
    pub non_modal: Option<NonModal>,
    /// G20 (`Some(true)`, inches) or G21.
    pub inches: Option<bool>,
    /// G90/G91.
    pub distance: Option<Distance>,
    /// G54..G59 as 0..5.
    pub coord: Option<usize>,
    /// Spindle M3/M4/M5 and coolant M8/M9 (the last of each).
    pub spindle: Option<u8>,
    /// Coolant M8/M9.
    pub coolant: Option<u8>,
    /// Axis words.
    pub xy: [Option<f64>; 2],
    /// F word.
    pub f: Option<f64>,
    /// L word.
    pub l: Option<f64>,
    /// P word.
    pub p: Option<f64>,
    /// S word.
    pub s: Option<f64>,
    /// T word.
    pub t: Option<f64>,
}

/// Reads a GRBL number at `i` (sign, digits, one point); `None` = bad number format.
pub fn read_number(s: &[u8], i: &mut usize) -> Option<f64> {
    let start = *i;
    if matches!(s.get(*i), Some(b'-' | b'+')) {
        *i += 1;
    }
    let mut digits = 0;
    let mut point = false;
    while let Some(&c) = s.get(*i) {
        if c.is_ascii_digit() {
            digits += 1;
        } else if c == b'.' && !point {
            point = true;
        } else {
            break;
        }
        *i += 1;
    }
    if digits == 0 {
        return None;
    }
    std::str::from_utf8(&s[start..*i]).ok()?.parse().ok()
}

fn set<T>(slot: &mut Option<T>, v: T, code: u8) -> Result<(), u8> {
    if slot.is_some() {
        return Err(code);
    }
    *slot = Some(v);
    Ok(())
}

/// Parses a cleaned line (`jog` = a `$J=` line: only G20/G21/G53/G90/G91 and X Y F,
/// anything else `error:16`).
pub fn parse(line: &[u8], jog: bool) -> Result<Block, u8> {
    let mut b = Block::default();
    let mut i = 0;
    while i < line.len() {
        let letter = line[i];
        if !letter.is_ascii_uppercase() {
            return Err(1);
        }
        i += 1;
        let v = read_number(line, &mut i).ok_or(2u8)?;
        let int = v.trunc();
        let tenths = ((v - int) * 10.0).round();
        if jog && !matches!(letter, b'G' | b'X' | b'Y' | b'F') {
            return Err(16);
        }
        match letter {
            b'G' => {
                if jog && !(tenths == 0.0 && [20.0, 21.0, 53.0, 90.0, 91.0].contains(&int)) {
                    return Err(16);
                }
                match (int as i64, tenths as i64) {
                    (0, 0) | (1, 0) => set(&mut b.motion, int == 1.0, 21)?,
                    (4, 0) => set(&mut b.non_modal, NonModal::Dwell, 21)?,
                    (10, 0) => set(&mut b.non_modal, NonModal::SetCoord, 21)?,
                    (53, 0) => set(&mut b.non_modal, NonModal::Absolute, 21)?,
                    (92, 0) => set(&mut b.non_modal, NonModal::SetOffset, 21)?,
                    (92, 1) => set(&mut b.non_modal, NonModal::ClearOffset, 21)?,
                    (17, 0) | (94, 0) => {}
                    (20, 0) | (21, 0) => set(&mut b.inches, int == 20.0, 21)?,
                    (90, 0) => set(&mut b.distance, Distance::Absolute, 21)?,
                    (91, 0) => set(&mut b.distance, Distance::Incremental, 21)?,
                    (n @ 54..=59, 0) => set(&mut b.coord, (n - 54) as usize, 21)?,
                    _ => return Err(20),
                }
            }
            b'M' => match (int as i64, tenths as i64) {
                (n @ 3..=5, 0) => set(&mut b.spindle, n as u8, 21)?,
                (n @ (8 | 9), 0) => set(&mut b.coolant, n as u8, 21)?,
                _ => return Err(20),
            },
            b'X' => set(&mut b.xy[0], v, 25)?,
            b'Y' => set(&mut b.xy[1], v, 25)?,
            b'F' => set(&mut b.f, v, 25)?,
            b'L' => set(&mut b.l, v, 25)?,
            b'P' => set(&mut b.p, v, 25)?,
            b'S' => set(&mut b.s, v, 25)?,
            b'T' => set(&mut b.t, v, 25)?,
            b'N' => {
                if v.fract() != 0.0 || v < 0.0 {
                    return Err(27);
                }
            }
            _ => return Err(20),
        }
    }
    for v in [b.f, b.s, b.t, b.p].into_iter().flatten() {
        if v < 0.0 {
            return Err(4);
        }
    }
    if let Some(t) = b.t {
        if t.fract() != 0.0 {
            return Err(23);
        }
        if t > 255.0 {
            return Err(38);
        }
    }
    let axes = b.xy.iter().any(Option::is_some);
    match b.non_modal {
        Some(NonModal::Dwell) => {
            if b.p.is_none() {
                return Err(28);
            }
            if axes {
                return Err(31);
            }
        }
        Some(NonModal::SetCoord) => {
            let (Some(l), Some(p)) = (b.l, b.p) else {
                return Err(28);
            };
            if l.fract() != 0.0 || p.fract() != 0.0 {
                return Err(23);
            }
            if l != 2.0 && l != 20.0 {
                return Err(20);
            }
            if p > 6.0 {
                return Err(29);
            }
            if !axes {
                return Err(26);
            }
        }
        Some(NonModal::SetOffset) if !axes => return Err(26),
        Some(NonModal::Absolute) if b.motion.is_none() && !jog => {
            // G53 must come with G0/G1 on its line (GRBL takes the modal motion; this
            // emulator asks for it explicitly).
            return Err(30);
        }
        _ => {}
    }
    if b.non_modal != Some(NonModal::SetCoord) && b.l.is_some() {
        return Err(36);
    }
    if b.non_modal != Some(NonModal::SetCoord)
        && b.non_modal != Some(NonModal::Dwell)
        && b.p.is_some()
    {
        return Err(36);
    }
    if matches!(
        b.non_modal,
        Some(NonModal::SetCoord) | Some(NonModal::SetOffset)
    ) && b.motion.is_some()
    {
        return Err(24);
    }
    Ok(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str) -> Result<Block, u8> {
        parse(s.as_bytes(), false)
    }

    #[test]
    fn parses_the_subset() {
        let b = p("G1X10.5Y-3F600").expect("parses");
        assert_eq!(b.motion, Some(true));
        assert_eq!(b.xy, [Some(10.5), Some(-3.0)]);
        assert_eq!(b.f, Some(600.0));
        assert_eq!(
            p("G10L20P1X0Y0").expect("g10").non_modal,
            Some(NonModal::SetCoord)
        );
        assert_eq!(
            p("G92.1").expect("g92.1").non_modal,
            Some(NonModal::ClearOffset)
        );
        assert!(p("G21G90G54M5M9S0T0").is_ok());
    }

    #[test]
    fn error_codes() {
        assert_eq!(p("G2X1"), Err(20));
        assert_eq!(p("Z1"), Err(20));
        assert_eq!(p("M7"), Err(20));
        assert_eq!(p("G1X1.2.3"), Err(1));
        assert_eq!(p("GX"), Err(2));
        assert_eq!(p("1X"), Err(1));
        assert_eq!(p("G0G1"), Err(21));
        assert_eq!(p("X1X2"), Err(25));
        assert_eq!(p("G4"), Err(28));
        assert_eq!(p("G4P-1"), Err(4));
        assert_eq!(p("G10L2X0"), Err(28));
        assert_eq!(p("G10L3P1X0"), Err(20));
        assert_eq!(p("G10L2P7X0"), Err(29));
        assert_eq!(p("G53X0"), Err(30));
        assert_eq!(p("G92"), Err(26));
        assert_eq!(p("G0X1P1"), Err(36));
        assert_eq!(parse(b"G91X1M5", true), Err(16));
        assert_eq!(parse(b"G91X1S1", true), Err(16));
    }
}
