//! PLY files of a scan's volumes for MeshLab and CloudCompare (`vinescan process --ply`).
//!
//! - **Binary little-endian**, not ASCII: a third of the size, exact floats, and read by
//!   MeshLab, CloudCompare and `plyfile` alike (the header stays ASCII and readable).
//! - **Coordinates in mm**, in the recording's `vine` frame made right-handed: x right,
//!   y up, z = −depth (from the vine towards the array, as Foxglove shows the rig; see
//!   `vinescan_processing::voxels`). mm, not metres, because the processing, its regions
//!   and the plan are in mm and a viewer's ruler then reads mm; the frame is named in a
//!   `comment` line of every header.
//! - Standard names: `x y z` (`float`), `red green blue` (`uchar`), faces as
//!   `vertex_indices` (`list uchar int`). Voxels add `mean_rms`, `variance` (`float`) and
//!   `moving` (`uchar`, 1 for moving); their colour is the mean RMS in dB below the
//!   scan's maximum ([`colour_db`]).

use vinescan_processing::{Mesh, Voxel};

/// dB below the maximum at which the colour scale bottoms out.
pub const COLOUR_FLOOR_DB: f64 = -30.0;

/// The colour of a level `db` (≤ 0) on a dark-blue → red → yellow ramp from
/// [`COLOUR_FLOOR_DB`] to 0 dB.
pub fn colour_db(db: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 5] = [
        [0.0, 0.0, 0.2],
        [0.35, 0.0, 0.55],
        [0.8, 0.15, 0.3],
        [1.0, 0.55, 0.0],
        [1.0, 1.0, 0.6],
    ];
    let u = if db.is_finite() {
        ((db - COLOUR_FLOOR_DB) / -COLOUR_FLOOR_DB).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = u * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let t = x - i as f64;
    std::array::from_fn(|c| {
        let v = STOPS[i][c] + t * (STOPS[i + 1][c] - STOPS[i][c]);
        (v * 255.0).round().clamp(0.0, 255.0) as u8
    })
}

/// `value` in dB relative to `max` (−∞ for 0).
pub fn db_below(value: f64, max: f64) -> f64 {
    if max > 0.0 {
        20.0 * (value / max).log10()
    } else {
        f64::NEG_INFINITY
    }
}

fn header(
    comment: &str,
    vertices: usize,
    vertex_props: &[(&str, &str)],
    faces: Option<usize>,
) -> String {
    let mut h = String::from("ply\nformat binary_little_endian 1.0\n");
    for line in comment.lines() {
        h.push_str(&format!("comment {line}\n"));
    }
    h.push_str(&format!("element vertex {vertices}\n"));
    for (ty, name) in vertex_props {
        h.push_str(&format!("property {ty} {name}\n"));
    }
    if let Some(n) = faces {
        h.push_str(&format!(
            "element face {n}\nproperty list uchar int vertex_indices\n"
        ));
    }
    h.push_str("end_header\n");
    h
}

const FRAME_COMMENT: &str =
    "frame: vinescan vine frame, right-handed: x right, y up, z = -depth from the array, mm";

/// The voxels as a PLY point cloud (`max_mean`: the scan's maximum mean RMS, for the
/// colours); `what` goes into a comment.
pub fn voxels_ply(voxels: &[Voxel], max_mean: f64, what: &str) -> Vec<u8> {
    let props = [
        ("float", "x"),
        ("float", "y"),
        ("float", "z"),
        ("float", "mean_rms"),
        ("float", "variance"),
        ("uchar", "moving"),
        ("uchar", "red"),
        ("uchar", "green"),
        ("uchar", "blue"),
    ];
    let comment = format!(
        "{what}\n{FRAME_COMMENT}\ncolour: mean RMS, {COLOUR_FLOOR_DB} to 0 dB below the scan maximum {max_mean:e} V"
    );
    let mut out = header(&comment, voxels.len(), &props, None).into_bytes();
    for v in voxels {
        for f in [v.x_mm, v.y_mm, -v.z_mm, v.mean_rms, v.variance] {
            out.extend_from_slice(&(f as f32).to_le_bytes());
        }
        out.push(u8::from(v.moving));
        out.extend_from_slice(&colour_db(db_below(v.mean_rms, max_mean)));
    }
    out
}

/// A mesh (in the processing's left-handed vine frame) as a PLY surface, made
/// right-handed with its winding kept outward; `what` goes into a comment.
pub fn mesh_ply(mesh: &Mesh, what: &str) -> Vec<u8> {
    let mesh = mesh.right_handed();
    let comment = format!("{what}\n{FRAME_COMMENT}\nfaces counter-clockwise seen from outside");
    let props = [("float", "x"), ("float", "y"), ("float", "z")];
    let mut out = header(
        &comment,
        mesh.vertices.len(),
        &props,
        Some(mesh.triangles.len()),
    )
    .into_bytes();
    for v in &mesh.vertices {
        for f in v {
            out.extend_from_slice(&(*f as f32).to_le_bytes());
        }
    }
    for t in &mesh.triangles {
        out.push(3);
        for i in t {
            // Indices fit an int: a grid has far fewer edges than 2³¹.
            out.extend_from_slice(&(*i as i32).to_le_bytes());
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_header_names_the_standard_properties_and_the_body_has_their_size() {
        let v = Voxel {
            x_mm: -100.0,
            y_mm: -200.0,
            z_mm: 1100.0,
            grid_x: 0,
            grid_y: 0,
            bin: 0,
            mean_rms: 0.5,
            variance: 0.01,
            moving: true,
            regions: 1,
        };
        let bytes = voxels_ply(&[v, v], 1.0, "test");
        let text = String::from_utf8_lossy(&bytes);
        let end = text.find("end_header\n").expect("a header") + "end_header\n".len();
        assert!(text.starts_with("ply\nformat binary_little_endian 1.0\n"));
        assert!(text.contains("element vertex 2\nproperty float x\n"));
        assert_eq!(bytes.len() - end, 2 * (5 * 4 + 4));
        let z = f32::from_le_bytes(bytes[end + 8..end + 12].try_into().expect("4 bytes"));
        assert_eq!(z, -1100.0);
        assert_eq!(bytes[end + 20], 1);
        let m = Mesh {
            vertices: vec![[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]],
            triangles: vec![[0, 1, 2]],
        };
        let bytes = mesh_ply(&m, "test");
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.contains("element face 1\nproperty list uchar int vertex_indices\n"));
        let end = text.find("end_header\n").expect("a header") + "end_header\n".len();
        assert_eq!(bytes.len() - end, 3 * 12 + 1 + 12);
        // Winding reversed with z: 0, 2, 1.
        assert_eq!(&bytes[end + 36..], &[3, 0, 0, 0, 0, 2, 0, 0, 0, 1, 0, 0, 0]);
    }

    #[test]
    fn colours_run_from_dark_at_the_floor_to_light_at_the_maximum() {
        assert_eq!(colour_db(COLOUR_FLOOR_DB), [0, 0, 51]);
        assert_eq!(colour_db(0.0), [255, 255, 153]);
        assert_eq!(colour_db(f64::NEG_INFINITY), colour_db(-1000.0));
        assert!((db_below(0.1, 1.0) + 20.0).abs() < 1e-9);
    }
}
