//! Real files: a small scan written with the `mcap` crate's `Writer` in the daemon's
//! layout (a channel per stream on `/<stream>`, schemas from `descriptor_set_for`,
//! `convert` messages, the same metadata and attachments), read back by `ScanFile`.

#![allow(clippy::unwrap_used)]

use prost::Message;
use std::collections::{BTreeMap, HashMap};
use std::io::Cursor;
use std::path::Path;
use std::time::Duration;
use vinescan_protocol::capture::{
    AcousticFrame, ColorImage, DepthFrame, EnvReading, Extrinsics, Intrinsics, IrImage, Position,
};
use vinescan_protocol::convert::{self, CaptureContext};
use vinescan_protocol::decode::{AcousticRecord, DepthRecord};
use vinescan_protocol::plan::{Order, Phase, ScanPlan};
use vinescan_protocol::proto::foxglove;
use vinescan_protocol::schema::descriptor_set_for;
use vinescan_protocol::time::Timestamp;
use vinescan_protocol::topics::{self, frames, Stream, ALL_STREAMS};
use vinescan_protocol::waveform::{Chirp, Waveform};
use vinescan_recording::{ReadError, ScanFile};

const SCAN_ID: &str = "sim-2026-12-14T22:00:00.000Z";

fn plan() -> ScanPlan {
    ScanPlan {
        origin: Position::new(470.0, 500.0),
        nx: 3,
        ny: 2,
        step_x_mm: 20.0,
        step_y_mm: 50.0,
        order: Order::Serpentine,
        settle: Duration::from_millis(100),
        recordings_per_point: 2,
        depth_frames_per_point: 1,
        phases: vec![
            Phase {
                name: "static".into(),
                fan: false,
            },
            Phase {
                name: "agitated".into(),
                fan: true,
            },
        ],
    }
}

/// An MCAP file in memory, laid out like `daemon/src/recorder.rs` writes it.
struct FileWriter {
    w: mcap::Writer<Cursor<Vec<u8>>>,
    channels: HashMap<&'static str, u16>,
    seq: u32,
}

impl FileWriter {
    fn new() -> Self {
        Self::with(mcap::WriteOptions::new())
    }

    fn with(opts: mcap::WriteOptions) -> Self {
        let mut w = opts
            .compression(Some(mcap::Compression::Zstd))
            .chunk_size(Some(64 * 1024))
            .profile("")
            .create(Cursor::new(Vec::new()))
            .unwrap();
        let mut channels = HashMap::new();
        for s in ALL_STREAMS {
            let data = descriptor_set_for(s.schema).unwrap();
            let schema = w.add_schema(s.schema, "protobuf", &data).unwrap();
            let ch = w
                .add_channel(schema, &s.mcap_topic(), "protobuf", &BTreeMap::new())
                .unwrap();
            channels.insert(s.name, ch);
        }
        Self {
            w,
            channels,
            seq: 0,
        }
    }

    fn raw(&mut self, s: &Stream, t: Timestamp, data: &[u8]) {
        self.seq += 1;
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[s.name],
            sequence: self.seq,
            log_time: t.as_nanos(),
            publish_time: t.as_nanos(),
        };
        self.w.write_to_known_channel(&header, data).unwrap();
    }

    fn msg(&mut self, s: &Stream, t: Timestamp, m: &impl Message) {
        self.raw(s, t, &m.encode_to_vec());
    }

    fn meta(&mut self, name: &str, entries: &[(&str, String)]) {
        self.w
            .write_metadata(&mcap::records::Metadata {
                name: name.into(),
                metadata: entries
                    .iter()
                    .map(|(k, v)| (k.to_string(), v.clone()))
                    .collect(),
            })
            .unwrap();
    }

    fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) {
        self.w
            .attach(&mcap::Attachment {
                log_time: 1,
                create_time: 1,
                name: name.into(),
                media_type: media_type.into(),
                data: std::borrow::Cow::Borrowed(data),
            })
            .unwrap();
    }

    /// The `vinescan`, `scan_plan` and `devices` records and both attachments.
    fn header(&mut self, plan: &ScanPlan) {
        let json = serde_json::to_string_pretty(plan).unwrap();
        self.meta(
            "vinescan",
            &[
                ("version", "0.1.0".into()),
                ("scan_id", SCAN_ID.into()),
                ("rig", "sim".into()),
                ("schema_package", "vinescan.v1".into()),
            ],
        );
        self.meta(
            "scan_plan",
            &[
                ("json", json.clone()),
                ("points_per_phase", plan.points_per_phase().to_string()),
                ("phases", "static,agitated".into()),
            ],
        );
        self.meta("devices", &[("daq", r#"{"role":"daq"}"#.into())]);
        self.attach(
            "config.toml",
            "application/toml",
            b"[rig]\nname = \"sim\"\n",
        );
        self.attach("scan_plan.json", "application/json", json.as_bytes());
    }

    fn finish(mut self) -> Vec<u8> {
        self.w.finish().unwrap();
        self.w.into_inner().into_inner()
    }
}

/// What the scan wrote at one point, to compare with what is read back.
struct Expected {
    phase_index: u32,
    point_index: u32,
    reached: Position,
    env: EnvReading,
    recordings: Vec<AcousticRecord>,
    depth: DepthRecord,
}

fn fired() -> Waveform {
    Chirp::default().to_waveform(2, 10.0 / 32768.0)
}

fn depth_frame(at: Timestamp, seed: u16) -> DepthFrame {
    DepthFrame {
        acquired_at: at,
        intrinsics: Intrinsics::from_fov(4, 3, 87.0, 58.0),
        distortion: vinescan_protocol::capture::Distortion::None,
        depth: (0..12).map(|i| 900 + i * seed).collect(),
        depth_unit_mm: 1.0,
        confidence: (0..12).map(|i| (i * 20) as u8).collect(),
        color: Some(ColorImage {
            intrinsics: Intrinsics::from_fov(2, 2, 69.0, 42.0),
            distortion: vinescan_protocol::capture::Distortion::None,
            rgb: (0..12).map(|i| (i as u16 + seed) as u8).collect(),
        }),
        ir: Some(IrImage {
            width: 4,
            height: 3,
            mono16: (0..12).map(|i| i * 5000 + seed).collect(),
        }),
        depth_to_color: Extrinsics::IDENTITY,
    }
}

/// Writes the whole plan the way the engine does, returning what was written.
fn write_scan(f: &mut FileWriter, plan: &ScanPlan) -> Vec<Expected> {
    let mut t = 1_797_000_000_000_000_000u64;
    let mut tick = |dt: u64| {
        t += dt;
        Timestamp(t)
    };
    let start = tick(1);
    for tf in convert::static_transforms(start, [0.0, 0.0, 100.0], &Extrinsics::IDENTITY) {
        f.msg(&topics::TF_STATIC, start, &tf);
    }
    f.msg(
        &topics::EVENTS,
        start,
        &convert::log(
            start,
            foxglove::LogLevel::Info,
            "scan starting",
            "vinescan.engine",
        ),
    );
    let w = fired();
    let w_msg = convert::waveform(&w);
    let mut out = Vec::new();
    for (phase_index, phase) in plan.phases.iter().enumerate() {
        for point in plan.points() {
            let reached = Position::new(point.position.x_mm + 0.0125, point.position.y_mm);
            let at = tick(1_000_000);
            f.msg(
                &topics::GANTRY_POSE,
                at,
                &convert::gantry_pose(at, &reached),
            );
            let env = EnvReading {
                acquired_at: tick(100_000_000),
                temperature_c: 20.0 + f64::from(point.index) / 10.0,
                relative_humidity_pct: Some(55.0),
            };
            f.msg(
                &topics::ENV,
                env.acquired_at,
                &convert::env_reading(&env, "sim"),
            );
            let ctx = CaptureContext {
                scan_id: SCAN_ID.into(),
                phase: phase.name.clone(),
                phase_index: phase_index as u32,
                point,
                gantry_position: reached,
            };
            let frame = depth_frame(tick(1_000), point.index as u16 + 1);
            let ft = frame.acquired_at;
            f.msg(
                &topics::DEPTH_CAPTURE,
                ft,
                &convert::depth_capture(&frame, &ctx, 0),
            );
            f.msg(
                &topics::DEPTH_CALIBRATION,
                ft,
                &convert::camera_calibration(
                    ft,
                    frames::DEPTH_CAMERA,
                    &frame.intrinsics,
                    frame.distortion,
                ),
            );
            f.msg(&topics::DEPTH_IMAGE, ft, &convert::depth_image(&frame));
            f.msg(
                &topics::DEPTH_CONFIDENCE,
                ft,
                &convert::confidence_image(&frame),
            );
            let kc = frame.color.as_ref().unwrap().intrinsics;
            f.msg(
                &topics::COLOR_CALIBRATION,
                ft,
                &convert::camera_calibration(
                    ft,
                    frames::COLOR_CAMERA,
                    &kc,
                    vinescan_protocol::capture::Distortion::None,
                ),
            );
            f.msg(
                &topics::COLOR_IMAGE,
                ft,
                &convert::color_image(&frame).unwrap(),
            );
            f.msg(&topics::IR_IMAGE, ft, &convert::ir_image(&frame).unwrap());
            let mut recordings = Vec::new();
            for r in 0..plan.recordings_per_point {
                let a = AcousticFrame {
                    acquired_at: tick(20_000_000),
                    sample_rate_hz: 225_000.0,
                    channel_count: 3,
                    samples_per_channel: 4,
                    volts_per_count: 10.0 / 32768.0,
                    samples: (0..12)
                        .map(|i| i * 100 - r as i16 - point.index as i16)
                        .collect(),
                };
                let air = convert::Air {
                    temperature_c: env.temperature_c,
                    relative_humidity_pct: env.relative_humidity_pct,
                };
                let m = convert::acoustic_recording(&a, &ctx, r, air, &w_msg);
                f.msg(&topics::ACOUSTIC, a.acquired_at, &m);
                recordings.push(AcousticRecord {
                    frame: a,
                    context: ctx.clone(),
                    recording_index: r,
                    temperature_c: env.temperature_c,
                    relative_humidity_pct: env.relative_humidity_pct,
                    air_absorption_db_m: air.absorption_db_m(&w_msg),
                    waveform: w.clone(),
                });
            }
            let status = vinescan_protocol::proto::v1::ScanStatus {
                timestamp: Some(recordings[1].frame.acquired_at.to_proto()),
                scan_id: SCAN_ID.into(),
                ..Default::default()
            };
            f.msg(
                &topics::SCAN_STATUS,
                recordings[1].frame.acquired_at,
                &status,
            );
            out.push(Expected {
                phase_index: phase_index as u32,
                point_index: point.index,
                reached,
                env,
                recordings,
                depth: DepthRecord {
                    frame,
                    context: ctx,
                    frame_index: 0,
                },
            });
        }
    }
    out
}

fn finished_file() -> (Vec<u8>, Vec<Expected>) {
    let plan = plan();
    let mut f = FileWriter::new();
    f.header(&plan);
    let expected = write_scan(&mut f, &plan);
    f.meta(
        "scan_outcome",
        &[
            ("state", "finished".into()),
            ("message", format!("scan {SCAN_ID} finished: 12 points")),
        ],
    );
    (f.finish(), expected)
}

fn write_to(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn a_whole_scan_reads_back_point_by_point() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, expected) = finished_file();
    let path = write_to(dir.path(), "scan.mcap", &bytes);
    let scan = ScanFile::open(&path).unwrap();
    assert_eq!(scan.path(), path);
    assert_eq!(scan.scan_id(), SCAN_ID);
    assert_eq!(scan.plan(), Some(&plan()));
    assert_eq!(scan.vinescan()["rig"], "sim");
    assert_eq!(scan.scan_plan_metadata().unwrap()["points_per_phase"], "6");
    assert_eq!(scan.devices().unwrap()["daq"], r#"{"role":"daq"}"#);
    assert_eq!(scan.scan_outcome().unwrap()["state"], "finished");
    let cfg = scan.attachment("config.toml").unwrap();
    assert_eq!(cfg.media_type, "application/toml");
    assert!(cfg.data.starts_with(b"[rig]"));
    assert_eq!(
        scan.attachment_names().collect::<Vec<_>>(),
        ["config.toml", "scan_plan.json"]
    );

    let keys: Vec<_> = scan.point_keys().collect();
    let want: Vec<_> = expected
        .iter()
        .map(|e| (e.phase_index, e.point_index))
        .collect();
    assert_eq!(keys, want);
    assert_eq!(keys.len(), 12);
    for e in &expected {
        let p = scan.point(e.phase_index, e.point_index).unwrap();
        assert_eq!(p.recordings, e.recordings);
        assert_eq!(p.depth_frames, vec![e.depth.clone()]);
        assert_eq!(p.env.as_ref(), Some(&e.env));
        let pose = p.pose.unwrap();
        assert!(pose.position.distance_to(&e.reached) < 1e-9);
        assert_eq!(p.context, e.recordings[0].context);
        // The planned target, not the reported position.
        assert_eq!(
            p.context.point.position,
            plan().point(e.point_index).unwrap().position
        );
    }
    assert!(scan.point(2, 0).is_none());
    assert_eq!(scan.recordings().count(), 24);
    assert_eq!(scan.count(&topics::ACOUSTIC), 24);
    assert_eq!(scan.count(&topics::GANTRY_POSE), 12);
    assert_eq!(scan.count(&topics::COLOR_IMAGE), 12);
    assert_eq!(scan.count(&topics::IR_IMAGE), 12);
    assert_eq!(scan.count(&topics::TF_STATIC), 3);
    assert_eq!(scan.topic_counts()["/depth/image"], 12);
    assert_eq!(scan.message_count(), 3 + 1 + 12 * (1 + 1 + 7 + 2 + 1));
    assert_eq!(scan.events().len(), 1);
    assert_eq!(scan.events()[0].message, "scan starting");
}

#[test]
fn a_truncated_file_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, _) = finished_file();
    let path = write_to(dir.path(), "cut.mcap", &bytes[..bytes.len() / 2]);
    let e = ScanFile::open(&path).unwrap_err();
    assert!(matches!(e, ReadError::Truncated { .. }), "{e:?}");
    let text = e.to_string();
    assert!(text.starts_with(&path.display().to_string()), "{text}");
    assert!(text.contains("truncated or unfinished MCAP file"), "{text}");
    // Cut just before the final magic too.
    let e = ScanFile::from_bytes("cut.mcap", &bytes[..bytes.len() - 1]).unwrap_err();
    assert!(matches!(e, ReadError::Truncated { .. }), "{e:?}");
}

#[test]
fn other_files_are_named_and_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_to(dir.path(), "notes.txt", b"not a recording at all");
    let e = ScanFile::open(&path).unwrap_err();
    assert!(matches!(e, ReadError::NotMcap { .. }), "{e:?}");
    assert!(e.to_string().contains("notes.txt: not an MCAP file"), "{e}");
    let e = ScanFile::open(dir.path().join("missing.mcap")).unwrap_err();
    assert!(matches!(e, ReadError::Io { .. }), "{e:?}");
    assert!(e.to_string().contains("missing.mcap: cannot read"), "{e}");
    assert!(matches!(
        ScanFile::from_bytes("empty.mcap", b"").unwrap_err(),
        ReadError::NotMcap { .. }
    ));

    // A valid MCAP file without the `vinescan` record.
    let mut f = FileWriter::new();
    f.msg(
        &topics::EVENTS,
        Timestamp(1),
        &convert::log(Timestamp(1), foxglove::LogLevel::Info, "hi", "x"),
    );
    let e = ScanFile::from_bytes("other.mcap", &f.finish()).unwrap_err();
    assert_eq!(
        e.to_string(),
        "other.mcap: not a vinescan recording: no `vinescan` metadata record"
    );
}

#[test]
fn a_file_without_summary_is_refused() {
    let mut f = FileWriter::with(
        mcap::WriteOptions::new()
            .emit_summary_records(false)
            .emit_summary_offsets(false)
            .emit_statistics(false)
            .emit_chunk_indexes(false)
            .emit_attachment_indexes(false)
            .emit_metadata_indexes(false),
    );
    f.header(&plan());
    let e = ScanFile::from_bytes("bare.mcap", &f.finish()).unwrap_err();
    assert!(
        matches!(
            e,
            ReadError::NoSummary { .. } | ReadError::NotVinescan { .. }
        ),
        "{e:?}"
    );
}

#[test]
fn an_undecodable_message_names_its_topic_and_log_time() {
    let plan = plan();
    let mut f = FileWriter::new();
    f.header(&plan);
    write_scan(&mut f, &plan);
    f.raw(
        &topics::ACOUSTIC,
        Timestamp(1_797_000_100_000_000_000),
        &[0x0a, 0xff],
    );
    let e = ScanFile::from_bytes("bad.mcap", &f.finish()).unwrap_err();
    match &e {
        ReadError::Message {
            topic, log_time, ..
        } => {
            assert_eq!(topic, "/acoustic");
            assert_eq!(*log_time, 1_797_000_100_000_000_000);
        }
        other => panic!("{other:?}"),
    }
    let text = e.to_string();
    assert!(
        text.starts_with(
            "bad.mcap: undecodable message at log time 1797000100000000000 ns \
             (2026-12-11T14:41:40"
        ),
        "{text}"
    );
    assert!(
        text.contains("on topic /acoustic: vinescan.v1.AcousticRecording"),
        "{text}"
    );

    // A well-formed message with an odd sample byte count.
    let mut f = FileWriter::new();
    f.header(&plan);
    let mut m = convert::acoustic_recording(
        &AcousticFrame {
            acquired_at: Timestamp(5),
            sample_rate_hz: 225_000.0,
            channel_count: 1,
            samples_per_channel: 1,
            volts_per_count: 1.0,
            samples: vec![7],
        },
        &CaptureContext {
            scan_id: SCAN_ID.into(),
            phase: "static".into(),
            phase_index: 0,
            point: plan.point(0).unwrap(),
            gantry_position: Position::new(470.0, 500.0),
        },
        0,
        convert::Air {
            temperature_c: 20.0,
            relative_humidity_pct: None,
        },
        &convert::waveform(&fired()),
    );
    m.samples = vec![1u8, 2, 3].into();
    f.msg(&topics::ACOUSTIC, Timestamp(5), &m);
    let e = ScanFile::from_bytes("odd.mcap", &f.finish()).unwrap_err();
    assert!(
        e.to_string()
            .contains("AcousticRecording.samples: expected an even number of bytes"),
        "{e}"
    );
}

#[test]
fn a_depth_capture_without_its_image_is_inconsistent() {
    let plan = plan();
    let mut f = FileWriter::new();
    f.header(&plan);
    let frame = depth_frame(Timestamp(77), 1);
    let ctx = CaptureContext {
        scan_id: SCAN_ID.into(),
        phase: "static".into(),
        phase_index: 0,
        point: plan.point(0).unwrap(),
        gantry_position: Position::new(470.0, 500.0),
    };
    f.msg(
        &topics::DEPTH_CAPTURE,
        Timestamp(77),
        &convert::depth_capture(&frame, &ctx, 0),
    );
    f.msg(
        &topics::DEPTH_CALIBRATION,
        Timestamp(77),
        &convert::camera_calibration(
            Timestamp(77),
            frames::DEPTH_CAMERA,
            &frame.intrinsics,
            frame.distortion,
        ),
    );
    f.msg(
        &topics::DEPTH_CONFIDENCE,
        Timestamp(77),
        &convert::confidence_image(&frame),
    );
    let e = ScanFile::from_bytes("nodepth.mcap", &f.finish()).unwrap_err();
    assert!(matches!(e, ReadError::Inconsistent { .. }), "{e:?}");
    assert!(e.to_string().contains("without its /depth/image"), "{e}");
}

#[test]
fn a_vinescan_topic_with_a_foreign_schema_is_refused() {
    let mut w = mcap::WriteOptions::new()
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let schema = w.add_schema("sensor_msgs/Image", "ros2msg", b"").unwrap();
    let ch = w
        .add_channel(schema, "/depth/image", "cdr", &BTreeMap::new())
        .unwrap();
    w.write_metadata(&mcap::records::Metadata {
        name: "vinescan".into(),
        metadata: BTreeMap::from([
            ("scan_id".to_string(), "x".to_string()),
            ("schema_package".to_string(), "vinescan.v1".to_string()),
        ]),
    })
    .unwrap();
    w.write_to_known_channel(
        &mcap::records::MessageHeader {
            channel_id: ch,
            sequence: 1,
            log_time: 1,
            publish_time: 1,
        },
        b"x",
    )
    .unwrap();
    w.finish().unwrap();
    let bytes = w.into_inner().into_inner();
    let e = ScanFile::from_bytes("ros.mcap", &bytes).unwrap_err();
    assert!(matches!(e, ReadError::NotVinescan { .. }), "{e:?}");
    assert!(
        e.to_string().contains("topic /depth/image has schema"),
        "{e}"
    );
}

#[test]
fn the_stream_yields_each_point_once_with_the_recordings_scanfile_reads() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, expected) = finished_file();
    let path = write_to(dir.path(), "scan.mcap", &bytes);
    let mut s = vinescan_recording::ScanStream::open(&path).unwrap();
    assert_eq!(s.path(), path);
    assert_eq!(s.scan_id(), SCAN_ID);
    assert_eq!(s.plan(), Some(&plan()));
    assert_eq!(s.scan_plan_metadata().unwrap()["points_per_phase"], "6");
    let points: Vec<_> = s.points().collect::<Result<_, _>>().unwrap();
    assert_eq!(points.len(), expected.len());
    for (p, e) in points.iter().zip(&expected) {
        assert_eq!(
            (p.phase_index, p.point_index),
            (e.phase_index, e.point_index)
        );
        assert_eq!(p.recordings, e.recordings);
        assert_eq!(p.context, e.recordings[0].context);
    }
    // Each call reads the data section again from its start.
    assert_eq!(s.points().count(), expected.len());
}

#[test]
fn the_stream_refuses_what_scanfile_refuses_and_names_a_bad_recording() {
    let dir = tempfile::tempdir().unwrap();
    let (bytes, _) = finished_file();
    let cut = write_to(dir.path(), "cut.mcap", &bytes[..bytes.len() / 2]);
    let e = vinescan_recording::ScanStream::open(&cut).unwrap_err();
    assert!(matches!(e, ReadError::Truncated { .. }), "{e:?}");
    let other = write_to(dir.path(), "notes.txt", b"not a recording at all");
    let e = vinescan_recording::ScanStream::open(&other).unwrap_err();
    assert!(matches!(e, ReadError::NotMcap { .. }), "{e:?}");
    let e = vinescan_recording::ScanStream::open(dir.path().join("missing.mcap")).unwrap_err();
    assert!(matches!(e, ReadError::Io { .. }), "{e:?}");

    let plan = plan();
    let mut f = FileWriter::new();
    f.header(&plan);
    write_scan(&mut f, &plan);
    f.raw(
        &topics::ACOUSTIC,
        Timestamp(1_797_000_100_000_000_000),
        &[0x0a, 0xff],
    );
    let bad = write_to(dir.path(), "bad.mcap", &f.finish());
    let mut s = vinescan_recording::ScanStream::open(&bad).unwrap();
    let results: Vec<_> = s.points().collect();
    let last = results.last().unwrap();
    match last {
        Err(ReadError::Message {
            topic, log_time, ..
        }) => {
            assert_eq!(topic, "/acoustic");
            assert_eq!(*log_time, 1_797_000_100_000_000_000);
        }
        other => panic!("{other:?}"),
    }
    // The points before the bad message were handed out first.
    assert_eq!(results.iter().filter(|r| r.is_ok()).count(), 11);
}
