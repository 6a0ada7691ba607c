//! Where a peak's own surface drops away to a deeper one (not in the thesis): the edge
//! filter's idea applied to depth steps inside the kept region.
//!
//! The thesis's edge filter drops peaks near the edge of the kept mask, because a
//! surface that ends there (a leaf, the rim of the bunch) can have its nearest point
//! at the end, which is a peak of the map but not the top of a berry. A surface can
//! also end at a step down to something behind it that is still within range: a leaf
//! in front of the bunch, whose nearest point lies on its own outline. [`DropOff`]
//! finds, for one peak, the pixels of its own surface near it (reached from the peak
//! through kept neighbours no more than `jump` apart in depth) and whether any of them
//! has a kept neighbour more than `jump` deeper within the filter's radius. A step up
//! to a nearer surface (a berry in front hiding part of this one) is not a drop and
//! does not count. Pixels outside the kept mask are left to the edge filter.

/// Reusable state of [`DropOff::clear_of_drops`].
#[derive(Debug, Default)]
pub struct DropOff {
    /// Per pixel: the call that last reached it.
    seen: Vec<u32>,
    call: u32,
    queue: Vec<(i64, i64)>,
}

impl DropOff {
    /// A new search.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether no pixel nearer than `radius_px` to (`u`, `v`) is a drop from the
    /// peak's surface (module docs): a kept pixel more than `jump` deeper than a kept
    /// neighbour that the surface reaches. `depth` and `kept` are `w` × `h` planes;
    /// others, or a pixel off the image, give false.
    #[allow(clippy::too_many_arguments)]
    pub fn clear_of_drops(
        &mut self,
        depth: &[u16],
        kept: &[bool],
        (w, h): (usize, usize),
        (u, v): (usize, usize),
        radius_px: f32,
        jump: u16,
    ) -> bool {
        let n = w.saturating_mul(h);
        if depth.len() != n || kept.len() != n || u >= w || v >= h {
            return false;
        }
        if radius_px <= 0.0 {
            return true;
        }
        if self.seen.len() != n || self.call == u32::MAX {
            self.seen.clear();
            self.seen.resize(n, 0);
            self.call = 0;
        }
        self.call += 1;
        let call = self.call;
        let (u0, v0) = (u as i64, v as i64);
        let r2 = f64::from(radius_px) * f64::from(radius_px);
        let near = |x: i64, y: i64| (((x - u0).pow(2) + (y - v0).pow(2)) as f64) < r2;
        let jump = i32::from(jump);
        self.queue.clear();
        self.queue.push((u0, v0));
        self.seen[v * w + u] = call;
        while let Some((x, y)) = self.queue.pop() {
            let d = i32::from(depth[y as usize * w + x as usize]);
            for (dx, dy) in [
                (-1, -1),
                (0, -1),
                (1, -1),
                (-1, 0),
                (1, 0),
                (-1, 1),
                (0, 1),
                (1, 1),
            ] {
                let (qx, qy) = (x + dx, y + dy);
                if qx < 0 || qy < 0 || qx >= w as i64 || qy >= h as i64 || !near(qx, qy) {
                    continue;
                }
                let j = qy as usize * w + qx as usize;
                if !kept[j] || depth[j] == 0 {
                    continue;
                }
                let dq = i32::from(depth[j]);
                if dq - d > jump {
                    return false;
                }
                if (dq - d).abs() <= jump && self.seen[j] != call {
                    self.seen[j] = call;
                    self.queue.push((qx, qy));
                }
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_maps::map;

    #[test]
    fn a_surface_ending_at_a_deeper_one_is_a_drop_a_nearer_one_is_not() {
        let (w, h) = (30, 20);
        let kept = vec![true; w * h];
        // A leaf at 300 over a bunch at 340: its left edge at u = 10.
        let leaf = map(w, h, 340, |u, _| (u >= 10).then_some(300));
        let mut d = DropOff::new();
        assert!(!d.clear_of_drops(&leaf, &kept, (w, h), (12, 10), 7.0, 3));
        assert!(d.clear_of_drops(&leaf, &kept, (w, h), (18, 10), 7.0, 3));
        // Seen from the deeper side the step goes up to a nearer surface: no drop.
        assert!(d.clear_of_drops(&leaf, &kept, (w, h), (8, 10), 7.0, 3));
        // A step within `jump` is the same surface.
        let gentle = map(w, h, 302, |u, _| (u >= 10).then_some(300));
        assert!(d.clear_of_drops(&gentle, &kept, (w, h), (12, 10), 7.0, 3));
        // A drop the surface does not reach (behind a pixel left out) does not count,
        // nor does one beyond the radius.
        let mut cut = kept.clone();
        (0..h).for_each(|v| cut[v * w + 11] = false);
        let shelf = map(w, h, 300, |u, _| (u < 10).then_some(340));
        assert!(d.clear_of_drops(&shelf, &cut, (w, h), (14, 10), 7.0, 3));
        assert!(!d.clear_of_drops(&shelf, &kept, (w, h), (14, 10), 7.0, 3));
        assert!(d.clear_of_drops(&shelf, &kept, (w, h), (14, 10), 4.0, 3));
        // Bad sizes and pixels off the image give false; radius 0 asks nothing.
        assert!(!d.clear_of_drops(&leaf[1..], &kept, (w, h), (12, 10), 7.0, 3));
        assert!(!d.clear_of_drops(&leaf, &kept, (w, h), (30, 10), 7.0, 3));
        assert!(d.clear_of_drops(&leaf, &kept, (w, h), (12, 10), 0.0, 3));
    }
}
