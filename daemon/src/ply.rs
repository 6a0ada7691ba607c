//! PLY files of a depth frame for CloudCompare / MeshLab (`vinescan berries --ply DIR`):
//! the depth cloud as coloured points and the berries as sphere meshes, both in the
//! depth camera's optical frame (x right, y down, z forward), mm, ASCII PLY 1.0.

use std::fmt::Write as _;
use std::path::Path;

/// Rings (latitude) and segments (longitude) of a berry's mesh.
const RINGS: usize = 6;
const SEGMENTS: usize = 10;

/// The PLY text of a point cloud: one vertex per point, grey levels by depth.
pub fn cloud(points: &[[f64; 3]]) -> String {
    let (lo, hi) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p[2]), hi.max(p[2]))
        });
    let span = (hi - lo).max(1.0);
    let mut s = String::with_capacity(40 * points.len() + 200);
    s.push_str("ply\nformat ascii 1.0\ncomment vinescan depth cloud, depth camera frame, mm\n");
    let _ = writeln!(s, "element vertex {}", points.len());
    s.push_str("property float x\nproperty float y\nproperty float z\n");
    s.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n");
    for p in points {
        let g = (230.0 - 180.0 * (p[2] - lo) / span)
            .round()
            .clamp(0.0, 255.0) as u8;
        let _ = writeln!(s, "{:.2} {:.2} {:.2} {g} {g} {g}", p[0], p[1], p[2]);
    }
    s
}

/// The PLY text of spheres `(centre, radius)` as one triangle mesh: per sphere a UV
/// sphere of `RINGS` × `SEGMENTS`, purple.
pub fn spheres(spheres: &[([f64; 3], f64)]) -> String {
    let per_vertex = (RINGS - 1) * SEGMENTS + 2;
    let per_face = 2 * SEGMENTS * (RINGS - 1);
    let mut s = String::new();
    s.push_str(
        "ply\nformat ascii 1.0\ncomment vinescan berries as spheres, depth camera frame, mm\n",
    );
    let _ = writeln!(s, "element vertex {}", per_vertex * spheres.len());
    s.push_str("property float x\nproperty float y\nproperty float z\n");
    s.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    let _ = writeln!(s, "element face {}", per_face * spheres.len());
    s.push_str("property list uchar int vertex_indices\nend_header\n");
    for (c, r) in spheres {
        let mut put = |x: f64, y: f64, z: f64| {
            let _ = writeln!(
                s,
                "{:.3} {:.3} {:.3} 120 40 140",
                c[0] + r * x,
                c[1] + r * y,
                c[2] + r * z
            );
        };
        put(0.0, -1.0, 0.0);
        for i in 1..RINGS {
            let th = std::f64::consts::PI * i as f64 / RINGS as f64;
            for j in 0..SEGMENTS {
                let ph = std::f64::consts::TAU * j as f64 / SEGMENTS as f64;
                put(th.sin() * ph.cos(), -th.cos(), th.sin() * ph.sin());
            }
        }
        put(0.0, 1.0, 0.0);
    }
    for k in 0..spheres.len() {
        let base = k * per_vertex;
        let ring = |i: usize, j: usize| base + 1 + (i - 1) * SEGMENTS + j % SEGMENTS;
        let bottom = base + per_vertex - 1;
        for j in 0..SEGMENTS {
            let _ = writeln!(s, "3 {} {} {}", base, ring(1, j + 1), ring(1, j));
            let _ = writeln!(
                s,
                "3 {} {} {}",
                bottom,
                ring(RINGS - 1, j),
                ring(RINGS - 1, j + 1)
            );
        }
        for i in 1..RINGS - 1 {
            for j in 0..SEGMENTS {
                let (a, b) = (ring(i, j), ring(i, j + 1));
                let (c, d) = (ring(i + 1, j), ring(i + 1, j + 1));
                let _ = writeln!(s, "3 {a} {b} {d}");
                let _ = writeln!(s, "3 {a} {d} {c}");
            }
        }
    }
    s
}

/// Writes `text` to `dir/name`, creating `dir`.
pub fn write(dir: &Path, name: &str, text: &str) -> Result<(), String> {
    std::fs::create_dir_all(dir)
        .map_err(|e| format!("{}: cannot create directory: {e}", dir.display()))?;
    let path = dir.join(name);
    std::fs::write(&path, text).map_err(|e| format!("{}: cannot write: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `(element name, count)` of a PLY header, and the body lines.
    fn parse(text: &str) -> (Vec<(String, usize)>, Vec<&str>) {
        let mut lines = text.lines();
        assert_eq!(lines.next(), Some("ply"));
        assert_eq!(lines.next(), Some("format ascii 1.0"));
        let mut elements = Vec::new();
        for l in lines.by_ref() {
            if l == "end_header" {
                break;
            }
            let w: Vec<&str> = l.split_whitespace().collect();
            if w[0] == "element" {
                elements.push((w[1].to_string(), w[2].parse().expect("count")));
            }
        }
        (elements, lines.collect())
    }

    #[test]
    fn cloud_and_spheres_read_back_with_their_counts() {
        let pts = [[1.0, 2.0, 300.0], [-1.0, 0.5, 350.0], [0.0, 0.0, 400.0]];
        let text = cloud(&pts);
        let (el, body) = parse(&text);
        assert_eq!(el, vec![("vertex".to_string(), 3)]);
        assert_eq!(body.len(), 3);
        let first: Vec<f64> = body[0]
            .split_whitespace()
            .take(3)
            .map(|v| v.parse().expect("number"))
            .collect();
        assert_eq!(first, vec![1.0, 2.0, 300.0]);
        let sph = [([0.0, 0.0, 400.0], 8.0), ([20.0, 0.0, 410.0], 5.0)];
        let text = spheres(&sph);
        let (el, body) = parse(&text);
        let nv = (RINGS - 1) * SEGMENTS + 2;
        let nf = 2 * SEGMENTS * (RINGS - 1);
        assert_eq!(
            el,
            vec![("vertex".to_string(), 2 * nv), ("face".to_string(), 2 * nf)]
        );
        assert_eq!(body.len(), 2 * nv + 2 * nf);
        // Every vertex of the first sphere lies on it; every face indexes vertices.
        for l in &body[..nv] {
            let v: Vec<f64> = l
                .split_whitespace()
                .take(3)
                .map(|x| x.parse().expect("n"))
                .collect();
            let r = (v[0].powi(2) + v[1].powi(2) + (v[2] - 400.0).powi(2)).sqrt();
            assert!((r - 8.0).abs() < 1e-2, "{r}");
        }
        for l in &body[2 * nv..] {
            let f: Vec<usize> = l
                .split_whitespace()
                .map(|x| x.parse().expect("n"))
                .collect();
            assert_eq!(f[0], 3);
            assert!(f[1..].iter().all(|&i| i < 2 * nv));
        }
    }
}
