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
//! The algorithm is union-find with path halving over pixels sorted by depth (a counting
//! sort: depths are 16-bit), linear in the number of pixels but for the sort's 64 Ki
//! buckets.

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
    order: Vec<u32>,
    counts: Vec<u32>,
    /// Per pixel of the map padded by one pixel on every side, together so that a
    /// pixel's neighbours are a few cache lines.
    cells: Vec<Cell>,
    /// Per root: whether it was born only because a depth step cut it off from a nearer
    /// neighbour (not a local minimum of the map: never reported as a peak).
    cut_born: Vec<bool>,
}

/// One pixel of the sweep.
#[derive(Debug, Clone, Copy)]
struct Cell {
    /// Its parent in the union-find ([`NONE`] until the sweep adds it).
    parent: u32,
    /// Its depth (0 on the padding).
    depth: u16,
    /// If it is a root: the farthest depth in its component so far.
    last: u16,
}

const NONE: u32 = u32::MAX;

impl PeakFinder {
    /// An empty finder.
    pub fn new() -> Self {
        Self::default()
    }

    fn find(&mut self, mut x: u32) -> u32 {
        loop {
            let p = self.cells[x as usize].parent;
            if p == x {
                return x;
            }
            let gp = self.cells[p as usize].parent;
            self.cells[x as usize].parent = gp;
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
        let padded = (w + 2).saturating_mul(h + 2);
        if depth.len() != n || mask.is_some_and(|m| m.len() != n) || padded >= NONE as usize {
            return Vec::new();
        }
        let valid = |i: usize| depth[i] != 0 && mask.is_none_or(|m| m[i]);
        // Counting sort of the valid pixels by depth; stable, so ties keep pixel order.
        self.counts.clear();
        self.counts.resize(usize::from(u16::MAX) + 2, 0);
        for (i, &d) in depth.iter().enumerate() {
            if valid(i) {
                self.counts[usize::from(d) + 1] += 1;
            }
        }
        for k in 1..self.counts.len() {
            self.counts[k] += self.counts[k - 1];
        }
        let total = self.counts[self.counts.len() - 1] as usize;
        self.order.clear();
        self.order.resize(total, 0);
        // The sweep holds padded indices (below), row by row.
        let pw = w + 2;
        for (i, &d) in depth.iter().enumerate() {
            if valid(i) {
                let slot = &mut self.counts[usize::from(d)];
                self.order[*slot as usize] = ((i / w + 1) * pw + i % w + 1) as u32;
                *slot += 1;
            }
        }
        // Union-find over a grid padded by one pixel on every side, so that the eight
        // neighbours of any pixel are fixed offsets and the border is never added.
        let padded = pw * (h + 2);
        self.cells.clear();
        self.cells.resize(
            padded,
            Cell {
                parent: NONE,
                depth: 0,
                last: 0,
            },
        );
        self.cut_born.clear();
        self.cut_born.resize(padded, false);
        for (row, line) in depth.chunks_exact(w.max(1)).enumerate() {
            let start = (row + 1) * pw + 1;
            for (cell, &d) in self.cells[start..start + w].iter_mut().zip(line) {
                cell.depth = d;
            }
        }
        let offsets = [
            -(pw as isize) - 1,
            -(pw as isize),
            -(pw as isize) + 1,
            -1,
            1,
            pw as isize - 1,
            pw as isize,
            pw as isize + 1,
        ];
        let mut peaks = Vec::new();
        for k in 0..self.order.len() {
            let x = self.order[k] as usize;
            let d = self.cells[x].depth;
            // The distinct roots of the neighbours already added (at most 8): the
            // oldest lives on, the others die here.
            let mut roots = [NONE; 8];
            let mut count = 0;
            let mut cut = false;
            for off in offsets {
                let ni = x.wrapping_add_signed(off);
                let n = self.cells[ni];
                if n.parent == NONE {
                    continue;
                }
                // Neighbours added before are at most as deep as x.
                if max_step.is_some_and(|m| d - n.depth > m) {
                    cut = true;
                    continue;
                }
                let r = self.find(ni as u32);
                if !roots[..count].contains(&r) {
                    roots[count] = r;
                    count += 1;
                }
            }
            let roots = &roots[..count];
            let mut root = NONE;
            for &r in roots {
                if root == NONE || self.older(r, root) {
                    root = r;
                }
            }
            for &young in roots.iter().filter(|&&r| r != root) {
                if !self.cut_born[young as usize] {
                    peaks.push(self.peak(young, pw, u32::from(d)));
                }
                self.cells[young as usize].parent = root;
            }
            if root == NONE {
                // A new component: a peak is born at x (its depth is the birth),
                // unless only a step cut x off from a nearer neighbour.
                self.cells[x].parent = x as u32;
                self.cells[x].last = d;
                self.cut_born[x] = cut;
            } else {
                self.cells[x].parent = root;
                self.cells[root as usize].last = d;
            }
        }
        // Peaks that never died: the persistence of their whole region.
        for k in 0..self.order.len() {
            let x = self.order[k] as usize;
            if self.cells[x].parent == x as u32 && !self.cut_born[x] {
                let far = u32::from(self.cells[x].last);
                peaks.push(self.peak(x as u32, pw, far));
            }
        }
        peaks.retain(|p| p.persistence >= min_persistence);
        peaks.sort_by_key(|p| (p.depth, p.v, p.u));
        peaks
    }

    /// Whether root `a` was born before root `b` (nearer, or as near and earlier; the
    /// padded index orders pixels as the unpadded one does). A component born at a
    /// step cut is younger than any true peak's.
    fn older(&self, a: u32, b: u32) -> bool {
        let key = |r: u32| (self.cut_born[r as usize], self.cells[r as usize].depth, r);
        key(a) < key(b)
    }

    /// The peak of the component rooted at padded index `root`, dying at `dies_at`.
    fn peak(&self, root: u32, pw: usize, dies_at: u32) -> DepthPeak {
        let i = root as usize;
        let d = self.cells[i].depth;
        DepthPeak {
            u: (i % pw - 1) as u32,
            v: (i / pw - 1) as u32,
            depth: d,
            persistence: dies_at.saturating_sub(u32::from(d)),
        }
    }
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
