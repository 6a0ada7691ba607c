//! The files of one scan read as one: the original recording and the parts that
//! `vinescan scan --resume` added to it.
//!
//! **Parts.** A resumed scan continues into a new file, `<scan_id>.part<N>.mcap`, with
//! the same scan id and plan; its `vinescan` metadata says `part = N` and
//! `resumes = <the previous part's file name>`. The original file has no `part` key and
//! is part 1. A set is consistent when every file has the same scan id and plan, the
//! parts are numbered 1..=N with none missing or repeated, and each part `k > 1`
//! resumes part `k − 1`'s file name.
//!
//! **Complete points.** A point is complete in a file when the file holds its end mark
//! (the `/scan/status` after its captures that raises `points_done`, see
//! [`mod@crate::recover`]) *and* every capture the plan asks for: recordings
//! `0..recordings_per_point` and, when the rig had a camera (a `camera` entry in the
//! `devices` metadata), depth frames `0..depth_frames_per_point`. The mark alone is not
//! trusted: the counts are checked against the plan.
//!
//! **Each point taken once (the rule).** A point complete in an earlier part is final:
//! later parts never record it again (the resume skips it), and if one did, its copy
//! would be ignored. A point that is incomplete in an earlier part (a scan aborted or
//! killed during it) is taken from the first part that completed it; the earlier,
//! partial data is ignored. A point that no part completed is taken from the last part
//! that holds any of its captures, so that the offline commands still see (and report)
//! what is there. So every point of the plan has at most one *owner* part, and the
//! readers of a set ([`ScanSet::points`], [`ScanSet::owns_depth`]) yield only the
//! owner's captures.
//!
//! Opening a set reads each file once (a census of every point's captures, memory for
//! one chunk); [`ScanSet::points`] then streams the owned acoustic recordings as
//! [`crate::ScanStream`] does.

use crate::error::ReadError;
use crate::stream::{Points, ScanStream, StreamedPoint};
use crate::{DEVICES_METADATA, VINESCAN_METADATA};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use vinescan_protocol::decode;
use vinescan_protocol::plan::ScanPlan;
use vinescan_protocol::proto::v1;
use vinescan_protocol::topics;

/// `vinescan` metadata key: the part number of a resumed scan's file (absent: 1).
pub const PART_KEY: &str = "part";
/// `vinescan` metadata key: the file name of the part a file resumes.
pub const RESUMES_KEY: &str = "resumes";
/// The most parts a scan may have.
pub const MAX_PARTS: u32 = 1000;

/// A point of the plan: `(phase_index, point_index)`.
pub type PointKey = (u32, u32);

/// Why a set of files is not one scan.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SetError {
    /// A file of the set could not be read.
    #[error("{0}")]
    Read(#[from] ReadError),
    /// Nothing to read.
    #[error("{what}: no `.mcap` file to read")]
    Empty {
        /// The directory or argument list.
        what: String,
    },
    /// A directory could not be listed.
    #[error("{}: cannot list the directory: {error}", .path.display())]
    Dir {
        /// The directory.
        path: PathBuf,
        /// What the OS said.
        error: std::io::Error,
    },
    /// A crash's `.mcap.part`: it has to be recovered first.
    #[error(
        "{}: an unfinished recording (a crash's `.part`); run `vinescan recover {}` first \
         and use the recovered `.mcap`",
        .path.display(), .path.display()
    )]
    Unfinished {
        /// The `.part` file.
        path: PathBuf,
    },
    /// Two files of different scans.
    #[error(
        "{} is of scan `{first_id}` but {} is of scan `{other_id}`: give the files of one \
         scan only",
        .first.display(), .other.display()
    )]
    MixedScans {
        /// A file.
        first: PathBuf,
        /// Its scan id.
        first_id: String,
        /// A file of another scan.
        other: PathBuf,
        /// That scan's id.
        other_id: String,
    },
    /// Two files with the same part number.
    #[error(
        "{} and {} are both part {part} of scan `{scan_id}`",
        .first.display(), .other.display()
    )]
    DuplicatePart {
        /// Scan id.
        scan_id: String,
        /// The part number.
        part: u32,
        /// A file.
        first: PathBuf,
        /// Another with the same number.
        other: PathBuf,
    },
    /// A part is missing.
    #[error("scan `{scan_id}`: part {part} is missing ({reason})")]
    MissingPart {
        /// Scan id.
        scan_id: String,
        /// The missing part's number.
        part: u32,
        /// Which file needs it and what it is called.
        reason: String,
    },
    /// A part's metadata that does not fit the others.
    #[error("{}: {reason}", .path.display())]
    Inconsistent {
        /// The file.
        path: PathBuf,
        /// What does not fit.
        reason: String,
    },
}

/// What one file holds of each point.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PointCensus {
    /// Recording indices found.
    pub recordings: BTreeSet<u32>,
    /// Depth frame indices found.
    pub depth_frames: BTreeSet<u32>,
    /// Whether the point's end mark is in the file.
    pub marked: bool,
}

/// One file of a set.
#[derive(Debug)]
pub struct SetPart {
    /// Its part number (1 for the original recording).
    pub number: u32,
    /// The file name of the part it resumes, if it is a resumed part.
    pub resumes: Option<String>,
    /// What it holds of each point that has any capture in it.
    pub points: BTreeMap<PointKey, PointCensus>,
    /// Depth captures: log time → point.
    depth_times: BTreeMap<u64, PointKey>,
    stream: ScanStream,
}

impl SetPart {
    /// The file.
    pub fn path(&self) -> &Path {
        self.stream.path()
    }

    /// Its file name, as a later part's `resumes` names it.
    pub fn file_name(&self) -> String {
        file_name(self.stream.path())
    }

    /// The open file, for its metadata and attachments.
    pub fn stream(&mut self) -> &mut ScanStream {
        &mut self.stream
    }

    /// Acoustic recordings in the file.
    pub fn recordings(&self) -> u64 {
        self.points
            .values()
            .map(|p| p.recordings.len() as u64)
            .sum()
    }
}

/// The files of one scan, read as one (see the module docs).
#[derive(Debug)]
pub struct ScanSet {
    scan_id: String,
    plan: ScanPlan,
    frames_per_point: u32,
    parts: Vec<SetPart>,
    owners: BTreeMap<PointKey, usize>,
    complete: BTreeMap<PointKey, usize>,
}

fn file_name(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn is_unfinished(path: &Path) -> bool {
    file_name(path).ends_with(".part")
}

impl ScanSet {
    /// Opens the files of one scan: each argument a `.mcap` file or a directory, whose
    /// `.mcap` files are all taken (a `.mcap.part` in it is an error, recover it first,
    /// unless the `.mcap` that `vinescan recover` makes of it is there too).
    pub fn open(args: &[PathBuf]) -> Result<ScanSet, SetError> {
        let mut files = Vec::new();
        for a in args {
            if a.is_dir() {
                let rd = std::fs::read_dir(a).map_err(|error| SetError::Dir {
                    path: a.clone(),
                    error,
                })?;
                let mut found = Vec::new();
                for e in rd {
                    let p = e
                        .map_err(|error| SetError::Dir {
                            path: a.clone(),
                            error,
                        })?
                        .path();
                    let name = file_name(&p);
                    if let Some(stem) = name.strip_suffix(".part") {
                        // Superseded once `vinescan recover` has written its `.mcap`.
                        if stem.ends_with(".mcap") && a.join(stem).is_file() {
                            continue;
                        }
                        return Err(SetError::Unfinished { path: p });
                    }
                    if name.ends_with(".mcap") && p.is_file() {
                        found.push(p);
                    }
                }
                if found.is_empty() {
                    return Err(SetError::Empty {
                        what: a.display().to_string(),
                    });
                }
                found.sort();
                files.extend(found);
            } else {
                files.push(a.clone());
            }
        }
        if files.is_empty() {
            return Err(SetError::Empty {
                what: "the arguments".into(),
            });
        }
        let mut streams = Vec::new();
        for f in &files {
            if is_unfinished(f) {
                return Err(SetError::Unfinished { path: f.clone() });
            }
            if streams.iter().any(|s: &ScanStream| s.path() == f.as_path()) {
                continue;
            }
            streams.push(ScanStream::open(f)?);
        }
        Self::from_streams(streams)
    }

    /// Opens `file` and every part it resumes, found by name next to it: the scan as far
    /// as `file` goes (for `vinescan scan --resume`).
    pub fn chain(file: &Path) -> Result<ScanSet, SetError> {
        if is_unfinished(file) {
            return Err(SetError::Unfinished {
                path: file.to_owned(),
            });
        }
        let dir = file.parent().unwrap_or(Path::new(".")).to_owned();
        let mut streams = vec![ScanStream::open(file)?];
        loop {
            let last = &streams[streams.len() - 1];
            let (number, resumes) = part_of(last)?;
            let Some(prev) = resumes else {
                if number != 1 {
                    return Err(SetError::Inconsistent {
                        path: last.path().to_owned(),
                        reason: format!("part {number} names no part it resumes"),
                    });
                }
                break;
            };
            if streams.len() as u32 > MAX_PARTS {
                return Err(SetError::Inconsistent {
                    path: file.to_owned(),
                    reason: format!("more than {MAX_PARTS} parts"),
                });
            }
            let path = dir.join(&prev);
            if !path.exists() {
                return Err(SetError::MissingPart {
                    scan_id: last.scan_id().to_owned(),
                    part: number.saturating_sub(1),
                    reason: format!(
                        "{} resumes {prev}, which is not in {}",
                        last.path().display(),
                        dir.display()
                    ),
                });
            }
            streams.push(ScanStream::open(&path)?);
        }
        streams.reverse();
        Self::from_streams(streams)
    }

    fn from_streams(streams: Vec<ScanStream>) -> Result<ScanSet, SetError> {
        let first = &streams[0];
        let scan_id = first.scan_id().to_owned();
        let plan = first
            .plan()
            .cloned()
            .ok_or_else(|| SetError::Inconsistent {
                path: first.path().to_owned(),
                reason: "no scan plan in its `scan_plan` metadata".into(),
            })?;
        let mut numbered: BTreeMap<u32, (ScanStream, Option<String>)> = BTreeMap::new();
        for s in streams {
            if s.scan_id() != scan_id {
                return Err(SetError::MixedScans {
                    first: numbered
                        .values()
                        .next()
                        .map_or(PathBuf::new(), |(f, _)| f.path().to_owned()),
                    first_id: scan_id,
                    other: s.path().to_owned(),
                    other_id: s.scan_id().to_owned(),
                });
            }
            if s.plan() != Some(&plan) {
                return Err(SetError::Inconsistent {
                    path: s.path().to_owned(),
                    reason: format!(
                        "its scan plan differs from the other parts' of scan `{scan_id}`"
                    ),
                });
            }
            let (number, resumes) = part_of(&s)?;
            if let Some((other, _)) = numbered.get(&number) {
                return Err(SetError::DuplicatePart {
                    scan_id,
                    part: number,
                    first: other.path().to_owned(),
                    other: s.path().to_owned(),
                });
            }
            numbered.insert(number, (s, resumes));
        }
        let mut parts: Vec<SetPart> = Vec::new();
        for (expected, (number, (stream, resumes))) in (1u32..).zip(numbered) {
            if number != expected {
                return Err(SetError::MissingPart {
                    scan_id,
                    part: expected,
                    reason: format!(
                        "{} is part {number}; give every part from 1 on",
                        stream.path().display()
                    ),
                });
            }
            if let Some(prev) = parts.last() {
                let want = prev.file_name();
                if resumes.as_deref() != Some(want.as_str()) {
                    return Err(SetError::Inconsistent {
                        path: stream.path().to_owned(),
                        reason: format!(
                            "part {number} resumes {:?}, but part {} is {want}",
                            resumes.unwrap_or_default(),
                            prev.number
                        ),
                    });
                }
            }
            parts.push(SetPart {
                number,
                resumes,
                points: BTreeMap::new(),
                depth_times: BTreeMap::new(),
                stream,
            });
        }
        let frames_per_point = match parts[0].stream.metadata(DEVICES_METADATA) {
            Some(d) if d.contains_key("camera") => plan.depth_frames_per_point,
            _ => 0,
        };
        for p in &mut parts {
            census(p, &plan)?;
        }
        let mut set = ScanSet {
            scan_id,
            plan,
            frames_per_point,
            parts,
            owners: BTreeMap::new(),
            complete: BTreeMap::new(),
        };
        set.assign_owners();
        Ok(set)
    }

    /// The owner of each point: the first part that completed it, else the last part
    /// with any of its captures.
    fn assign_owners(&mut self) {
        let mut complete = BTreeMap::new();
        let mut owners = BTreeMap::new();
        for (phase, _) in self.plan.phases.iter().enumerate() {
            for sp in self.plan.points() {
                let key = (phase as u32, sp.index);
                let done = self
                    .parts
                    .iter()
                    .position(|p| p.points.get(&key).is_some_and(|c| self.is_complete(c)));
                if let Some(i) = done {
                    complete.insert(key, i);
                    owners.insert(key, i);
                } else if let Some(i) = self.parts.iter().rposition(|p| p.points.contains_key(&key))
                {
                    owners.insert(key, i);
                }
            }
        }
        self.complete = complete;
        self.owners = owners;
    }

    fn is_complete(&self, c: &PointCensus) -> bool {
        let r = self.plan.recordings_per_point;
        c.marked
            && c.recordings.len() as u32 == r
            && c.recordings.iter().all(|&i| i < r)
            && c.depth_frames.len() as u32 == self.frames_per_point
            && c.depth_frames.iter().all(|&i| i < self.frames_per_point)
    }

    /// The scan id.
    pub fn scan_id(&self) -> &str {
        &self.scan_id
    }

    /// The plan (the same in every part).
    pub fn plan(&self) -> &ScanPlan {
        &self.plan
    }

    /// Depth frames a complete point has: the plan's, or 0 for a rig without camera.
    pub fn depth_frames_per_point(&self) -> u32 {
        self.frames_per_point
    }

    /// The parts, by number.
    pub fn parts(&self) -> &[SetPart] {
        &self.parts
    }

    /// The parts, by number, to read their metadata and attachments.
    pub fn parts_mut(&mut self) -> &mut [SetPart] {
        &mut self.parts
    }

    /// The last part.
    pub fn last(&self) -> &SetPart {
        &self.parts[self.parts.len() - 1]
    }

    /// The number the next part of this scan gets.
    pub fn next_part(&self) -> u32 {
        self.last().number + 1
    }

    /// Every complete point, with the index of the part that completed it first.
    pub fn complete_points(&self) -> &BTreeMap<PointKey, usize> {
        &self.complete
    }

    /// Whether every point of the plan is complete in some part.
    pub fn is_scan_complete(&self) -> bool {
        self.complete.len() as u64 == self.plan.total_points()
    }

    /// The index of the part whose captures of `key` count, if any part has some.
    pub fn owner(&self, key: PointKey) -> Option<usize> {
        self.owners.get(&key).copied()
    }

    /// Whether the depth capture at `log_time` in part `part` counts (its point's owner
    /// is that part); false for a log time that is not a depth capture of the part.
    pub fn owns_depth(&self, part: usize, log_time: u64) -> bool {
        self.parts
            .get(part)
            .and_then(|p| p.depth_times.get(&log_time))
            .is_some_and(|&key| self.owner(key) == Some(part))
    }

    /// The acoustic recordings point by point, part after part in file order, each point
    /// from its owner part only (see the module docs).
    pub fn points(&mut self) -> SetPoints<'_> {
        SetPoints {
            owners: &self.owners,
            rest: self.parts.iter_mut().enumerate(),
            current: None,
        }
    }
}

/// The iterator of [`ScanSet::points`].
pub struct SetPoints<'a> {
    owners: &'a BTreeMap<PointKey, usize>,
    rest: std::iter::Enumerate<std::slice::IterMut<'a, SetPart>>,
    current: Option<(usize, Points<'a>)>,
}

impl std::fmt::Debug for SetPoints<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SetPoints")
            .field("part", &self.current.as_ref().map(|c| c.0))
            .finish()
    }
}

impl Iterator for SetPoints<'_> {
    type Item = Result<StreamedPoint, ReadError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if self.current.is_none() {
                let (i, part) = self.rest.next()?;
                self.current = Some((i, part.stream.points()));
            }
            let (i, points) = self.current.as_mut()?;
            match points.next() {
                None => self.current = None,
                Some(Err(e)) => {
                    self.current = None;
                    // A read error ends the set's stream.
                    for _ in self.rest.by_ref() {}
                    return Some(Err(e));
                }
                Some(Ok(p)) => {
                    if self.owners.get(&(p.phase_index, p.point_index)) == Some(i) {
                        return Some(Ok(p));
                    }
                }
            }
        }
    }
}

/// The part number and the resumed file name of a file, from its `vinescan` metadata.
fn part_of(s: &ScanStream) -> Result<(u32, Option<String>), SetError> {
    let bad = |reason: String| SetError::Inconsistent {
        path: s.path().to_owned(),
        reason,
    };
    let v = s.metadata(VINESCAN_METADATA);
    let number = match v.and_then(|m| m.get(PART_KEY)) {
        None => 1,
        Some(n) => match n.parse::<u32>() {
            Ok(n) if (2..=MAX_PARTS).contains(&n) => n,
            _ => {
                return Err(bad(format!(
                    "`{PART_KEY}` in `{VINESCAN_METADATA}` is {n:?}, not a part number 2 to {MAX_PARTS}"
                )))
            }
        },
    };
    let resumes = v.and_then(|m| m.get(RESUMES_KEY)).cloned();
    match (number, &resumes) {
        (1, Some(r)) => Err(bad(format!(
            "it resumes {r:?} but has no `{PART_KEY}` number"
        ))),
        (n, None) if n > 1 => Err(bad(format!("part {n} names no part it resumes"))),
        (_, Some(r)) if r.is_empty() || r.contains('/') => {
            Err(bad(format!("`{RESUMES_KEY}` is {r:?}, not a file name")))
        }
        _ => Ok((number, resumes)),
    }
}

/// Reads the part once and notes what it holds of each point.
fn census(part: &mut SetPart, plan: &ScanPlan) -> Result<(), ReadError> {
    let path = part.stream.path().to_owned();
    let scan_id = part.stream.scan_id().to_owned();
    let points = &mut part.points;
    let depth_times = &mut part.depth_times;
    let mut points_done = 0u32;
    let check = |topic: &str, log_time: u64, ctx: Result<_, decode::DecodeError>| {
        let ctx: vinescan_protocol::convert::CaptureContext =
            ctx.map_err(|error| ReadError::Message {
                path: path.clone(),
                topic: topic.to_owned(),
                log_time,
                error: Box::new(error),
            })?;
        if ctx.scan_id != scan_id {
            return Err(ReadError::Inconsistent {
                path: path.clone(),
                topic: topic.to_owned(),
                log_time,
                reason: format!(
                    "a capture of scan `{}` in the file of scan `{scan_id}`",
                    ctx.scan_id
                ),
            });
        }
        Ok((ctx.phase_index, ctx.point.index))
    };
    part.stream.each_message(|stream, log_time, data| {
        let Some(stream) = stream else {
            return Ok(());
        };
        let topic = stream.mcap_topic();
        let undecodable = |error| ReadError::Message {
            path: path.clone(),
            topic: topic.clone(),
            log_time,
            error: Box::new(error),
        };
        if stream == topics::ACOUSTIC {
            let m: v1::AcousticRecording =
                decode::protobuf(stream.schema, data).map_err(undecodable)?;
            let ctx = decode::capture_context(stream.schema, m.context.as_ref(), Some(plan));
            let key = check(&topic, log_time, ctx)?;
            points
                .entry(key)
                .or_default()
                .recordings
                .insert(m.recording_index);
        } else if stream == topics::DEPTH_CAPTURE {
            let m: v1::DepthCapture = decode::protobuf(stream.schema, data).map_err(undecodable)?;
            let ctx = decode::capture_context(stream.schema, m.context.as_ref(), Some(plan));
            let key = check(&topic, log_time, ctx)?;
            points
                .entry(key)
                .or_default()
                .depth_frames
                .insert(m.frame_index);
            depth_times.insert(log_time, key);
        } else if stream == topics::SCAN_STATUS {
            let m: v1::ScanStatus = decode::protobuf(stream.schema, data).map_err(undecodable)?;
            let raised = m.points_done > points_done;
            points_done = points_done.max(m.points_done);
            if let (true, Some(c)) = (raised, m.context.as_ref()) {
                // A mark for a point with no capture in this file marks nothing.
                if let Some(p) = points.get_mut(&(c.phase_index, c.point_index)) {
                    p.marked = true;
                }
            }
        }
        Ok(())
    })
}

/// Where an offline command gets a scan's acoustic recordings point by point: one file
/// ([`ScanStream`]) or the files of one scan ([`ScanSet`], each point from its owner).
pub trait PointSource {
    /// The plan.
    fn plan(&self) -> Option<&ScanPlan>;
    /// The scan id.
    fn scan_id(&self) -> &str;
    /// The files read, in order.
    fn paths(&self) -> Vec<PathBuf>;
    /// The points, in file order; each call starts over.
    fn points(&mut self) -> Box<dyn Iterator<Item = Result<StreamedPoint, ReadError>> + '_>;
}

impl PointSource for ScanStream {
    fn plan(&self) -> Option<&ScanPlan> {
        ScanStream::plan(self)
    }
    fn scan_id(&self) -> &str {
        ScanStream::scan_id(self)
    }
    fn paths(&self) -> Vec<PathBuf> {
        vec![self.path().to_owned()]
    }
    fn points(&mut self) -> Box<dyn Iterator<Item = Result<StreamedPoint, ReadError>> + '_> {
        Box::new(ScanStream::points(self))
    }
}

impl PointSource for ScanSet {
    fn plan(&self) -> Option<&ScanPlan> {
        Some(ScanSet::plan(self))
    }
    fn scan_id(&self) -> &str {
        ScanSet::scan_id(self)
    }
    fn paths(&self) -> Vec<PathBuf> {
        self.parts.iter().map(|p| p.path().to_owned()).collect()
    }
    fn points(&mut self) -> Box<dyn Iterator<Item = Result<StreamedPoint, ReadError>> + '_> {
        Box::new(ScanSet::points(self))
    }
}
