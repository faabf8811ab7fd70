//! Ray reordering for query batches: the rays are traced in an order sorted by where they
//! enter and where they leave the scene's box, so that the lanes of one SIMD step of the
//! intersect kernel (lavapipe's subgroup is 8 of them) hold rays that walk the same nodes
//! of the BVH, and neighbouring steps read the same nodes from cache. The hits go back in
//! the caller's order. Each ray is traced as it would be alone: the order changes the
//! speed, never a hit.
//!
//! The key is the ray's direction octant, then the Morton codes of the cells (of a grid
//! of `2^b` per axis over the scene's box) of its entry and exit points. `b` grows with
//! the batch so that a key's cell holds some tens of rays (docs/benchmarks.md, "Ray
//! reordering", has the trials: origin-and-direction keys gained less).

use crate::layout::Ray;
use rayon::prelude::*;

/// Cells per axis (as bits) of the entry and exit grids for a batch of `n` rays: about
/// 36 * 16^b occupied (entry, exit) pairs of surface cells, for some 16 rays each.
pub fn grid_bits(n: usize) -> u32 {
    let pairs = n as f64 / (36.0 * 16.0);
    if pairs <= 1.0 {
        return 1;
    }
    (pairs.log2() / 4.0).round().clamp(1.0, 4.0) as u32
}

/// Spreads the low 10 bits of `v` to every third bit.
fn spread3(v: u32) -> u32 {
    let mut x = v & 0x3ff;
    x = (x | (x << 16)) & 0x0300_00ff;
    x = (x | (x << 8)) & 0x0300_f00f;
    x = (x | (x << 4)) & 0x030c_30c3;
    x = (x | (x << 2)) & 0x0924_9249;
    x
}

fn morton3(q: [u32; 3]) -> u32 {
    spread3(q[0]) << 2 | spread3(q[1]) << 1 | spread3(q[2])
}

/// The cells of the scene's box (padded): `2^bits` per axis.
struct Grid {
    lo: [f32; 3],
    hi: [f32; 3],
    scale: [f32; 3], // cells per unit, less one: the top cell holds the box's far faces
    bits: u32,
}

impl Grid {
    /// `2^bits` cells per axis over the box (`lo`, `hi`), padded: a flat box (one
    /// triangle in a plane) still spans its cells.
    fn new(lo: [f32; 3], hi: [f32; 3], bits: u32) -> Grid {
        let pad = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max).max(1e-30) * 1e-3;
        let (lo, hi) = (lo.map(|x| x - pad), hi.map(|x| x + pad));
        Grid { lo, hi, scale: std::array::from_fn(|a| ((1u32 << bits) - 1) as f32 / (hi[a] - lo[a])), bits }
    }

    /// The key of the rays that miss the box: the largest.
    fn miss(&self) -> u32 {
        u32::MAX >> (29 - 6 * self.bits)
    }

    /// The sort key of `r` (of `3 + 6 * bits` bits).
    fn key(&self, r: &Ray) -> u32 {
        let (d, o) = (r.dir, r.origin);
        let octant = u32::from(d[0] < 0.0) << 2 | u32::from(d[1] < 0.0) << 1 | u32::from(d[2] < 0.0);
        // The ray's interval inside the box (slabs; a NaN from 0 * inf drops out of min/max).
        let (mut t0, mut t1) = (r.tmin.max(0.0), r.tmax);
        for a in 0..3 {
            let inv = 1.0 / d[a];
            let (ta, tb) = ((self.lo[a] - o[a]) * inv, (self.hi[a] - o[a]) * inv);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
        // Rays that miss the box (or are not finite) go last, together: they cost little.
        if t0.partial_cmp(&t1).is_none_or(|c| c.is_gt()) || !o.iter().chain(&d).all(|x| x.is_finite()) {
            return self.miss();
        }
        let top = ((1u32 << self.bits) - 1) as f32;
        let cell = |t: f32| {
            let t = if t.is_finite() { t } else { 0.0 };
            morton3(std::array::from_fn(|a| ((o[a] + d[a] * t - self.lo[a]) * self.scale[a]).clamp(0.0, top) as u32))
        };
        (octant << (3 * self.bits) | cell(t0)) << (3 * self.bits) | cell(t1)
    }
}

/// The order in which to trace `rays` through a scene inside the box (`lo`, `hi`):
/// `order[k]` is the index of the ray to trace k-th, equal keys in the given order. None
/// when the given order is as coherent already: at least half of the rays that pass
/// through the box share a key with the next (camera rays in row order), where sorting
/// would cost more than it gains.
pub fn order(rays: &[Ray], lo: [f32; 3], hi: [f32; 3]) -> Option<Vec<u32>> {
    assert!(rays.len() <= u32::MAX as usize, "ray indices are u32");
    let grid = Grid::new(lo, hi, grid_bits(rays.len()));
    if coherent(rays, &grid) {
        return None;
    }
    let keyed = rays.par_iter().enumerate().with_min_len(4096).map(|(i, r)| u64::from(grid.key(r)) << 32 | i as u64);
    Some(radix_sort_high(keyed.collect(), 3 + 6 * grid.bits).into_iter().map(|k| k as u32).collect())
}

/// Whether at least half of the rays that pass through the box share their key with the
/// next ray, judged on up to 64 runs of 256 neighbours spread over the batch.
fn coherent(rays: &[Ray], grid: &Grid) -> bool {
    let (runs, run) = (64, 256);
    let miss = grid.miss();
    let (mut inside, mut same) = (0, 0);
    for k in 0..runs {
        let start = rays.len().saturating_sub(run) * k / (runs - 1);
        let keys: Vec<u32> = rays[start..(start + run).min(rays.len())].iter().map(|r| grid.key(r)).collect();
        inside += keys.iter().filter(|&&k| k != miss).count();
        same += keys.windows(2).filter(|w| w[0] == w[1] && w[0] != miss).count();
        if start + run >= rays.len() {
            break;
        }
    }
    2 * same >= inside.saturating_sub(1)
}

/// `items` stably sorted by their bits 32..32 + `key_bits` (LSD radix, at most 14 bits
/// a pass).
fn radix_sort_high(mut items: Vec<u64>, key_bits: u32) -> Vec<u64> {
    let passes = key_bits.div_ceil(14).max(1);
    let digit = key_bits.div_ceil(passes);
    let mask = (1u64 << digit) - 1;
    let mut out = vec![0u64; items.len()];
    for p in 0..passes {
        let shift = 32 + p * digit;
        let mut start = vec![0usize; 1 << digit];
        for &x in &items {
            start[((x >> shift) & mask) as usize] += 1;
        }
        let mut sum = 0;
        for s in &mut start {
            (*s, sum) = (sum, sum + *s);
        }
        for &x in &items {
            let d = ((x >> shift) & mask) as usize;
            out[start[d]] = x;
            start[d] += 1;
        }
        std::mem::swap(&mut items, &mut out);
    }
    items
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ray(origin: [f32; 3], dir: [f32; 3]) -> Ray {
        Ray { origin, tmin: 0.0, dir, tmax: f32::INFINITY }
    }

    #[test]
    fn spread_and_morton() {
        assert_eq!(spread3(0b111), 0b1001001);
        assert_eq!(morton3([1, 0, 0]), 0b100);
        assert_eq!(morton3([0, 0, 1]), 0b001);
        assert_eq!(morton3([1023, 1023, 1023]), (1u32 << 30) - 1);
    }

    #[test]
    fn grid_grows_with_the_batch() {
        assert_eq!(grid_bits(0), 1);
        assert_eq!(grid_bits(1000), 1);
        assert_eq!(grid_bits(1_000_000), 3);
        assert_eq!(grid_bits(usize::MAX >> 8), 4);
        let sizes = [10, 1 << 12, 1 << 16, 1 << 20, 1 << 24, 1 << 30];
        assert!(sizes.windows(2).all(|w| grid_bits(w[0]) <= grid_bits(w[1])));
    }

    #[test]
    fn radix_sort_is_stable_and_sorted() {
        let mut state = 7u64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            state >> 40
        };
        for key_bits in [3, 9, 15, 27] {
            let items: Vec<u64> = (0..5000u64).map(|i| (next() & ((1 << key_bits) - 1)) << 32 | i).collect();
            let mut expected = items.clone();
            expected.sort_by_key(|x| x >> 32); // stable: equal keys keep their index order
            assert_eq!(radix_sort_high(items, key_bits), expected);
        }
    }

    #[test]
    fn order_is_a_stable_permutation_by_key() {
        let rays: Vec<Ray> = (0..2000)
            .map(|i| {
                let f = i as f32;
                ray([f.sin() * 3.0, f.cos() * 3.0, (f * 0.37).sin()], [-f.sin(), -(f * 1.1).cos(), (f * 0.7).cos()])
            })
            .collect();
        let order = order(&rays, [-1.0; 3], [1.0; 3]).expect("incoherent rays are sorted");
        let mut seen = order.clone();
        seen.sort_unstable();
        assert_eq!(seen, (0..2000).collect::<Vec<u32>>());
        let grid = Grid::new([-1.0; 3], [1.0; 3], grid_bits(rays.len()));
        let sorted: Vec<u32> = order.iter().map(|&i| grid.key(&rays[i as usize])).collect();
        assert!(sorted.windows(2).all(|w| w[0] <= w[1]), "keys come in order");
        assert!(sorted.windows(2).zip(order.windows(2)).all(|(k, i)| k[0] < k[1] || i[0] < i[1]), "stable");
    }

    #[test]
    fn coherent_rays_keep_their_order() {
        // A camera's rows of pixels: neighbours enter and leave the box in the same cells.
        let rays: Vec<Ray> = (0..200 * 200)
            .map(|i| {
                let (x, y) = ((i % 200) as f32 / 200.0 - 0.5, (i / 200) as f32 / 200.0 - 0.5);
                ray([0.0, 0.0, 3.0], [x, y, -1.0])
            })
            .collect();
        assert_eq!(order(&rays, [-1.0; 3], [1.0; 3]), None);
        assert_eq!(order(&[], [-1.0; 3], [1.0; 3]), None);
    }

    #[test]
    fn rays_missing_the_box_and_odd_rays_go_last() {
        let grid = Grid { lo: [-1.0; 3], hi: [1.0; 3], scale: [1.5; 3], bits: 2 };
        let last = grid.key(&ray([5.0, 5.0, 5.0], [1.0, 0.0, 0.0]));
        let nan = grid.key(&ray([f32::NAN, 0.0, 0.0], [1.0, 0.0, 0.0]));
        let empty = grid.key(&Ray { origin: [0.0; 3], tmin: 1.0, dir: [1.0, 0.0, 0.0], tmax: 0.5 });
        let through = grid.key(&ray([-3.0, 0.0, 0.0], [1.0, 0.0, 0.0]));
        let zero_dir = grid.key(&ray([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]));
        assert_eq!(last, (1 << (3 + 6 * 2)) - 1);
        assert_eq!(nan, last);
        assert_eq!(empty, last);
        assert!(through < last && zero_dir <= last);
        // Through the middle along +x: entry cell (0, y, z), exit cell (3, y, z).
        assert_eq!(through & 0b111111, morton3([3, 1, 1]));
        assert_eq!(through >> 6 & 0b111111, morton3([0, 1, 1]));
    }
}
