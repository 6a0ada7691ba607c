//! Stream names: MCAP topics and Zenoh key expressions.
//!
//! Every live stream is published on `vinescan/<rig>/<stream>` and recorded on the MCAP
//! topic `/<stream>`, with the same protobuf payload. Besides the streams:
//!
//! | key expression | kind | payload |
//! |---|---|---|
//! | `vinescan/<rig>/schemas` | queryable | `FileDescriptorSet` of every schema (protobuf) |
//! | `vinescan/<rig>/schemas/<full.Name>` | queryable | minimal `FileDescriptorSet` for one message |
//! | `vinescan/<rig>/catalog` | queryable | JSON: stream → key expression, MCAP topic, schema |
//! | `vinescan/<rig>/tf_static/<child frame>` | queryable (`get …/tf_static/**`) | the latest scan's static transforms, for late subscribers |
//! | `vinescan/<rig>/scan/status` | queryable too | the latest `ScanStatus`, for a subscriber that came late or lost it |
//! | `vinescan/<rig>/control/{start,pause,resume,abort,status}` | queryable | JSON request → JSON reply |

use serde::Serialize;

/// Whether a stream may drop messages on the live (Zenoh) path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LivePolicy {
    /// Bounded queue, drop-oldest when a subscriber is slow; drops are counted.
    DropOldest,
    /// Low-rate stream (status, events, transforms): sent ahead of bulk data, with a
    /// queue sized never to fill, so a subscriber that keeps reading gets every message.
    /// Never blocks the daemon either: a subscriber that stops reading loses them and
    /// asks for the latest status (`get vinescan/<rig>/scan/status`).
    Reliable,
}

/// One recorded and published stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Stream {
    /// Stream name: the key-expression suffix and, with a leading `/`, the MCAP topic.
    pub name: &'static str,
    /// Full protobuf name of the payload.
    pub schema: &'static str,
    /// Live-path policy.
    pub live: LivePolicy,
}

impl Stream {
    /// The MCAP topic, `/<name>`.
    pub fn mcap_topic(&self) -> String {
        format!("/{}", self.name)
    }

    /// The Zenoh key expression for `rig`, `vinescan/<rig>/<name>`.
    pub fn key_expr(&self, rig: &str) -> String {
        format!("{PREFIX}/{rig}/{}", self.name)
    }
}

/// Root of every key expression.
pub const PREFIX: &str = "vinescan";

/// Acoustic recordings (`vinescan.v1.AcousticRecording`).
pub const ACOUSTIC: Stream = Stream {
    name: "acoustic",
    schema: "vinescan.v1.AcousticRecording",
    live: LivePolicy::DropOldest,
};
/// Depth images, `16UC1` millimetres (`foxglove.RawImage`).
pub const DEPTH_IMAGE: Stream = Stream {
    name: "depth/image",
    schema: "foxglove.RawImage",
    live: LivePolicy::DropOldest,
};
/// Depth confidence, `mono8` (`foxglove.RawImage`).
pub const DEPTH_CONFIDENCE: Stream = Stream {
    name: "depth/confidence",
    schema: "foxglove.RawImage",
    live: LivePolicy::DropOldest,
};
/// Depth camera calibration (`foxglove.CameraCalibration`).
pub const DEPTH_CALIBRATION: Stream = Stream {
    name: "depth/calibration",
    schema: "foxglove.CameraCalibration",
    live: LivePolicy::DropOldest,
};
/// Colour images, `rgb8` (`foxglove.RawImage`).
pub const COLOR_IMAGE: Stream = Stream {
    name: "color/image",
    schema: "foxglove.RawImage",
    live: LivePolicy::DropOldest,
};
/// Colour camera calibration (`foxglove.CameraCalibration`).
pub const COLOR_CALIBRATION: Stream = Stream {
    name: "color/calibration",
    schema: "foxglove.CameraCalibration",
    live: LivePolicy::DropOldest,
};
/// Scan context of each depth capture (`vinescan.v1.DepthCapture`).
pub const DEPTH_CAPTURE: Stream = Stream {
    name: "depth/capture",
    schema: "vinescan.v1.DepthCapture",
    live: LivePolicy::DropOldest,
};
/// Gantry pose, one per point once idle there (`foxglove.FrameTransform`, `rig` → `vine`).
pub const GANTRY_POSE: Stream = Stream {
    name: "gantry/pose",
    schema: "foxglove.FrameTransform",
    live: LivePolicy::Reliable,
};
/// Static transforms `rig` → `array`, `depth_camera`, `color_camera`
/// (`foxglove.FrameTransform`), recorded at the start of every scan.
pub const TF_STATIC: Stream = Stream {
    name: "tf_static",
    schema: "foxglove.FrameTransform",
    live: LivePolicy::Reliable,
};
/// Environment readings (`vinescan.v1.EnvReading`).
pub const ENV: Stream = Stream {
    name: "env",
    schema: "vinescan.v1.EnvReading",
    live: LivePolicy::Reliable,
};
/// Events and faults (`foxglove.Log`).
pub const EVENTS: Stream = Stream {
    name: "events",
    schema: "foxglove.Log",
    live: LivePolicy::Reliable,
};
/// Scan progress (`vinescan.v1.ScanStatus`).
pub const SCAN_STATUS: Stream = Stream {
    name: "scan/status",
    schema: "vinescan.v1.ScanStatus",
    live: LivePolicy::Reliable,
};

/// Infrared images from the depth sensor, `mono16` (`foxglove.RawImage`), when the
/// camera has IR and it is enabled.
pub const IR_IMAGE: Stream = Stream {
    name: "ir/image",
    schema: "foxglove.RawImage",
    live: LivePolicy::DropOldest,
};

/// The acoustic voxels of each point as soon as it is processed live
/// (`foxglove.PointCloud` in the `vine` frame, see
/// [`crate::scene3d::voxel_cloud`]): the point's depth bins at or above the occupancy
/// threshold of the scan so far. With a decay time, Foxglove's 3D panel shows the volume
/// growing.
pub const ACOUSTIC_VOXELS: Stream = Stream {
    name: "acoustic/voxels",
    schema: "foxglove.PointCloud",
    live: LivePolicy::DropOldest,
};

/// The scan's acoustic volume once every point is processed (`foxglove.SceneUpdate`,
/// one entity per phase in the `vine` frame: a cube per occupied voxel, see
/// [`crate::scene3d::volume_scene`]).
pub const ACOUSTIC_VOLUME: Stream = Stream {
    name: "acoustic/volume",
    schema: "foxglove.SceneUpdate",
    live: LivePolicy::Reliable,
};

/// The quality gates of every acoustic recording as it is taken
/// (`vinescan.v1.RecordingQuality`; `[processing.quality]`).
pub const ACOUSTIC_QUALITY: Stream = Stream {
    name: "acoustic/quality",
    schema: "vinescan.v1.RecordingQuality",
    live: LivePolicy::DropOldest,
};

/// The berries found in each depth frame during a scan (`foxglove.SceneUpdate`: spheres
/// in the `depth_camera` frame, see [`crate::scene3d::berry_scene`]; `[berries]`).
pub const BERRIES: Stream = Stream {
    name: "berries",
    schema: "foxglove.SceneUpdate",
    live: LivePolicy::DropOldest,
};

/// Each depth frame searched for berries as a point cloud in the `depth_camera` frame,
/// subsampled (`foxglove.PointCloud`, see [`crate::scene3d::depth_cloud`]).
pub const DEPTH_POINTS: Stream = Stream {
    name: "depth/points",
    schema: "foxglove.PointCloud",
    live: LivePolicy::DropOldest,
};

/// Every stream, in catalog order (new streams go last: the Foxglove WebSocket's
/// channel ids are positions in this list).
pub const ALL_STREAMS: [Stream; 18] = [
    ACOUSTIC,
    DEPTH_IMAGE,
    DEPTH_CONFIDENCE,
    DEPTH_CALIBRATION,
    COLOR_IMAGE,
    COLOR_CALIBRATION,
    DEPTH_CAPTURE,
    GANTRY_POSE,
    TF_STATIC,
    ENV,
    EVENTS,
    SCAN_STATUS,
    IR_IMAGE,
    ACOUSTIC_VOXELS,
    ACOUSTIC_VOLUME,
    ACOUSTIC_QUALITY,
    BERRIES,
    DEPTH_POINTS,
];

/// Foxglove frame ids used in poses and images.
///
/// The rig frame has the array at its origin, x to the right and y up as seen from
/// behind the array. Foxglove's frames are right-handed, so there its z points from the
/// vine back towards the array: the cameras (optical z forward, y down) look along −z,
/// which is a rotation of 180° about x from the rig frame.
pub mod frames {
    /// Fixed rig frame (array at the origin).
    pub const RIG: &str = "rig";
    /// The transducer array, at the rig origin.
    pub const ARRAY: &str = "array";
    /// The gantry carriage the vine hangs from.
    pub const VINE: &str = "vine";
    /// Depth camera optical frame.
    pub const DEPTH_CAMERA: &str = "depth_camera";
    /// Colour camera optical frame.
    pub const COLOR_CAMERA: &str = "color_camera";
}

/// A control verb served as `vinescan/<rig>/control/<verb>`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ControlVerb {
    /// Start a scan (JSON body: plan overrides, optional).
    Start,
    /// Pause after the current recording; the gantry is held.
    Pause,
    /// Resume a paused or suspended scan (a suspended one retries the failed step).
    Resume,
    /// Abort the scan; the MCAP file is closed validly.
    Abort,
    /// Current status (JSON).
    Status,
}

impl ControlVerb {
    /// Every verb.
    pub const ALL: [ControlVerb; 5] = [
        ControlVerb::Start,
        ControlVerb::Pause,
        ControlVerb::Resume,
        ControlVerb::Abort,
        ControlVerb::Status,
    ];

    /// The verb's key-expression segment.
    pub fn name(self) -> &'static str {
        match self {
            ControlVerb::Start => "start",
            ControlVerb::Pause => "pause",
            ControlVerb::Resume => "resume",
            ControlVerb::Abort => "abort",
            ControlVerb::Status => "status",
        }
    }

    /// Parses a verb from its name.
    pub fn from_name(s: &str) -> Option<ControlVerb> {
        Self::ALL.into_iter().find(|v| v.name() == s)
    }

    /// `vinescan/<rig>/control/<verb>`.
    pub fn key_expr(self, rig: &str) -> String {
        format!("{PREFIX}/{rig}/control/{}", self.name())
    }
}

/// `vinescan/<rig>/schemas`.
pub fn schemas_key(rig: &str) -> String {
    format!("{PREFIX}/{rig}/schemas")
}

/// `vinescan/<rig>/catalog`.
pub fn catalog_key(rig: &str) -> String {
    format!("{PREFIX}/{rig}/catalog")
}

/// Checks that a rig name is one key-expression chunk: non-empty ASCII letters, digits,
/// `-` or `_`.
pub fn validate_rig_name(rig: &str) -> Result<(), String> {
    if rig.is_empty() {
        return Err("must not be empty".into());
    }
    if let Some(c) = rig
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || *c == '-' || *c == '_'))
    {
        return Err(format!(
            "`{rig}` contains `{c}`; use letters, digits, `-` or `_`"
        ));
    }
    Ok(())
}

/// One row of the catalog served on `vinescan/<rig>/catalog`.
#[derive(Debug, Clone, Serialize)]
pub struct CatalogEntry {
    /// Stream name.
    pub stream: &'static str,
    /// Zenoh key expression.
    pub key_expr: String,
    /// MCAP topic.
    pub mcap_topic: String,
    /// Full protobuf message name.
    pub schema: &'static str,
    /// Live-path policy.
    pub live: LivePolicy,
}

/// The catalog of every stream for `rig`.
pub fn catalog(rig: &str) -> Vec<CatalogEntry> {
    ALL_STREAMS
        .iter()
        .map(|s| CatalogEntry {
            stream: s.name,
            key_expr: s.key_expr(rig),
            mcap_topic: s.mcap_topic(),
            schema: s.schema,
            live: s.live,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_expressions_follow_the_documented_pattern() {
        assert_eq!(ACOUSTIC.key_expr("lab1"), "vinescan/lab1/acoustic");
        assert_eq!(SCAN_STATUS.key_expr("lab1"), "vinescan/lab1/scan/status");
        assert_eq!(DEPTH_IMAGE.mcap_topic(), "/depth/image");
        assert_eq!(ControlVerb::Abort.key_expr("r"), "vinescan/r/control/abort");
        assert_eq!(schemas_key("r"), "vinescan/r/schemas");
    }

    #[test]
    fn stream_names_are_unique() {
        let mut names: Vec<_> = ALL_STREAMS.iter().map(|s| s.name).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), ALL_STREAMS.len());
    }

    #[test]
    fn rig_names_must_be_one_chunk() {
        assert!(validate_rig_name("sim-rig_1").is_ok());
        assert!(validate_rig_name("").is_err());
        assert!(validate_rig_name("a/b").is_err());
        assert!(validate_rig_name("a*").is_err());
    }

    #[test]
    fn verbs_round_trip_through_names() {
        for v in ControlVerb::ALL {
            assert_eq!(ControlVerb::from_name(v.name()), Some(v));
        }
        assert_eq!(ControlVerb::from_name("nope"), None);
    }
}
