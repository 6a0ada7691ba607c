//! The processing sink: live per-point processing beside the recorder and the live
//! paths, on its own thread behind a bounded queue.
//!
//! The engine's recordings reach it through [`PointFeed`] as they are captured; when a
//! point's last recording is in ([`crate::sinks::Capture::PointDone`]), the point's
//! recordings go to the thread as one [`PointJob`] and the engine goes on. A
//! [`PointProcessor`] turns each job into its output there, so a slow computation never
//! holds up a device call. The queue is bounded (`queue_depth` points): if the
//! processor falls that far behind, the next `point_done` waits for room rather than
//! drop a point, because the scan's final volumes must cover every point. A processor
//! that fails or panics on a point is reported for that point; the others go on.
//!
//! A recording taken again at the same index (a retry after a fault) replaces the one
//! before it.
//!
//! What the processor makes for people as it goes — messages to record and publish, the
//! volumes so far for the status — it leaves in the sink's [`LiveOutput`]; the scan
//! records those messages at its next point end ([`PointFeed::take_messages`]) and
//! reads the progress whenever it reports status ([`PointFeed::progress`]).

use crate::sinks::{Encoded, Outbox};
use async_trait::async_trait;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use vinescan_protocol::capture::AcousticFrame;
use vinescan_protocol::convert::{Air, CaptureContext};
use vinescan_protocol::proto::v1;

/// Most points a processing queue holds.
pub const MAX_QUEUE_DEPTH: usize = vinescan_protocol::config::processing::MAX_LIVE_QUEUE_POINTS;

/// One point's recordings, as the processor gets them.
#[derive(Debug, Clone)]
pub struct PointJob {
    /// Where in the scan (phase, point, gantry position).
    pub ctx: CaptureContext,
    /// The point's recordings, by index from 0 (a missing index is absent).
    pub recordings: Vec<(u32, AcousticFrame)>,
    /// The air of the point's recordings (of the last one, they share the reading).
    pub air: Option<Air>,
}

/// Per-point work done on the processing thread.
pub trait PointProcessor: Send + 'static {
    /// What one point gives.
    type Output: Send + 'static;

    /// Processes one point; an error is that point's, in words.
    fn process(&mut self, job: &PointJob) -> Result<Self::Output, String>;

    /// After each point (processed or not): leaves what people should see of it in
    /// `out`. Does nothing unless the processor has something to show.
    fn publish(&mut self, job: &PointJob, result: &Result<Self::Output, String>, out: &LiveOutput) {
        let _ = (job, result, out);
    }
}

/// The processing's progress, as the status shows it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ProcessingProgress {
    /// The volumes over the points processed so far.
    pub volumes: Vec<v1::VolumeEstimate>,
    /// Points processed.
    pub processed: u32,
    /// Points that could not be processed.
    pub failed: u32,
}

/// What the processing thread hands back to the scan while it runs (module docs).
#[derive(Debug, Default)]
pub struct LiveOutput {
    messages: Outbox,
    volumes: Mutex<Vec<v1::VolumeEstimate>>,
    processed: AtomicU32,
    failed: AtomicU32,
}

impl LiveOutput {
    /// Leaves a message for the scan to record and publish.
    pub fn push(&self, m: Encoded) {
        self.messages.put([m]);
    }

    /// Replaces the volumes so far.
    pub fn set_volumes(&self, volumes: Vec<v1::VolumeEstimate>) {
        if let Ok(mut v) = self.volumes.lock() {
            *v = volumes;
        }
    }

    fn take_messages(&self) -> Vec<Encoded> {
        self.messages.take()
    }

    fn progress(&self) -> ProcessingProgress {
        ProcessingProgress {
            volumes: self.volumes.lock().map(|v| v.clone()).unwrap_or_default(),
            processed: self.processed.load(Ordering::Relaxed),
            failed: self.failed.load(Ordering::Relaxed),
        }
    }
}

/// What became of one point.
#[derive(Debug)]
pub struct PointOutcome<O> {
    /// Phase index.
    pub phase_index: u32,
    /// Point index in the phase.
    pub point_index: u32,
    /// Recordings it had.
    pub recordings: usize,
    /// The processor's output, or why there is none.
    pub result: Result<O, String>,
    /// Time the processor took.
    pub took: Duration,
}

/// Where the sinks hand the engine's recordings and point ends (object-safe, so the
/// sinks need not know the processor's output type).
#[async_trait]
pub trait PointFeed: Send + Sync {
    /// Keeps a copy of one recording of the current point.
    fn recording(&self, ctx: &CaptureContext, index: u32, frame: &AcousticFrame, air: Air);

    /// The point is complete: hands its recordings to the processing thread, waiting
    /// for room in the queue if the processor is `queue_depth` points behind.
    async fn point_done(&self, ctx: &CaptureContext);

    /// The messages the processor has left since the last call, in order.
    fn take_messages(&self) -> Vec<Encoded>;

    /// The processing's progress so far.
    fn progress(&self) -> ProcessingProgress;
}

/// The recordings of the point being captured.
#[derive(Default)]
struct Pending {
    key: Option<(u32, u32)>,
    recordings: BTreeMap<u32, AcousticFrame>,
    air: Option<Air>,
}

/// The processing sink of one scan (module docs).
pub struct ProcessingSink<O: Send + 'static> {
    jobs: Option<mpsc::Sender<PointJob>>,
    pending: Mutex<Pending>,
    out: Arc<LiveOutput>,
    thread: Option<std::thread::JoinHandle<Vec<PointOutcome<O>>>>,
}

impl<O: Send + 'static> std::fmt::Debug for ProcessingSink<O> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ProcessingSink").finish_non_exhaustive()
    }
}

impl<O: Send + 'static> ProcessingSink<O> {
    /// Starts the processing thread with `processor` and a queue of `queue_depth`
    /// points (1 to [`MAX_QUEUE_DEPTH`]; clamped).
    pub fn start<P>(mut processor: P, queue_depth: usize) -> std::io::Result<Self>
    where
        P: PointProcessor<Output = O>,
    {
        let (tx, mut rx) = mpsc::channel::<PointJob>(queue_depth.clamp(1, MAX_QUEUE_DEPTH));
        let live = Arc::new(LiveOutput::default());
        let shared = live.clone();
        let thread = std::thread::Builder::new()
            .name("processing".into())
            .spawn(move || {
                let mut out = Vec::new();
                while let Some(job) = rx.blocking_recv() {
                    let started = Instant::now();
                    let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        let r = processor.process(&job);
                        processor.publish(&job, &r, &shared);
                        r
                    }))
                    .unwrap_or_else(|p| {
                        Err(format!(
                            "the processor panicked: {}",
                            vinescan_drivers::panic_message(p.as_ref())
                        ))
                    });
                    let counter = if result.is_ok() {
                        &shared.processed
                    } else {
                        &shared.failed
                    };
                    counter.fetch_add(1, Ordering::Relaxed);
                    out.push(PointOutcome {
                        phase_index: job.ctx.phase_index,
                        point_index: job.ctx.point.index,
                        recordings: job.recordings.len(),
                        result,
                        took: started.elapsed(),
                    });
                }
                out
            })?;
        Ok(Self {
            jobs: Some(tx),
            pending: Mutex::new(Pending::default()),
            out: live,
            thread: Some(thread),
        })
    }

    /// Closes the queue, waits for the thread to process what is queued, and returns
    /// every point's outcome in the order the points completed, with the messages the
    /// processor left that were not taken yet and the final progress. A point whose
    /// recordings were never completed by `point_done` is not processed.
    pub async fn finish(mut self) -> Finished<O> {
        self.jobs = None;
        let outcomes = match self.thread.take() {
            Some(thread) => match tokio::task::spawn_blocking(move || thread.join()).await {
                Ok(Ok(out)) => out,
                _ => Vec::new(),
            },
            None => Vec::new(),
        };
        Finished {
            outcomes,
            messages: self.out.take_messages(),
            progress: self.out.progress(),
        }
    }
}

/// What a finished processing sink gives back.
#[derive(Debug)]
pub struct Finished<O> {
    /// Every point's outcome, in the order the points completed.
    pub outcomes: Vec<PointOutcome<O>>,
    /// Messages the processor left that the scan had not taken.
    pub messages: Vec<Encoded>,
    /// The final progress.
    pub progress: ProcessingProgress,
}

fn key(ctx: &CaptureContext) -> (u32, u32) {
    (ctx.phase_index, ctx.point.index)
}

#[async_trait]
impl<O: Send + 'static> PointFeed for ProcessingSink<O> {
    fn recording(&self, ctx: &CaptureContext, index: u32, frame: &AcousticFrame, air: Air) {
        let Ok(mut p) = self.pending.lock() else {
            return;
        };
        if p.key != Some(key(ctx)) {
            *p = Pending {
                key: Some(key(ctx)),
                ..Pending::default()
            };
        }
        p.recordings.insert(index, frame.clone());
        p.air = Some(air);
    }

    async fn point_done(&self, ctx: &CaptureContext) {
        let job = {
            let Ok(mut p) = self.pending.lock() else {
                return;
            };
            let taken = std::mem::take(&mut *p);
            PointJob {
                ctx: ctx.clone(),
                recordings: if taken.key == Some(key(ctx)) {
                    taken.recordings.into_iter().collect()
                } else {
                    Vec::new()
                },
                air: taken.air,
            }
        };
        if let Some(tx) = &self.jobs {
            // Fails only once the thread is gone (it never stops before `finish`).
            let _ = tx.send(job).await;
        }
    }

    fn take_messages(&self) -> Vec<Encoded> {
        self.out.take_messages()
    }

    fn progress(&self) -> ProcessingProgress {
        self.out.progress()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vinescan_protocol::capture::Position;
    use vinescan_protocol::plan::ScanPoint;
    use vinescan_protocol::time::Timestamp;

    fn ctx(phase_index: u32, index: u32) -> CaptureContext {
        CaptureContext {
            scan_id: "s".into(),
            phase: "static".into(),
            phase_index,
            point: ScanPoint {
                index,
                grid_x: index,
                grid_y: 0,
                position: Position::new(f64::from(index), 0.0),
            },
            gantry_position: Position::new(f64::from(index), 0.0),
        }
    }

    fn frame(v: i16) -> AcousticFrame {
        AcousticFrame {
            acquired_at: Timestamp(1),
            sample_rate_hz: 225_000.0,
            channel_count: 1,
            samples_per_channel: 2,
            volts_per_count: 1.0,
            samples: vec![v, v],
        }
    }

    const AIR: Air = Air {
        temperature_c: 20.0,
        relative_humidity_pct: None,
    };

    /// Sums the first sample of every recording; fails on point 3; panics on point 4;
    /// sleeps when asked, to fall behind.
    struct Summer {
        sleep: Duration,
    }

    impl PointProcessor for Summer {
        type Output = (Vec<u32>, i64);
        fn process(&mut self, job: &PointJob) -> Result<Self::Output, String> {
            std::thread::sleep(self.sleep);
            match job.ctx.point.index {
                3 => Err("point 3 is bad".into()),
                4 => panic!("point 4"),
                _ => Ok((
                    job.recordings.iter().map(|(i, _)| *i).collect(),
                    job.recordings
                        .iter()
                        .map(|(_, f)| i64::from(f.samples[0]))
                        .sum(),
                )),
            }
        }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn every_point_is_processed_in_order_and_a_failing_one_is_named() {
        let sink = ProcessingSink::start(
            Summer {
                sleep: Duration::ZERO,
            },
            2,
        )
        .unwrap();
        for p in 0..6 {
            for r in 0..3 {
                sink.recording(
                    &ctx(0, p),
                    r,
                    &frame(i16::try_from(p * 10 + r).unwrap()),
                    AIR,
                );
            }
            // A retry of recording 1 replaces the first one.
            sink.recording(&ctx(0, p), 1, &frame(100), AIR);
            sink.point_done(&ctx(0, p)).await;
        }
        let out = sink.finish().await.outcomes;
        assert_eq!(out.len(), 6);
        for (p, o) in out.iter().enumerate() {
            let p = u32::try_from(p).unwrap();
            assert_eq!((o.phase_index, o.point_index, o.recordings), (0, p, 3));
            match p {
                3 => assert_eq!(o.result.as_ref().unwrap_err(), "point 3 is bad"),
                4 => assert!(o.result.as_ref().unwrap_err().contains("panicked: point 4")),
                _ => {
                    let (idx, sum) = o.result.as_ref().unwrap();
                    assert_eq!(idx, &[0, 1, 2]);
                    assert_eq!(*sum, i64::from(p * 10) + 100 + i64::from(p * 10 + 2));
                }
            }
        }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_slow_processor_holds_the_scan_back_rather_than_lose_a_point() {
        let sink = ProcessingSink::start(
            Summer {
                sleep: Duration::from_millis(50),
            },
            1,
        )
        .unwrap();
        let started = Instant::now();
        for p in [0, 1, 2, 5, 6] {
            sink.recording(&ctx(1, p), 0, &frame(1), AIR);
            sink.point_done(&ctx(1, p)).await;
        }
        // Five points of 50 ms through a queue of one: the fourth had to wait for room.
        assert!(
            started.elapsed() >= Duration::from_millis(100),
            "{:?}",
            started.elapsed()
        );
        let out = sink.finish().await.outcomes;
        let points: Vec<u32> = out.iter().map(|o| o.point_index).collect();
        assert_eq!(points, [0, 1, 2, 5, 6]);
        assert!(out.iter().all(|o| o.took >= Duration::from_millis(50)));
    }

    #[tokio::test]
    async fn a_point_without_recordings_is_still_a_job_and_stale_ones_are_not_carried_over() {
        let sink = ProcessingSink::start(
            Summer {
                sleep: Duration::ZERO,
            },
            4,
        )
        .unwrap();
        // Recordings of point 0 that never completed, then point 1 done without any.
        sink.recording(&ctx(0, 0), 0, &frame(5), AIR);
        sink.point_done(&ctx(0, 1)).await;
        let out = sink.finish().await.outcomes;
        assert_eq!(out.len(), 1);
        assert_eq!((out[0].point_index, out[0].recordings), (1, 0));
    }
}

/// The engine hands the sink every point of a real (simulated) scan.
#[cfg(test)]
mod scan_tests {
    use super::*;
    use crate::devices::Devices;
    use crate::engine::{self, Controls, FaultPolicy, ScanJob};
    use crate::recorder::Recorder;
    use crate::sinks::Sinks;
    use tokio::sync::watch;
    use vinescan_drivers::AcquisitionSetup;
    use vinescan_protocol::config::Config;
    use vinescan_protocol::proto::v1::{ScanState, ScanStatus};

    /// The recordings' indices and sample counts.
    struct Shapes;

    impl PointProcessor for Shapes {
        type Output = Vec<(u32, usize)>;
        fn process(&mut self, job: &PointJob) -> Result<Self::Output, String> {
            Ok(job
                .recordings
                .iter()
                .map(|(i, f)| (*i, f.samples.len()))
                .collect())
        }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_scan_hands_every_point_with_all_its_recordings_to_the_processor() {
        let mut cfg = Config::with_rig("t");
        cfg.sim.time_scale = 0.0;
        cfg.scan.width_mm = 40.0;
        cfg.scan.height_mm = 50.0;
        cfg.scan.recordings_per_point = 3;
        cfg.scan.phases.push(vinescan_protocol::plan::Phase {
            name: "agitated".into(),
            fan: true,
        });
        let plan = cfg.plan_for(&cfg.scan).unwrap();
        let mut devices = Devices::open(&cfg).await.unwrap();
        let waveform = engine::waveform_of(&cfg.acquisition);
        devices
            .prepare_daq(&AcquisitionSetup::from_config(&cfg.acquisition), &waveform)
            .await
            .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let recorder = Recorder::create(dir.path(), "s", &cfg.recording).unwrap();
        let job = ScanJob {
            scan_id: "s".into(),
            plan: plan.clone(),
            acquisition: cfg.acquisition.clone(),
            feed_rate_mm_min: cfg.devices.gantry.feed_rate_mm_min,
            home_before_scan: true,
            fault_policy: FaultPolicy::Abort,
            camera_mount_mm: cfg.devices.camera.mount_mm,
            quality: None,
            resume: None,
            retries: cfg.faults.retries,
        };
        let (_requests, requests_rx) = tokio::sync::mpsc::channel(4);
        let (_abort, abort_rx) = watch::channel(None);
        let mut controls = Controls {
            requests: requests_rx,
            abort: abort_rx,
        };
        let (status, _) = watch::channel(ScanStatus::default());
        let sink = ProcessingSink::start(Shapes, 2).unwrap();
        let report = engine::run(
            &mut devices,
            &job,
            Sinks {
                recorder: &recorder,
                live: Vec::new(),
                processing: Some(&sink),
                depth: None,
            },
            &mut controls,
            &status,
        )
        .await;
        recorder.finish().await.unwrap();
        assert_eq!(report.state, ScanState::Finished, "{}", report.message);
        let out = sink.finish().await.outcomes;
        let points = plan.points_per_phase();
        assert_eq!(out.len() as u64, 2 * u64::from(points));
        assert_eq!(out.len() as u64, report.points_done);
        let samples = 12 * 4500;
        for (n, o) in out.iter().enumerate() {
            let n = u32::try_from(n).unwrap();
            assert_eq!((o.phase_index, o.point_index), (n / points, n % points));
            assert_eq!(
                o.result.as_ref().unwrap(),
                &[(0, samples), (1, samples), (2, samples)]
            );
        }
    }
}
