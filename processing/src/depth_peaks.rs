//! Berry candidates in a depth map: every local extremum towards the camera with its
//! 0-dimensional persistence (thesis ch. 4 §3; FACTS.md "Berry detection and sizing").
//!
//! A time-of-flight camera sees each berry as a pointed peak towards the camera (light
//! scatters inside the berry), so berries are the depth map's local minima. Their
//! persistence says how far each one stands out: sweep a level from near to far, adding
//! pixels in order of depth; a pixel with no earlier neighbour starts a component (a
//! peak is born at its depth); when components meet, the one born later dies (the
//! elder rule) and its persistence is the depth where it met an older one minus its own
//! depth. A peak that never meets an older one (the nearest of a connected region of
//! valid pixels) has the persistence of its whole region: the region's farthest depth
//! minus its own.
//!
//! Conventions, chosen here (the thesis does not spell them out):
//! - Pixels are 8-connected; pixels without depth (0) or masked out are not part of
//!   the map, so separate regions never merge.
//! - Optionally (`max_step`, not in the thesis) two neighbours are connected only
//!   where their depths differ by at most `max_step`: a depth jump, such as the edge
//!   where a berry hides part of the one behind it, then separates the two surfaces as
//!   a hole would, and the berry behind keeps the persistence of its own visible part
//!   instead of dying where its surface meets the nearer berry's edge. The cut changes
//!   when peaks die, never where they are: a peak is still a local minimum of the
//!   whole map. A component that starts only because a step cut its first pixel off
//!   from a nearer neighbour is not a peak; it is younger than every peak (it dies
//!   first when it meets one) and is never reported.
//! - Ties in depth are broken by pixel index (row-major): of two equal depths the
//!   earlier pixel counts as nearer, so a flat plateau has one peak, not many.
//! - Persistence is in depth units (the frame's `depth_unit_mm` per count).
//!
//! The algorithm gives the same answer as that sweep without visiting pixels in depth
//! order (which reads the map at random and was most of a frame's time). Every pixel
//! points to its nearest connected neighbour that is nearer than itself; a pixel with
//! none is a local minimum, and each pixel belongs to the basin of the minimum its
//! chain of pointers ends at. A basin's pixels are connected to its minimum through
//! nearer pixels, so in the sweep they join its component as they are added; only
//! where two basins touch can components meet, at the deeper of the two pixels. So
//! the sweep reduces to a union-find over basins, merging along their boundaries in
//! order of depth (a counting sort: depths are 16-bit), with the elder rule. Every pass
//! over the pixels runs in raster order.

/// One peak of the depth map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthPeak {
    /// Column, px.
    pub u: u32,
    /// Row, px.
    pub v: u32,
    /// Depth at the peak, in depth units.
    pub depth: u16,
    /// Persistence, in depth units.
    pub persistence: u32,
}

/// Reusable buffers for [`depth_peaks`], so that a stream of frames allocates once.
#[derive(Debug, Default)]
pub struct PeakFinder {
    /// The map padded by one pixel on every side: depth where the pixel is part of the
    /// map, 0 elsewhere, so that the eight neighbours of any pixel are fixed offsets.
    depth: Vec<u16>,
    /// Per padded pixel: its nearest connected nearer neighbour, itself at a local
    /// minimum; then its basin.
    down: Vec<u32>,
    basin: Vec<u32>,
    /// Per basin.
    basins: Vec<Basin>,
    /// Where two basins touch: the deeper pixel's depth, and the two basins.
    joins: Vec<(u16, u32, u32)>,
    /// The joins sorted by depth (indices into `joins`), and the counting sort's buckets.
    order: Vec<u32>,
    counts: Vec<u32>,
    /// Local minima whose nearer neighbours are all cut off by a step.
    cut_minima: Vec<u32>,
    /// Pointers followed while labelling one chain.
    chain: Vec<u32>,
    /// Pass 1's keys of one row.
    row_keys: RowKeys,
}

/// One basin, and the union-find of the merge.
#[derive(Debug, Clone, Copy)]
struct Basin {
    /// The local minimum's padded index and depth.
    root: u32,
    depth: u16,
    /// The farthest depth in the basin, then in its merged component.
    far: u16,
    /// Born only because a depth step cut its minimum off from a nearer neighbour (not
    /// a local minimum of the map: never reported as a peak).
    cut_born: bool,
    parent: u32,
}

const NONE: u32 = u32::MAX;

impl PeakFinder {
    /// An empty finder.
    pub fn new() -> Self {
        Self::default()
    }

    fn find(&mut self, mut x: u32) -> u32 {
        loop {
            let p = self.basins[x as usize].parent;
            if p == x {
                return x;
            }
            let gp = self.basins[p as usize].parent;
            self.basins[x as usize].parent = gp;
            x = gp;
        }
    }

    /// Every peak of `depth` (row-major, `width` × `height`) with persistence of at
    /// least `min_persistence`, nearest first. A pixel is part of the map where its
    /// depth is non-zero and, if `mask` is given, `mask` is true; with `max_step`,
    /// neighbours whose depths differ by more are not connected (module docs). A
    /// `depth` (or `mask`) of the wrong size gives no peaks.
    pub fn find_peaks(
        &mut self,
        depth: &[u16],
        mask: Option<&[bool]>,
        width: u32,
        height: u32,
        min_persistence: u32,
        max_step: Option<u16>,
    ) -> Vec<DepthPeak> {
        let (w, h) = (width as usize, height as usize);
        let n = w.saturating_mul(h);
        let pw = w + 2;
        let padded = pw.saturating_mul(h + 2);
        if depth.len() != n || mask.is_some_and(|m| m.len() != n) || padded >= NONE as usize {
            return Vec::new();
        }
        if n == 0 {
            return Vec::new();
        }
        self.depth.clear();
        self.depth.resize(padded, 0);
        for (row, line) in depth.chunks_exact(w).enumerate() {
            let start = (row + 1) * pw + 1;
            let dst = &mut self.depth[start..start + w];
            match mask {
                Some(m) => {
                    let keep = &m[row * w..(row + 1) * w];
                    for ((d, &s), &k) in dst.iter_mut().zip(line).zip(keep) {
                        *d = if k { s } else { 0 };
                    }
                }
                None => dst.copy_from_slice(line),
            }
        }
        let step = max_step.unwrap_or(u16::MAX);
        self.down.clear();
        self.down.resize(padded, NONE);
        self.cut_minima.clear();
        point_down(
            &self.depth,
            pw,
            step,
            &mut self.down,
            &mut self.cut_minima,
            &mut self.row_keys,
        );
        self.basins.clear();
        self.basin.clear();
        self.basin.resize(padded, NONE);
        self.joins.clear();
        label_and_join(
            &self.depth,
            &self.down,
            pw,
            step,
            &mut self.basin,
            &mut self.basins,
            &mut self.joins,
            &mut self.chain,
        );
        for &x in &self.cut_minima {
            let id = self.basin[x as usize];
            self.basins[id as usize].cut_born = true;
        }
        // Counting sort of the joins by depth.
        self.counts.clear();
        self.counts.resize(usize::from(u16::MAX) + 2, 0);
        for j in &self.joins {
            self.counts[usize::from(j.0) + 1] += 1;
        }
        for k in 1..self.counts.len() {
            self.counts[k] += self.counts[k - 1];
        }
        self.order.clear();
        self.order.resize(self.joins.len(), 0);
        for (i, j) in self.joins.iter().enumerate() {
            let slot = &mut self.counts[usize::from(j.0)];
            self.order[*slot as usize] = i as u32;
            *slot += 1;
        }
        // The merge, nearest join first: the elder basin lives on, the other dies here.
        let mut peaks = Vec::new();
        for k in 0..self.order.len() {
            let (d, a, b) = self.joins[self.order[k] as usize];
            let (ra, rb) = (self.find(a), self.find(b));
            if ra == rb {
                continue;
            }
            let (old, young) = if self.older(ra, rb) {
                (ra, rb)
            } else {
                (rb, ra)
            };
            let y = self.basins[young as usize];
            if !y.cut_born {
                peaks.push(self.peak(young, pw, u32::from(d)));
            }
            let o = &mut self.basins[old as usize];
            o.far = o.far.max(y.far);
            self.basins[young as usize].parent = old;
        }
        // Peaks that never died: the persistence of their whole region.
        for id in 0..self.basins.len() as u32 {
            let b = self.basins[id as usize];
            if b.parent == id && !b.cut_born {
                peaks.push(self.peak(id, pw, u32::from(b.far)));
            }
        }
        peaks.retain(|p| p.persistence >= min_persistence);
        peaks.sort_by_key(|p| (p.depth, p.v, p.u));
        peaks
    }

    /// Whether basin `a` was born before basin `b` (nearer, or as near and earlier). A
    /// component born at a step cut is younger than any true peak's.
    fn older(&self, a: u32, b: u32) -> bool {
        let key = |id: u32| {
            let b = &self.basins[id as usize];
            (b.cut_born, b.depth, b.root)
        };
        key(a) < key(b)
    }

    /// The peak of basin `id`, dying at `dies_at`.
    fn peak(&self, id: u32, pw: usize, dies_at: u32) -> DepthPeak {
        let b = &self.basins[id as usize];
        let i = b.root as usize;
        DepthPeak {
            u: (i % pw - 1) as u32,
            v: (i / pw - 1) as u32,
            depth: b.depth,
            persistence: dies_at.saturating_sub(u32::from(b.depth)),
        }
    }
}

/// Pass 1: each pixel of the padded map `depth` (row length `pw`) points to its nearest
/// connected nearer neighbour, by (depth, index), or to itself at a local minimum;
/// local minima whose nearer neighbours are all cut off by a step (more than `step`
/// apart) are added to `cut_minima`. A row at a time and one neighbour direction at a
/// time, without branches, so that the loops over a row vectorise (with SSE2: the
/// keys are `i32`, whose minimum SSE2 can take with a compare).
fn point_down(
    depth: &[u16],
    pw: usize,
    step: u16,
    down: &mut [u32],
    cut_minima: &mut Vec<u32>,
    rows_buf: &mut RowKeys,
) {
    let rows = depth.len() / pw;
    if pw < 3 {
        return;
    }
    let inner = pw - 2;
    // The eight neighbours in index order around the pixel (slot 4), as (row offset,
    // column offset, slot), offsets from the neighbourhood's top-left corner: of two
    // pixels as deep, the one in the lower slot is the earlier.
    const AROUND: [(usize, usize, i32); 8] = [
        (0, 0, 0),
        (0, 1, 1),
        (0, 2, 2),
        (1, 0, 3),
        (1, 2, 5),
        (2, 0, 6),
        (2, 1, 7),
        (2, 2, 8),
    ];
    let pw_i = pw as isize;
    let slots: [isize; 9] = [
        -pw_i - 1,
        -pw_i,
        -pw_i + 1,
        -1,
        0,
        1,
        pw_i - 1,
        pw_i,
        pw_i + 1,
    ];
    let step = i32::from(step);
    let RowKeys { best, nearest } = rows_buf;
    for row in 1..rows.saturating_sub(1) {
        let line = &depth[row * pw + 1..row * pw + 1 + inner];
        // Only from the row's first pixel with depth to its last (a range mask leaves
        // most of a frame out).
        let Some(lo) = line.iter().position(|&d| d != 0) else {
            continue;
        };
        let hi = line.iter().rposition(|&d| d != 0).map_or(lo, |u| u + 1);
        let mid = &line[lo..hi];
        best.clear();
        best.extend(mid.iter().map(|&d| i32::from(d) << 4 | 4));
        nearest.clear();
        nearest.extend_from_slice(best);
        for (dr, dc, slot) in AROUND {
            let start = (row + dr - 1) * pw + dc + lo;
            let around = &depth[start..start + mid.len()];
            for (((&d, &dq), b), n) in mid
                .iter()
                .zip(around)
                .zip(best.iter_mut())
                .zip(nearest.iter_mut())
            {
                let key = if dq == 0 {
                    i32::MAX
                } else {
                    i32::from(dq) << 4 | slot
                };
                *n = (*n).min(key);
                // Only a nearer neighbour can win; it is connected if the step from
                // it is small enough.
                let connected = i32::from(d) - i32::from(dq) <= step;
                *b = (*b).min(if connected { key } else { i32::MAX });
            }
        }
        let first = row * pw + 1 + lo;
        let out = &mut down[first..first + mid.len()];
        for (u, (((&d, &b), &n), o)) in mid
            .iter()
            .zip(best.iter())
            .zip(nearest.iter())
            .zip(out)
            .enumerate()
        {
            if d == 0 {
                continue;
            }
            let x = first + u;
            *o = x.wrapping_add_signed(slots[(b & 15) as usize]) as u32;
            let own = i32::from(d) << 4 | 4;
            if b == own && n < own {
                cut_minima.push(x as u32);
            }
        }
    }
}

/// Per pixel of one row, for [`point_down`]: the key (depth, slot) of the nearest
/// connected neighbour so far, and of the nearest neighbour.
#[derive(Debug, Default)]
struct RowKeys {
    best: Vec<i32>,
    nearest: Vec<i32>,
}

/// Pass 2, in raster order: each pixel's basin, the end of its chain of `down`
/// pointers (known at once where the chain goes back to a pixel already labelled); and
/// where it touches the basins of the four neighbours labelled before it, the join at
/// the deeper pixel's depth.
#[allow(clippy::too_many_arguments)]
fn label_and_join(
    depth: &[u16],
    down: &[u32],
    pw: usize,
    step: u16,
    basin: &mut [u32],
    basins: &mut Vec<Basin>,
    joins: &mut Vec<(u16, u32, u32)>,
    chain: &mut Vec<u32>,
) {
    let rows = depth.len() / pw;
    for row in 1..rows.saturating_sub(1) {
        for x in row * pw + 1..(row + 1) * pw - 1 {
            let d = depth[x];
            if d == 0 {
                continue;
            }
            let y = down[x] as usize;
            let a = if basin[x] != NONE {
                basin[x]
            } else if y < x {
                let a = basin[y];
                basin[x] = a;
                let b = &mut basins[a as usize];
                b.far = b.far.max(d);
                a
            } else {
                label_chain(x as u32, depth, down, basin, basins, chain)
            };
            for q in [x - pw - 1, x - pw, x - pw + 1, x - 1] {
                let dq = depth[q];
                if dq == 0 || d.abs_diff(dq) > step {
                    continue;
                }
                let b = basin[q];
                if a != b {
                    let join = (d.max(dq), a, b);
                    // Neighbouring pixels along one boundary give the same pair over
                    // and over; the nearer of two such joins is the one that counts.
                    match joins.last_mut() {
                        Some(last) if (last.1, last.2) == (a, b) => last.0 = last.0.min(join.0),
                        _ => joins.push(join),
                    }
                }
            }
        }
    }
}

/// Labels pixel `x` and the unlabelled pixels of its chain of pointers with the basin
/// the chain ends in, making the basin if the chain ends at an unlabelled local
/// minimum; returns the basin.
fn label_chain(
    x: u32,
    depth: &[u16],
    down: &[u32],
    basin: &mut [u32],
    basins: &mut Vec<Basin>,
    chain: &mut Vec<u32>,
) -> u32 {
    chain.clear();
    let mut y = x;
    while basin[y as usize] == NONE && down[y as usize] != y {
        chain.push(y);
        y = down[y as usize];
    }
    let id = if basin[y as usize] == NONE {
        let id = basins.len() as u32;
        let dy = depth[y as usize];
        basins.push(Basin {
            root: y,
            depth: dy,
            far: dy,
            cut_born: false,
            parent: id,
        });
        basin[y as usize] = id;
        id
    } else {
        basin[y as usize]
    };
    let b = &mut basins[id as usize];
    for &c in chain.iter() {
        basin[c as usize] = id;
        b.far = b.far.max(depth[c as usize]);
    }
    id
}

/// [`PeakFinder::find_peaks`] with fresh buffers.
pub fn depth_peaks(
    depth: &[u16],
    mask: Option<&[bool]>,
    width: u32,
    height: u32,
    min_persistence: u32,
    max_step: Option<u16>,
) -> Vec<DepthPeak> {
    PeakFinder::new().find_peaks(depth, mask, width, height, min_persistence, max_step)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::Rng;

    /// The definition, by brute force: a pixel with no nearer 8-neighbour (by depth,
    /// then index) is a peak; it dies at the first pixel, in sweep order, whose addition
    /// connects it to a nearer peak; its persistence is that pixel's depth minus its own,
    /// or its region's farthest depth minus its own if that never happens.
    /// With `max_step`, neighbours whose depths differ by more are not neighbours.
    fn brute_force(depth: &[u16], w: usize, h: usize, max_step: Option<u16>) -> Vec<DepthPeak> {
        let n = w * h;
        let key = |i: usize| (depth[i], i);
        let mut sweep: Vec<usize> = (0..n).filter(|&i| depth[i] != 0).collect();
        sweep.sort_by_key(|&i| key(i));
        let neighbours = |i: usize| {
            let (u, v) = ((i % w) as i64, (i / w) as i64);
            let mut out = Vec::new();
            for dv in -1..=1 {
                for du in -1..=1 {
                    let (nu, nv) = (u + du, v + dv);
                    if (du, dv) != (0, 0) && nu >= 0 && nv >= 0 && nu < w as i64 && nv < h as i64 {
                        let q = nv as usize * w + nu as usize;
                        if max_step.is_none_or(|m| depth[i].abs_diff(depth[q]) <= m) {
                            out.push(q);
                        }
                    }
                }
            }
            out
        };
        // A peak: no nearer 8-neighbour at all, connected or not.
        let is_peak = |p: usize| {
            let (u, v) = ((p % w) as i64, (p / w) as i64);
            !(-1..=1i64).any(|dv| {
                (-1..=1i64).any(|du| {
                    let (nu, nv) = (u + du, v + dv);
                    (du, dv) != (0, 0)
                        && nu >= 0
                        && nv >= 0
                        && nu < w as i64
                        && nv < h as i64
                        && depth[nv as usize * w + nu as usize] != 0
                        && key(nv as usize * w + nu as usize) < key(p)
                })
            })
        };
        let mut peaks = Vec::new();
        for &p in &sweep {
            if !is_peak(p) {
                continue;
            }
            let start = sweep.iter().position(|&x| x == p).unwrap();
            let mut died = None;
            let mut region_far = depth[p];
            for t in start..sweep.len() {
                // The component of p among the first t + 1 pixels of the sweep.
                let added: std::collections::HashSet<usize> = sweep[..=t].iter().copied().collect();
                let mut seen = std::collections::HashSet::from([p]);
                let mut stack = vec![p];
                while let Some(x) = stack.pop() {
                    for q in neighbours(x) {
                        if added.contains(&q) && seen.insert(q) {
                            stack.push(q);
                        }
                    }
                }
                region_far = seen.iter().map(|&x| depth[x]).max().unwrap();
                if seen.iter().any(|&q| key(q) < key(p) && is_peak(q)) {
                    died = Some(depth[sweep[t]]);
                    break;
                }
            }
            let end = died.unwrap_or(region_far);
            peaks.push(DepthPeak {
                u: (p % w) as u32,
                v: (p / w) as u32,
                depth: depth[p],
                persistence: u32::from(end - depth[p]),
            });
        }
        peaks.sort_by_key(|p| (p.depth, p.v, p.u));
        peaks
    }

    #[test]
    fn union_find_agrees_with_the_definition_on_random_images() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        let mut finder = PeakFinder::new();
        for case in 0..400 {
            let (w, h) = (1 + (rng.next() % 9) as usize, 1 + (rng.next() % 9) as usize);
            // Few distinct depths (many ties) and some holes.
            let levels = 2 + rng.next() % 12;
            let depth: Vec<u16> = (0..w * h)
                .map(|_| {
                    if rng.next() % 7 == 0 {
                        0
                    } else {
                        (500 + 10 * (rng.next() % levels)) as u16
                    }
                })
                .collect();
            // Every other case cuts the map at depth steps of more than 10 to 40.
            let step = (case % 2 == 1).then(|| 10 * (1 + (rng.next() % 4) as u16));
            let got = finder.find_peaks(&depth, None, w as u32, h as u32, 0, step);
            let want = brute_force(&depth, w, h, step);
            assert_eq!(got, want, "case {case}: {w}x{h} step {step:?} {depth:?}");
        }
    }

    #[test]
    fn two_berries_on_a_plane_are_two_persistent_peaks() {
        // A plane at 600 mm with two cones towards the camera: 40 mm and 15 mm high.
        let (w, h) = (40usize, 20usize);
        let mut depth = vec![600u16; w * h];
        for (cu, cv, height) in [(10i64, 10i64, 40i64), (30, 10, 15)] {
            for v in 0..h as i64 {
                for u in 0..w as i64 {
                    let r = (((u - cu).pow(2) + (v - cv).pow(2)) as f64).sqrt();
                    let z = 600 - (height - 4 * r as i64).max(0);
                    let i = v as usize * w + u as usize;
                    depth[i] = depth[i].min(z as u16);
                }
            }
        }
        let peaks = depth_peaks(&depth, None, w as u32, h as u32, 5, None);
        assert_eq!(peaks.len(), 2, "{peaks:?}");
        assert_eq!((peaks[0].u, peaks[0].v, peaks[0].depth), (10, 10, 560));
        // The nearest peak owns the region: persistence to its farthest pixel.
        assert_eq!(peaks[0].persistence, 40);
        assert_eq!((peaks[1].u, peaks[1].v, peaks[1].persistence), (30, 10, 15));
        // A higher threshold keeps the big one only; a mask can hide it.
        assert_eq!(
            depth_peaks(&depth, None, w as u32, h as u32, 20, None).len(),
            1
        );
        let mask: Vec<bool> = (0..w * h).map(|i| i % w >= 20).collect();
        let masked = depth_peaks(&depth, Some(&mask), w as u32, h as u32, 5, None);
        assert_eq!(masked.len(), 1);
        assert_eq!((masked[0].u, masked[0].persistence), (30, 15));
    }

    #[test]
    fn a_step_cut_keeps_a_partly_hidden_cone_persistent_and_makes_no_peaks() {
        // One row: a backdrop at 600; cone A (tip 500 at u = 10, rising 4 per px to its
        // rim at 520, 5 px out) in front of cone B (tip 530 at u = 18, rising 2 per px),
        // which A partly hides: from A's rim (520, u = 15) the depth jumps to B (534).
        let w = 30usize;
        let depth: Vec<u16> = (0..w as i64)
            .map(|u| {
                let a = ((u - 10).abs() <= 5).then(|| 500 + 4 * (u - 10).abs());
                let b = ((u - 18).abs() <= 8).then(|| 530 + 2 * (u - 18).abs());
                a.or(b).unwrap_or(600) as u16
            })
            .collect();
        let peak = |v: &[DepthPeak], u: u32| *v.iter().find(|p| p.u == u).unwrap();
        let without = depth_peaks(&depth, None, w as u32, 1, 1, None);
        // Uncut, B dies where its side meets A's rim (534), A owns the whole row.
        assert_eq!(peak(&without, 18).persistence, 4);
        assert_eq!(peak(&without, 10).persistence, 100);
        // Cut at steps over 8: B keeps its own visible side (546 − 530), A its own cone.
        let with = depth_peaks(&depth, None, w as u32, 1, 1, Some(8));
        assert_eq!(peak(&with, 18).persistence, 16, "{with:?}");
        assert_eq!(peak(&with, 10).persistence, 20, "{with:?}");
        // The backdrop, cut off from the cones, is no peak (its plateau's first pixel
        // has persistence 0 either way): the cut makes none.
        assert_eq!(with.len(), 2, "{with:?}");
        assert_eq!(without.len(), 2, "{without:?}");
    }

    #[test]
    fn holes_plateaus_and_bad_sizes() {
        // A flat plateau is one peak; zero depth is not part of the map.
        let flat = vec![700u16; 12];
        let p = depth_peaks(&flat, None, 4, 3, 0, None);
        assert_eq!(p.len(), 1);
        assert_eq!((p[0].u, p[0].v, p[0].persistence), (0, 0, 0));
        assert!(depth_peaks(&[0; 12], None, 4, 3, 0, None).is_empty());
        // Two regions split by a column of holes never merge.
        let split = [500, 0, 520, 510, 0, 530];
        let p = depth_peaks(&split, None, 3, 2, 0, None);
        assert_eq!(p.len(), 2);
        assert!(depth_peaks(&[1, 2, 3], None, 2, 2, 0, None).is_empty());
        assert!(depth_peaks(&[1; 4], Some(&[true]), 2, 2, 0, None).is_empty());
    }
}
