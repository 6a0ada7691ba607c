//! Live berries: each depth frame of a scan searched for berries on a thread of its own
//! (`[berries] live = true`), with the detector `vinescan berries` runs on a file
//! (`vinescan_processing::berries::BerryDetector`).
//!
//! Acquisition never waits for it: a frame that finds `queue_frames` frames already
//! waiting is not searched (and not copied) and is counted as dropped. For each frame
//! searched the thread leaves `/berries` (spheres, `scene3d::berry_scene`) and, unless
//! `cloud_stride = 0`, `/depth/points` (`scene3d::depth_cloud`), both stamped with the
//! frame's acquisition time; the sinks record and publish them at the next point end
//! ([`DepthFeed::take_messages`]) and the rest at the scan's end ([`BerrySink::finish`]).

use crate::sinks::{Encoded, Outbox};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{mpsc, Arc};
use vinescan_processing::berries::{BerryDetector, BerrySettings};
use vinescan_protocol::capture::DepthFrame;
use vinescan_protocol::config::BerriesConfig;
use vinescan_protocol::scene3d;
use vinescan_protocol::topics;

/// Where the sinks hand depth frames and take back what was made of them.
pub trait DepthFeed: Send + Sync {
    /// Offers a frame; returns at once (the frame is copied only if it will be searched).
    fn offer(&self, frame: &DepthFrame);
    /// The messages made since the last call, in order.
    fn take_messages(&self) -> Vec<Encoded>;
}

#[derive(Debug, Default)]
struct Shared {
    messages: Outbox,
    waiting: AtomicUsize,
    searched: AtomicU64,
    dropped: AtomicU64,
    berries: AtomicU64,
}

/// What the live berry search did over a scan.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct BerriesSummary {
    /// Frames searched.
    pub frames_searched: u64,
    /// Frames not searched because the detector was behind.
    pub frames_dropped: u64,
    /// Berries found over every frame searched.
    pub berries_found: u64,
}

/// The live berry search of one scan (module docs).
#[derive(Debug)]
pub struct BerrySink {
    frames: Option<mpsc::SyncSender<DepthFrame>>,
    queue: usize,
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl BerrySink {
    /// Starts the search thread for `cfg` (validated by the config loader).
    pub fn start(cfg: &BerriesConfig) -> std::io::Result<Self> {
        let queue = cfg.queue_frames.max(1);
        let (tx, rx) = mpsc::sync_channel::<DepthFrame>(queue);
        let shared = Arc::new(Shared::default());
        let out = shared.clone();
        let s = BerrySettings::from_config(cfg);
        let stride = cfg.cloud_stride;
        let thread = std::thread::Builder::new()
            .name("berries".into())
            .spawn(move || {
                let mut detector = BerryDetector::new();
                while let Ok(frame) = rx.recv() {
                    let found = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        detector.detect(&frame, &s)
                    }));
                    let at = frame.acquired_at;
                    let mut made = Vec::with_capacity(2);
                    if let Ok(berries) = found {
                        let spheres: Vec<([f64; 3], f64)> =
                            berries.iter().map(|b| (b.centre_mm, b.r_mm)).collect();
                        made.push(Encoded::new(
                            &topics::BERRIES,
                            at,
                            &scene3d::berry_scene(at, &spheres),
                        ));
                        out.berries
                            .fetch_add(berries.len() as u64, Ordering::Relaxed);
                    } else {
                        // A detector panic loses this frame's berries only; a fresh
                        // detector takes the next one.
                        detector = BerryDetector::new();
                    }
                    if stride > 0 {
                        made.push(Encoded::new(
                            &topics::DEPTH_POINTS,
                            at,
                            &scene3d::depth_cloud(&frame, stride),
                        ));
                    }
                    out.messages.put(made);
                    out.searched.fetch_add(1, Ordering::Relaxed);
                    out.waiting.fetch_sub(1, Ordering::AcqRel);
                }
            })?;
        Ok(Self {
            frames: Some(tx),
            queue,
            shared,
            thread: Some(thread),
        })
    }

    /// Waits for the frames queued, and gives back the messages not yet taken and the
    /// counts.
    pub async fn finish(mut self) -> (Vec<Encoded>, BerriesSummary) {
        self.frames = None;
        if let Some(t) = self.thread.take() {
            let _ = tokio::task::spawn_blocking(move || t.join()).await;
        }
        let s = &self.shared;
        (
            s.messages.take(),
            BerriesSummary {
                frames_searched: s.searched.load(Ordering::Relaxed),
                frames_dropped: s.dropped.load(Ordering::Relaxed),
                berries_found: s.berries.load(Ordering::Relaxed),
            },
        )
    }
}

impl DepthFeed for BerrySink {
    fn offer(&self, frame: &DepthFrame) {
        let Some(tx) = &self.frames else {
            return;
        };
        let s = &self.shared;
        // Reserve a place first, so that a frame that will not be searched is not copied.
        if s.waiting.fetch_add(1, Ordering::AcqRel) >= self.queue {
            s.waiting.fetch_sub(1, Ordering::AcqRel);
            s.dropped.fetch_add(1, Ordering::Relaxed);
            return;
        }
        if tx.try_send(frame.clone()).is_err() {
            s.waiting.fetch_sub(1, Ordering::AcqRel);
            s.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    fn take_messages(&self) -> Vec<Encoded> {
        self.shared.messages.take()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;
    use vinescan_protocol::capture::{Distortion, Extrinsics, Intrinsics};
    use vinescan_protocol::proto::foxglove;
    use vinescan_protocol::time::Timestamp;

    /// A 64 × 48 frame at 300 mm with one pointed bump (a berry) at its centre.
    fn frame(t: u64) -> DepthFrame {
        let k = Intrinsics::from_fov(64, 48, 60.0, 45.0);
        let mut depth = vec![400u16; 64 * 48];
        for v in 0..48 {
            for u in 0..64 {
                let r2 = (u as f64 - 32.0).powi(2) + (v as f64 - 24.0).powi(2);
                if r2 < 100.0 {
                    depth[v * 64 + u] = (300.0 + r2.sqrt() * 1.5) as u16;
                }
            }
        }
        DepthFrame {
            acquired_at: Timestamp(t),
            intrinsics: k,
            distortion: Distortion::None,
            depth,
            depth_unit_mm: 1.0,
            confidence: vec![255; 64 * 48],
            color: None,
            ir: None,
            depth_to_color: Extrinsics::IDENTITY,
        }
    }

    #[tokio::test]
    async fn every_frame_offered_is_searched_or_counted_as_dropped() {
        let cfg = BerriesConfig {
            queue_frames: 1,
            ..BerriesConfig::default()
        };
        let sink = BerrySink::start(&cfg).unwrap();
        for t in 0..50 {
            sink.offer(&frame(t));
        }
        let mut messages = sink.take_messages();
        let (rest, summary) = sink.finish().await;
        messages.extend(rest);
        assert_eq!(summary.frames_searched + summary.frames_dropped, 50);
        assert!(summary.frames_searched >= 1);
        // Two messages per frame searched: the spheres and the cloud, at its time.
        assert_eq!(messages.len() as u64, 2 * summary.frames_searched);
        let first = &messages[0];
        assert_eq!(first.stream.name, "berries");
        let scene = foxglove::SceneUpdate::decode(first.payload.clone()).unwrap();
        assert_eq!(
            scene.entities[0].spheres.len(),
            1,
            "the one bump is a berry"
        );
        assert_eq!(summary.berries_found, summary.frames_searched);
        assert_eq!(messages[1].stream.name, "depth/points");
        assert_eq!(messages[1].at, first.at);
    }

    #[tokio::test]
    async fn no_cloud_with_stride_zero() {
        let cfg = BerriesConfig {
            cloud_stride: 0,
            ..BerriesConfig::default()
        };
        let sink = BerrySink::start(&cfg).unwrap();
        sink.offer(&frame(1));
        let (messages, summary) = sink.finish().await;
        assert_eq!(summary.frames_searched, 1);
        assert_eq!(messages.len(), 1);
        assert_eq!(messages[0].stream.name, "berries");
    }
}
