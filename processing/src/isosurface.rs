//! Isosurfaces of a phase's volume by marching tetrahedra.
//!
//! Why tetrahedra and not marching cubes: each grid cube is cut into the same six
//! tetrahedra around its main diagonal (the Kuhn triangulation), so neighbouring cubes
//! share every face diagonal and the surface is closed without marching cubes'
//! 256-case table and its ambiguous faces. A tetrahedron has only three cases (one,
//! three or two corners inside), and each triangle's winding follows from the
//! tetrahedron's corner positions (which never degenerate), not from the interpolated
//! vertices: the winding stays outward even where a vertex lands on a grid node. The
//! price is about twice the triangles of marching cubes, which a 24 × 9 × 89 grid does
//! not notice.
//!
//! A node is inside when its value is at or above the level (the occupancy rule of
//! [`ScanVolume::occupancy`]); missing points count as empty (0), and the grid is padded
//! with one layer of empty nodes so a surface that reaches the grid's edge is closed
//! there. Vertices are shared between triangles (one per grid edge crossed), so the
//! mesh is watertight by index. Triangles are wound counter-clockwise seen from outside
//! in the mesh's own coordinates: with the right-hand rule `(b − a) × (c − a)` points
//! out of the enclosed volume. The volume's frame is left-handed (see
//! [`crate::voxels`]); [`Mesh::right_handed`] gives the mesh a right-handed viewer wants.

use crate::volume::ScanVolume;
use crate::voxels::vine_position_mm;
use std::collections::HashMap;
use vinescan_protocol::config::ProcessingConfig;

/// A triangle mesh.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Mesh {
    /// Vertex positions, mm.
    pub vertices: Vec<[f64; 3]>,
    /// Vertex indices, counter-clockwise seen from outside (see the module docs).
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// Whether every edge is shared by exactly two triangles which run along it in
    /// opposite directions (closed, consistently wound); an empty mesh is closed.
    pub fn is_closed(&self) -> bool {
        let mut directed: HashMap<(u32, u32), u32> = HashMap::new();
        for t in &self.triangles {
            for k in 0..3 {
                *directed.entry((t[k], t[(k + 1) % 3])).or_default() += 1;
            }
        }
        directed
            .iter()
            .all(|(&(a, b), &n)| n == 1 && directed.get(&(b, a)) == Some(&1))
    }

    /// The signed volume enclosed, mm³, by the divergence theorem (positive for an
    /// outward-wound closed mesh).
    pub fn enclosed_volume_mm3(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.vertices[i as usize]);
                dot(a, cross(b, c)) / 6.0
            })
            .sum()
    }

    /// The mesh with z negated and every triangle's winding reversed, so that it stays
    /// outward: the same surface in a right-handed frame (see [`crate::voxels`]).
    pub fn right_handed(&self) -> Mesh {
        Mesh {
            vertices: self.vertices.iter().map(|v| [v[0], v[1], -v[2]]).collect(),
            triangles: self.triangles.iter().map(|t| [t[0], t[2], t[1]]).collect(),
        }
    }
}

/// A scalar field on a regular grid: node `(i, j, k)` is at
/// `origin + (i·step[0], j·step[1], k·step[2])` (a step may be negative) and holds
/// `values[i + dims[0]·(j + dims[1]·k)]`, `None` for a missing node.
#[derive(Debug, Clone, PartialEq)]
pub struct ScalarGrid {
    /// Nodes per axis.
    pub dims: [usize; 3],
    /// Position of node (0, 0, 0), mm.
    pub origin: [f64; 3],
    /// Node spacing per axis, mm.
    pub step: [f64; 3],
    /// Values, x fastest.
    pub values: Vec<Option<f64>>,
}

impl ScalarGrid {
    /// The value at a node index that may be one outside the grid (the padding): 0 there
    /// and for a missing node.
    fn value(&self, i: isize, j: isize, k: isize) -> f64 {
        let [nx, ny, nz] = self.dims.map(|d| d as isize);
        if i < 0 || j < 0 || k < 0 || i >= nx || j >= ny || k >= nz {
            return 0.0;
        }
        let at = (i + nx * (j + ny * k)) as usize;
        self.values.get(at).copied().flatten().unwrap_or(0.0)
    }

    fn position(&self, n: [isize; 3]) -> [f64; 3] {
        std::array::from_fn(|a| self.origin[a] + n[a] as f64 * self.step[a])
    }
}

/// Which scalar field of a phase an isosurface is drawn on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IsoField {
    /// The mean RMS.
    Mean,
    /// The mean RMS with moving voxels set to 0: the variance-filtered volume.
    Filtered,
}

/// The scalar grid of phase `phase` of `volume` in the `vine` frame of [`crate::voxels`]
/// (x, y opposite the gantry position, z the bin depth), `None` for a phase the volume
/// does not have.
pub fn phase_grid(
    volume: &ScanVolume,
    phase: usize,
    cfg: &ProcessingConfig,
    field: IsoField,
) -> Option<ScalarGrid> {
    let ph = volume.phases.get(phase)?;
    let rule = volume.occupancy(cfg);
    let nz = volume.depths_mm.len();
    let [ox, oy] = volume.grid_origin_mm();
    let origin = vine_position_mm(ox, oy, volume.depths_mm.first().copied().unwrap_or(0.0));
    let mut values = vec![None; volume.nx * volume.ny * nz];
    for (gi, p) in ph.points.iter().enumerate() {
        let Some(p) = p else { continue };
        for k in 0..nz {
            let (m, v) = p.profile.bin(k);
            let value = if field == IsoField::Filtered && rule.moving(v) {
                0.0
            } else {
                m
            };
            if let Some(slot) = values.get_mut(gi + volume.nx * volume.ny * k) {
                *slot = Some(value);
            }
        }
    }
    Some(ScalarGrid {
        dims: [volume.nx, volume.ny, nz],
        origin,
        step: [-volume.step_x_mm, -volume.step_y_mm, volume.bin_mm],
        values,
    })
}

/// The isosurface of phase `phase` at `level` (default: the occupancy level
/// `occupancy_threshold × max mean`), an empty mesh for a phase the volume does not have.
pub fn phase_isosurface(
    volume: &ScanVolume,
    phase: usize,
    cfg: &ProcessingConfig,
    field: IsoField,
    level: Option<f64>,
) -> Mesh {
    let level = level.unwrap_or_else(|| volume.occupancy(cfg).level);
    phase_grid(volume, phase, cfg, field)
        .map(|g| marching_tetrahedra(&g, level))
        .unwrap_or_default()
}

/// The six tetrahedra of a cube around its diagonal 000–111 (corners as bit offsets
/// x = 1, y = 2, z = 4): one per order of the axes.
const KUHN: [[usize; 4]; 6] = [
    [0, 1, 3, 7],
    [0, 1, 5, 7],
    [0, 2, 3, 7],
    [0, 2, 6, 7],
    [0, 4, 5, 7],
    [0, 4, 6, 7],
];

/// The surface where `grid` crosses `level`, inside being `value ≥ level`. A level at
/// or below 0 (nothing occupied by the rule) or not finite gives an empty mesh.
pub fn marching_tetrahedra(grid: &ScalarGrid, level: f64) -> Mesh {
    let mut mesh = Mesh::default();
    if !(level.is_finite() && level > 0.0) || grid.dims.contains(&0) {
        return mesh;
    }
    let [nx, ny, nz] = grid.dims.map(|d| d as isize);
    let mut edges: HashMap<(usize, usize), u32> = HashMap::new();
    let id = |n: [isize; 3]| -> usize {
        ((n[0] + 1) + (nx + 2) * ((n[1] + 1) + (ny + 2) * (n[2] + 1))) as usize
    };
    for k in -1..nz {
        for j in -1..ny {
            for i in -1..nx {
                let corner = |c: usize| -> [isize; 3] {
                    [
                        i + (c & 1) as isize,
                        j + (c >> 1 & 1) as isize,
                        k + (c >> 2 & 1) as isize,
                    ]
                };
                let values: [f64; 8] = std::array::from_fn(|c| {
                    let n = corner(c);
                    grid.value(n[0], n[1], n[2])
                });
                let inside = values.map(|v| v >= level);
                if inside.iter().all(|&b| b) || inside.iter().all(|&b| !b) {
                    continue;
                }
                for tet in KUHN {
                    let nodes = tet.map(corner);
                    let vals = tet.map(|c| values[c]);
                    let ins = tet.map(|c| inside[c]);
                    let mut edge_vertex = |a: usize, b: usize| -> u32 {
                        let key = (
                            id(nodes[a]).min(id(nodes[b])),
                            id(nodes[a]).max(id(nodes[b])),
                        );
                        *edges.entry(key).or_insert_with(|| {
                            let (pa, pb) = (grid.position(nodes[a]), grid.position(nodes[b]));
                            let t = (level - vals[a]) / (vals[b] - vals[a]);
                            let t = if t.is_finite() {
                                t.clamp(0.0, 1.0)
                            } else {
                                0.5
                            };
                            mesh.vertices
                                .push(std::array::from_fn(|x| pa[x] + t * (pb[x] - pa[x])));
                            (mesh.vertices.len() - 1) as u32
                        })
                    };
                    let corners = nodes.map(|n| grid.position(n));
                    let (inner, outer): (Vec<usize>, Vec<usize>) = (0..4).partition(|&c| ins[c]);
                    match (inner.len(), outer.len()) {
                        (1, 3) | (3, 1) => {
                            let lone_inside = inner.len() == 1;
                            let (lone, others) = if lone_inside {
                                (inner[0], outer)
                            } else {
                                (outer[0], inner)
                            };
                            let [a, mut b, mut c] = [others[0], others[1], others[2]];
                            // Outward: away from a lone inside corner, towards a lone
                            // outside one.
                            let n = cross(sub(corners[b], corners[a]), sub(corners[c], corners[a]));
                            let away = dot(n, sub(corners[a], corners[lone])) > 0.0;
                            if away != lone_inside {
                                std::mem::swap(&mut b, &mut c);
                            }
                            let tri = [
                                edge_vertex(lone, a),
                                edge_vertex(lone, b),
                                edge_vertex(lone, c),
                            ];
                            mesh.triangles.push(tri);
                        }
                        (2, 2) => {
                            let (i0, i1) = (inner[0], inner[1]);
                            let (mut o0, mut o1) = (outer[0], outer[1]);
                            // The quad i0o0 → i0o1 → i1o1 → i1o0, wound by its
                            // midpoint parallelogram's normal against inside → outside.
                            let mid = |a: usize, b: usize| {
                                std::array::from_fn::<f64, 3, _>(|x| {
                                    0.5 * (corners[a][x] + corners[b][x])
                                })
                            };
                            let n =
                                cross(sub(mid(i0, o1), mid(i0, o0)), sub(mid(i1, o0), mid(i0, o0)));
                            let out = sub(mid(o0, o1), mid(i0, i1));
                            if dot(n, out) < 0.0 {
                                std::mem::swap(&mut o0, &mut o1);
                            }
                            let q = [
                                edge_vertex(i0, o0),
                                edge_vertex(i0, o1),
                                edge_vertex(i1, o1),
                                edge_vertex(i1, o0),
                            ];
                            mesh.triangles.push([q[0], q[1], q[2]]);
                            mesh.triangles.push([q[0], q[2], q[3]]);
                        }
                        _ => {}
                    }
                }
            }
        }
    }
    mesh
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pipeline::PointProfile;
    use crate::volume::PointVoxels;
    use std::f64::consts::PI;

    /// A field falling linearly from 1 at `centre` to 0 at `2r`: its 0.5 level is the
    /// sphere of radius `r`.
    fn sphere(dims: [usize; 3], step: [f64; 3], centre: [f64; 3], r: f64) -> ScalarGrid {
        let origin = [0.0; 3];
        let mut values = Vec::new();
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    let p = [i as f64 * step[0], j as f64 * step[1], k as f64 * step[2]];
                    let d = dot(sub(p, centre), sub(p, centre)).sqrt();
                    values.push(Some((1.0 - d / (2.0 * r)).max(0.0)));
                }
            }
        }
        ScalarGrid {
            dims,
            origin,
            step,
            values,
        }
    }

    #[test]
    fn a_sphere_gives_a_closed_outward_mesh_of_its_volume() {
        // Fine and isotropic; then coarse and anisotropic like the scan grid
        // (20 × 50 × 10 mm) with x and y reflected like the vine frame.
        for (dims, step, centre, r, tol) in [
            (
                [25, 25, 25],
                [5.0, 5.0, 5.0],
                [61.0, 59.0, 60.0],
                40.0,
                0.03,
            ),
            (
                [16, 8, 30],
                [-20.0, -50.0, 10.0],
                [-161.0, -190.0, 152.0],
                120.0,
                0.1,
            ),
        ] {
            let g = sphere(dims, step, centre, r);
            let m = marching_tetrahedra(&g, 0.5);
            assert!(!m.triangles.is_empty());
            assert!(m.is_closed(), "{step:?}");
            let v = m.enclosed_volume_mm3();
            let want = 4.0 / 3.0 * PI * r * r * r;
            assert!(
                ((v - want) / want).abs() < tol,
                "{step:?}: {v} mm³ against {want}"
            );
            // Every vertex is on the sphere to within a grid step.
            let worst = m
                .vertices
                .iter()
                .map(|p| (dot(sub(*p, centre), sub(*p, centre)).sqrt() - r).abs())
                .fold(0.0, f64::max);
            let coarsest = step.iter().map(|s| s.abs()).fold(0.0, f64::max);
            assert!(worst < coarsest, "{worst}");
            // Right-handed: same volume, still outward.
            let rh = m.right_handed();
            assert!(rh.is_closed());
            assert!((rh.enclosed_volume_mm3() - v).abs() < 1e-6 * v);
        }
    }

    #[test]
    fn a_field_filling_the_grid_is_closed_by_the_padding() {
        let g = ScalarGrid {
            dims: [3, 2, 4],
            origin: [0.0; 3],
            step: [1.0; 3],
            values: vec![Some(1.0); 24],
        };
        let m = marching_tetrahedra(&g, 0.5);
        assert!(m.is_closed());
        // Between the nodes' box (2 × 1 × 3) and the box half a step beyond (3 × 2 × 4).
        let v = m.enclosed_volume_mm3();
        assert!(v > 6.0 && v < 24.0, "{v}");
    }

    #[test]
    fn an_empty_field_and_missing_points_give_no_triangles() {
        let mut g = ScalarGrid {
            dims: [4, 4, 4],
            origin: [0.0; 3],
            step: [1.0; 3],
            values: vec![Some(0.1); 64],
        };
        assert!(marching_tetrahedra(&g, 0.5).triangles.is_empty());
        g.values = vec![None; 64];
        assert!(marching_tetrahedra(&g, 0.5).triangles.is_empty());
        // One node occupied, its neighbour missing: a closed blob around it alone.
        g.values[21] = Some(1.0);
        let m = marching_tetrahedra(&g, 0.5);
        assert!(!m.triangles.is_empty() && m.is_closed());
        assert!(marching_tetrahedra(&g, 0.0).triangles.is_empty());
    }

    #[test]
    fn phase_isosurface_drops_moving_voxels_when_filtered() {
        let cfg = ProcessingConfig {
            range_min_mm: 500.0,
            range_max_mm: 600.0,
            ..ProcessingConfig::default()
        };
        let mut v = ScanVolume::new(3, 3, 20.0, 50.0, &cfg, &["p".into()]);
        let n = v.depths_mm.len();
        for gi in 0..9 {
            let mut mean = vec![0.0; n];
            let mut var = vec![0.0; n];
            if gi == 4 {
                mean[2] = 1.0; // still
                mean[6] = 1.0;
                var[6] = 0.9; // moving
            }
            v.phases[0].points[gi] = Some(PointVoxels {
                x_mm: 100.0 + (gi % 3) as f64 * 20.0,
                y_mm: 300.0 + (gi / 3) as f64 * 50.0,
                profile: PointProfile {
                    mean_rms: mean,
                    variance: var,
                    speed_of_sound_m_s: 345.0,
                },
            });
        }
        let mean = phase_isosurface(&v, 0, &cfg, IsoField::Mean, None);
        let filtered = phase_isosurface(&v, 0, &cfg, IsoField::Filtered, None);
        assert!(mean.is_closed() && filtered.is_closed());
        let (vm, vf) = (mean.enclosed_volume_mm3(), filtered.enclosed_volume_mm3());
        assert!(vf > 0.0 && (vm - 2.0 * vf).abs() < 1e-6 * vm, "{vm} {vf}");
        // The blob sits opposite the centre point's gantry position, at its depth.
        let c = filtered
            .vertices
            .iter()
            .fold([0.0; 3], |s, p| [s[0] + p[0], s[1] + p[1], s[2] + p[2]])
            .map(|s| s / filtered.vertices.len() as f64);
        assert!(
            (c[0] + 120.0).abs() < 1e-6 && (c[1] + 350.0).abs() < 1e-6,
            "{c:?}"
        );
        assert!((c[2] - v.depths_mm[2]).abs() < 1e-6, "{c:?}");
        assert!(phase_isosurface(&v, 1, &cfg, IsoField::Mean, None)
            .triangles
            .is_empty());
    }
}
