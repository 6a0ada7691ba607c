//! Foxglove 3-D messages, in metres: acoustic voxels as a `foxglove.PointCloud`, a scan's
//! volume as a `foxglove.SceneUpdate` (a cube per voxel, and meshes); a depth frame as a
//! point cloud and its berries as spheres, both in the `depth_camera` optical frame.
//!
//! # Where a voxel is
//! The array sits at the rig origin and looks along the rig's −z (see
//! [`crate::topics::frames`]); the gantry moves the vine, and the `rig` → `vine`
//! transform is the gantry position (`convert::gantry_pose`). What the array sees at
//! depth `d` while the gantry is at `(x, y)` is at rig `(0, 0, −d)`, so in the vine frame
//! at `(−x, −y, −d)`. Voxels are published in the `vine` frame there: they stay where
//! the leaves and grapes are as the gantry moves on, over the depth camera's images of
//! the same vine.

use crate::capture::DepthFrame;
use crate::proto::foxglove;
use crate::time::Timestamp;
use crate::topics::frames;
use bytes::Bytes;

/// One acoustic voxel: the grid point's gantry position, the depth bin and its values.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoxelPoint {
    /// Gantry x when the point was recorded, mm.
    pub gantry_x_mm: f64,
    /// Gantry y when the point was recorded, mm.
    pub gantry_y_mm: f64,
    /// The bin's centre depth from the array, mm.
    pub depth_mm: f64,
    /// Mean RMS of the bin, V.
    pub mean_rms: f64,
    /// The bin's variance measure (`[processing] variance_method`).
    pub variance: f64,
    /// Whether the variance filter calls the voxel moving.
    pub moving: bool,
    /// Index of the scan phase.
    pub phase_index: u32,
}

impl VoxelPoint {
    /// The voxel's centre in the `vine` frame, metres (module docs).
    pub fn vine_position_m(&self) -> [f64; 3] {
        [
            -self.gantry_x_mm / 1000.0,
            -self.gantry_y_mm / 1000.0,
            -self.depth_mm / 1000.0,
        ]
    }
}

/// Bytes per point of [`voxel_cloud`]: x, y, z, mean_rms, variance as f32, then moving
/// and phase as u8, two bytes of padding.
pub const VOXEL_STRIDE: u32 = 24;

fn identity_pose() -> foxglove::Pose {
    foxglove::Pose {
        position: Some(foxglove::Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        }),
        orientation: Some(foxglove::Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    }
}

fn field(
    name: &str,
    offset: u32,
    ty: foxglove::packed_element_field::NumericType,
) -> foxglove::PackedElementField {
    foxglove::PackedElementField {
        name: name.into(),
        offset,
        r#type: ty as i32,
    }
}

/// Voxels as a point cloud in the `vine` frame: fields `x`, `y`, `z` (m), `mean_rms`
/// (V), `variance` (f32), `moving` (u8, 0 or 1) and `phase` (u8, the phase index,
/// saturating at 255).
pub fn voxel_cloud(at: Timestamp, voxels: &[VoxelPoint]) -> foxglove::PointCloud {
    use foxglove::packed_element_field::NumericType;
    let mut data = Vec::with_capacity(voxels.len() * VOXEL_STRIDE as usize);
    for v in voxels {
        for c in v.vine_position_m() {
            data.extend_from_slice(&(c as f32).to_le_bytes());
        }
        data.extend_from_slice(&(v.mean_rms as f32).to_le_bytes());
        data.extend_from_slice(&(v.variance as f32).to_le_bytes());
        data.push(u8::from(v.moving));
        data.push(u8::try_from(v.phase_index).unwrap_or(u8::MAX));
        data.extend_from_slice(&[0, 0]);
    }
    foxglove::PointCloud {
        timestamp: Some(at.to_proto()),
        frame_id: frames::VINE.into(),
        pose: Some(identity_pose()),
        point_stride: VOXEL_STRIDE,
        fields: vec![
            field("x", 0, NumericType::Float32),
            field("y", 4, NumericType::Float32),
            field("z", 8, NumericType::Float32),
            field("mean_rms", 12, NumericType::Float32),
            field("variance", 16, NumericType::Float32),
            field("moving", 20, NumericType::Uint8),
            field("phase", 21, NumericType::Uint8),
        ],
        data: Bytes::from(data),
    }
}

/// A triangle mesh in the `vine` frame's coordinates, metres.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MeshM {
    /// Vertices, m.
    pub vertices: Vec<[f64; 3]>,
    /// Triangles, indices into `vertices`, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// One phase of a scan's volume, for [`volume_scene`].
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseScene<'a> {
    /// The phase's name: the entity id.
    pub phase: &'a str,
    /// Its occupied voxels.
    pub voxels: &'a [VoxelPoint],
    /// A voxel's size: the grid steps in x and y, the depth bin, mm.
    pub voxel_size_mm: [f64; 3],
    /// Surfaces to draw with it (name, colour RGBA 0–1, mesh).
    pub meshes: Vec<(&'a str, [f64; 4], MeshM)>,
}

/// Colour of a still voxel (grapes, the stems), RGBA.
pub const STILL_COLOR: [f64; 4] = [0.55, 0.15, 0.65, 0.9];
/// Colour of a moving voxel (leaves with the fan on), RGBA.
pub const MOVING_COLOR: [f64; 4] = [0.2, 0.7, 0.2, 0.25];

fn color(c: [f64; 4]) -> foxglove::Color {
    foxglove::Color {
        r: c[0],
        g: c[1],
        b: c[2],
        a: c[3],
    }
}

/// A scan's volume as a scene: per phase one entity (id = the phase's name, in the
/// `vine` frame and locked to it) with a cube per occupied voxel, purple when still and
/// translucent green when moving ([`STILL_COLOR`], [`MOVING_COLOR`]), the meshes as
/// triangle lists, and the counts as metadata. Entities replace earlier ones of the same
/// phase.
pub fn volume_scene(at: Timestamp, phases: &[PhaseScene<'_>]) -> foxglove::SceneUpdate {
    let entities = phases
        .iter()
        .map(|p| {
            let size = foxglove::Vector3 {
                x: p.voxel_size_mm[0] / 1000.0,
                y: p.voxel_size_mm[1] / 1000.0,
                z: p.voxel_size_mm[2] / 1000.0,
            };
            let cubes = p
                .voxels
                .iter()
                .map(|v| {
                    let [x, y, z] = v.vine_position_m();
                    let mut pose = identity_pose();
                    pose.position = Some(foxglove::Vector3 { x, y, z });
                    foxglove::CubePrimitive {
                        pose: Some(pose),
                        size: Some(size),
                        color: Some(color(if v.moving { MOVING_COLOR } else { STILL_COLOR })),
                    }
                })
                .collect();
            let triangles = p
                .meshes
                .iter()
                .map(|(_, c, m)| foxglove::TriangleListPrimitive {
                    pose: Some(identity_pose()),
                    points: m
                        .vertices
                        .iter()
                        .map(|v| foxglove::Point3 {
                            x: v[0],
                            y: v[1],
                            z: v[2],
                        })
                        .collect(),
                    color: Some(color(*c)),
                    colors: Vec::new(),
                    indices: m.triangles.iter().flatten().copied().collect(),
                })
                .collect();
            let moving = p.voxels.iter().filter(|v| v.moving).count();
            let mut metadata = vec![
                foxglove::KeyValuePair {
                    key: "occupied_voxels".into(),
                    value: p.voxels.len().to_string(),
                },
                foxglove::KeyValuePair {
                    key: "moving_voxels".into(),
                    value: moving.to_string(),
                },
            ];
            metadata.extend(p.meshes.iter().map(|(name, _, m)| foxglove::KeyValuePair {
                key: format!("{name}_triangles"),
                value: m.triangles.len().to_string(),
            }));
            foxglove::SceneEntity {
                timestamp: Some(at.to_proto()),
                frame_id: frames::VINE.into(),
                id: p.phase.into(),
                lifetime: None,
                frame_locked: true,
                metadata,
                cubes,
                triangles,
                ..Default::default()
            }
        })
        .collect();
    foxglove::SceneUpdate {
        deletions: Vec::new(),
        entities,
    }
}

/// Bytes per point of [`depth_cloud`]: x, y, z as f32, confidence as u8, three bytes of
/// padding.
pub const DEPTH_POINT_STRIDE: u32 = 16;

/// Every `stride`-th pixel of a depth frame in each direction with a depth, back-projected
/// with the frame's pinhole intrinsics (distortion is not undone: an approximation of a
/// pixel or so at the image corners for the cameras modelled) into the `depth_camera`
/// optical frame (x right, y down, z forward), metres; fields `x`, `y`, `z` and
/// `confidence` (u8). A stride of 0 counts as 1.
pub fn depth_cloud(frame: &DepthFrame, stride: u32) -> foxglove::PointCloud {
    use foxglove::packed_element_field::NumericType;
    let k = frame.intrinsics;
    let (w, h) = (k.width as usize, k.height as usize);
    let step = stride.max(1) as usize;
    let mut data = Vec::new();
    if frame.depth.len() == w * h && k.fx > 0.0 && k.fy > 0.0 {
        for v in (0..h).step_by(step) {
            for u in (0..w).step_by(step) {
                let i = v * w + u;
                let d = frame.depth[i];
                if d == 0 {
                    continue;
                }
                let z = f64::from(d) * frame.depth_unit_mm / 1000.0;
                let x = (u as f64 - k.cx) * z / k.fx;
                let y = (v as f64 - k.cy) * z / k.fy;
                for c in [x, y, z] {
                    data.extend_from_slice(&(c as f32).to_le_bytes());
                }
                data.push(frame.confidence.get(i).copied().unwrap_or(0));
                data.extend_from_slice(&[0, 0, 0]);
            }
        }
    }
    foxglove::PointCloud {
        timestamp: Some(frame.acquired_at.to_proto()),
        frame_id: frames::DEPTH_CAMERA.into(),
        pose: Some(identity_pose()),
        point_stride: DEPTH_POINT_STRIDE,
        fields: vec![
            field("x", 0, NumericType::Float32),
            field("y", 4, NumericType::Float32),
            field("z", 8, NumericType::Float32),
            field("confidence", 12, NumericType::Uint8),
        ],
        data: Bytes::from(data),
    }
}

/// Colour of a berry sphere, RGBA.
pub const BERRY_COLOR: [f64; 4] = [0.85, 0.1, 0.35, 0.8];

/// The berries of one depth frame as spheres in the `depth_camera` optical frame: one
/// entity `berries` (replacing the previous frame's), a sphere per berry of its
/// diameter, the count as metadata. Each berry is `(centre mm, radius mm)`.
pub fn berry_scene(at: Timestamp, berries: &[([f64; 3], f64)]) -> foxglove::SceneUpdate {
    let spheres = berries
        .iter()
        .map(|(c, r)| {
            let mut pose = identity_pose();
            pose.position = Some(foxglove::Vector3 {
                x: c[0] / 1000.0,
                y: c[1] / 1000.0,
                z: c[2] / 1000.0,
            });
            let d = 2.0 * r / 1000.0;
            foxglove::SpherePrimitive {
                pose: Some(pose),
                size: Some(foxglove::Vector3 { x: d, y: d, z: d }),
                color: Some(color(BERRY_COLOR)),
            }
        })
        .collect();
    foxglove::SceneUpdate {
        deletions: Vec::new(),
        entities: vec![foxglove::SceneEntity {
            timestamp: Some(at.to_proto()),
            frame_id: frames::DEPTH_CAMERA.into(),
            id: "berries".into(),
            metadata: vec![foxglove::KeyValuePair {
                key: "count".into(),
                value: berries.len().to_string(),
            }],
            spheres,
            ..Default::default()
        }],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn voxel(x: f64, d: f64, moving: bool) -> VoxelPoint {
        VoxelPoint {
            gantry_x_mm: x,
            gantry_y_mm: 50.0,
            depth_mm: d,
            mean_rms: 0.5,
            variance: 0.01,
            moving,
            phase_index: 1,
        }
    }

    #[test]
    fn a_voxel_cloud_packs_each_point_at_its_vine_position() {
        let c = voxel_cloud(
            Timestamp(5),
            &[voxel(20.0, 1100.0, false), voxel(40.0, 700.0, true)],
        );
        assert_eq!(c.frame_id, "vine");
        assert_eq!(c.data.len(), 2 * VOXEL_STRIDE as usize);
        let f = |o: usize| f32::from_le_bytes(c.data[o..o + 4].try_into().unwrap());
        assert_eq!((f(0), f(4), f(8)), (-0.02, -0.05, -1.1));
        assert_eq!(f(12), 0.5);
        let second = VOXEL_STRIDE as usize;
        assert_eq!(f(second + 8), -0.7);
        assert_eq!((c.data[20], c.data[21]), (0, 1));
        assert_eq!((c.data[second + 20], c.data[second + 21]), (1, 1));
        // Every field lies inside the stride.
        for fl in &c.fields {
            let size = if fl.r#type == foxglove::packed_element_field::NumericType::Uint8 as i32 {
                1
            } else {
                4
            };
            assert!(fl.offset + size <= VOXEL_STRIDE, "{}", fl.name);
        }
    }

    #[test]
    fn a_volume_scene_has_a_cube_per_voxel_coloured_by_motion() {
        let voxels = [voxel(20.0, 1100.0, false), voxel(40.0, 700.0, true)];
        let mesh = MeshM {
            vertices: vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            triangles: vec![[0, 1, 2]],
        };
        let s = volume_scene(
            Timestamp(9),
            &[PhaseScene {
                phase: "agitated",
                voxels: &voxels,
                voxel_size_mm: [20.0, 50.0, 10.0],
                meshes: vec![("isosurface", STILL_COLOR, mesh)],
            }],
        );
        let e = &s.entities[0];
        assert_eq!(
            (e.id.as_str(), e.frame_id.as_str(), e.frame_locked),
            ("agitated", "vine", true)
        );
        assert_eq!(e.cubes.len(), 2);
        assert_eq!(e.cubes[0].size.unwrap().z, 0.01);
        assert_eq!(e.cubes[0].color.unwrap().a, STILL_COLOR[3]);
        assert_eq!(e.cubes[1].color.unwrap().a, MOVING_COLOR[3]);
        assert_eq!(e.triangles[0].indices, vec![0, 1, 2]);
        let meta: Vec<_> = e
            .metadata
            .iter()
            .map(|k| (k.key.as_str(), k.value.as_str()))
            .collect();
        assert!(meta.contains(&("moving_voxels", "1")));
        assert!(meta.contains(&("isosurface_triangles", "1")));
    }

    #[test]
    fn a_depth_cloud_back_projects_every_strided_pixel_with_depth() {
        use crate::capture::{Distortion, Extrinsics, Intrinsics};
        let k = Intrinsics {
            width: 4,
            height: 2,
            fx: 2.0,
            fy: 2.0,
            cx: 1.0,
            cy: 0.5,
        };
        let f = DepthFrame {
            acquired_at: Timestamp(1),
            intrinsics: k,
            distortion: Distortion::None,
            depth: vec![1000, 0, 2000, 0, 0, 0, 0, 0],
            depth_unit_mm: 1.0,
            confidence: vec![200, 0, 100, 0, 0, 0, 0, 0],
            color: None,
            ir: None,
            depth_to_color: Extrinsics::IDENTITY,
        };
        let c = depth_cloud(&f, 2);
        assert_eq!(c.frame_id, "depth_camera");
        assert_eq!(c.data.len(), 2 * DEPTH_POINT_STRIDE as usize);
        let g = |o: usize| f32::from_le_bytes(c.data[o..o + 4].try_into().unwrap());
        // (u, v) = (0, 0) at 1 m: x = (0 − 1)·1/2, y = (0 − 0.5)·1/2.
        assert_eq!((g(0), g(4), g(8)), (-0.5, -0.25, 1.0));
        assert_eq!(c.data[12], 200);
        // (2, 0) at 2 m.
        assert_eq!((g(16), g(24)), (1.0, 2.0));
        assert_eq!(
            depth_cloud(&f, 1).data.len(),
            2 * DEPTH_POINT_STRIDE as usize
        );
    }

    #[test]
    fn berries_are_spheres_of_their_diameter_in_the_camera_frame() {
        let s = berry_scene(Timestamp(2), &[([10.0, -20.0, 300.0], 8.0)]);
        let e = &s.entities[0];
        assert_eq!(
            (e.id.as_str(), e.frame_id.as_str()),
            ("berries", "depth_camera")
        );
        let p = e.spheres[0].pose.unwrap().position.unwrap();
        assert_eq!((p.x, p.y, p.z), (0.01, -0.02, 0.3));
        assert_eq!(e.spheres[0].size.unwrap().x, 0.016);
        assert_eq!(e.metadata[0].value, "1");
    }
}
