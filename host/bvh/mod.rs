//! BVH construction (obvhs) and flattening into the GPU layout (`layout::BvhNode`).
//! Knows nothing of Vulkan: it produces plain arrays that `render` uploads.

pub mod cwbvh;

use crate::layout::{BvhNode, LEAF_BIT, LEAF_COUNT_SHIFT, MAX_LEAF_FIRST, MAX_LEAF_PRIMS};
use crate::shaders::BvhShape;
use obvhs::aabb::Aabb;
use obvhs::bvh2::Bvh2;
use obvhs::BvhBuildParams;
use std::time::{Duration, Instant};

/// The obvhs builder presets, fastest build to best tree.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum BvhPreset {
    FastestBuild,
    VeryFastBuild,
    FastBuild,
    #[default]
    MediumBuild,
    SlowBuild,
    VerySlowBuild,
}

impl BvhPreset {
    pub fn params(self) -> BvhBuildParams {
        let mut p = match self {
            BvhPreset::FastestBuild => BvhBuildParams::fastest_build(),
            BvhPreset::VeryFastBuild => BvhBuildParams::very_fast_build(),
            BvhPreset::FastBuild => BvhBuildParams::fast_build(),
            BvhPreset::MediumBuild => BvhBuildParams::medium_build(),
            BvhPreset::SlowBuild => BvhBuildParams::slow_build(),
            BvhPreset::VerySlowBuild => BvhBuildParams::very_slow_build(),
        };
        p.max_prims_per_leaf = p.max_prims_per_leaf.min(MAX_LEAF_PRIMS);
        p
    }
}

/// A flattened BVH: nodes with both children's boxes, and the order in which the
/// primitives must be laid out so that each leaf's are contiguous.
#[derive(Clone, Debug, Default)]
pub struct FlatBvh {
    pub nodes: Vec<BvhNode>,
    pub root: u32,                 // child word of the root
    pub depth: u32,                // depth of the deepest leaf (root = 0)
    pub primitive_order: Vec<u32>, // slot i of the primitive buffer holds primitive_order[i]
    pub build_time: Duration,      // obvhs build and flattening
}

impl FlatBvh {
    pub fn shape(&self) -> BvhShape {
        BvhShape { root: self.root, depth: self.depth }
    }
}

struct Bounded(Aabb);

/// The boxes as obvhs's builders take them.
fn bounded(boxes: &[([f32; 3], [f32; 3])]) -> Vec<Bounded> {
    boxes.iter().map(|(lo, hi)| Bounded(Aabb::new(glam::Vec3A::from(*lo), glam::Vec3A::from(*hi)))).collect()
}

impl obvhs::Boundable for Bounded {
    fn aabb(&self) -> Aabb {
        self.0
    }
}

fn leaf_word(first: u32, count: u32) -> u32 {
    debug_assert!((1..=MAX_LEAF_PRIMS).contains(&count));
    assert!(first < MAX_LEAF_FIRST, "BVH leaf index {first} exceeds the GPU encoding");
    LEAF_BIT | ((count - 1) << LEAF_COUNT_SHIFT) | first
}

/// Build a BVH over boxes. `boxes` must not be empty; boxes may be degenerate (points).
pub fn build(boxes: &[([f32; 3], [f32; 3])], preset: BvhPreset) -> FlatBvh {
    let start = Instant::now();
    assert!(!boxes.is_empty(), "build a BVH only for a kind that is present");
    let bvh = obvhs::bvh2::builder::build_bvh2(&bounded(boxes), preset.params(), &mut Duration::default());
    let mut flat = flatten(&bvh);
    flat.build_time = start.elapsed();
    flat
}

/// Flatten an obvhs BVH2 into inner nodes holding both children, in depth-first order.
fn flatten(bvh: &Bvh2) -> FlatBvh {
    let src = &bvh.nodes;
    let mut flat = FlatBvh { primitive_order: bvh.primitive_indices.clone(), ..Default::default() };
    if src[0].is_leaf() {
        flat.root = leaf_word(src[0].first_index, src[0].prim_count);
        return flat;
    }
    // Where a node's child word goes: (parent node, is the right child); None for the root.
    type Slot = Option<(usize, bool)>;
    // Depth-first: (obvhs node, depth, slot).
    let mut todo: Vec<(usize, u32, Slot)> = vec![(0, 0, None)];
    while let Some((i, depth, parent)) = todo.pop() {
        let n = &src[i];
        let word = if n.is_leaf() {
            flat.depth = flat.depth.max(depth);
            leaf_word(n.first_index, n.prim_count)
        } else {
            let index = flat.nodes.len();
            let (l, r) = (n.first_index as usize, n.first_index as usize + 1);
            let (la, ra) = (src[l].aabb(), src[r].aabb());
            flat.nodes.push(BvhNode {
                left_min: la.min.into(),
                left_max: la.max.into(),
                right_min: ra.min.into(),
                right_max: ra.max.into(),
                ..Default::default()
            });
            todo.push((r, depth + 1, Some((index, true))));
            todo.push((l, depth + 1, Some((index, false))));
            index as u32
        };
        match parent {
            None => flat.root = word,
            Some((p, false)) => flat.nodes[p].left = word,
            Some((p, true)) => flat.nodes[p].right = word,
        }
    }
    flat
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every primitive is reachable exactly once, and every child box contains its subtree.
    fn check(flat: &FlatBvh, boxes: &[([f32; 3], [f32; 3])]) {
        let mut seen = vec![0u32; boxes.len()];
        fn visit(
            flat: &FlatBvh,
            word: u32,
            bound: Option<([f32; 3], [f32; 3])>,
            boxes: &[([f32; 3], [f32; 3])],
            seen: &mut [u32],
            depth: u32,
        ) {
            assert!(depth <= flat.depth);
            if word & LEAF_BIT != 0 {
                let first = word & (MAX_LEAF_FIRST - 1);
                let count = ((word >> LEAF_COUNT_SHIFT) & 15) + 1;
                for slot in first..first + count {
                    let p = flat.primitive_order[slot as usize] as usize;
                    seen[p] += 1;
                    if let Some((lo, hi)) = bound {
                        for k in 0..3 {
                            assert!(lo[k] <= boxes[p].0[k] && boxes[p].1[k] <= hi[k]);
                        }
                    }
                }
                return;
            }
            let n = flat.nodes[word as usize];
            visit(flat, n.left, Some((n.left_min, n.left_max)), boxes, seen, depth + 1);
            visit(flat, n.right, Some((n.right_min, n.right_max)), boxes, seen, depth + 1);
        }
        visit(flat, flat.root, None, boxes, &mut seen, 0);
        assert!(seen.iter().all(|&s| s == 1), "each primitive in exactly one leaf");
    }

    fn grid(n: usize) -> Vec<([f32; 3], [f32; 3])> {
        (0..n)
            .map(|i| {
                let p = [(i % 17) as f32, (i / 17 % 13) as f32, (i / 221) as f32];
                (p, [p[0] + 0.5, p[1] + 0.5, p[2] + 0.5])
            })
            .collect()
    }

    #[test]
    fn one_primitive_is_a_leaf_root() {
        let boxes = grid(1);
        let flat = build(&boxes, BvhPreset::MediumBuild);
        assert!(flat.nodes.is_empty());
        assert_eq!(flat.root & LEAF_BIT, LEAF_BIT);
        check(&flat, &boxes);
    }

    #[test]
    fn every_preset_covers_every_primitive() {
        let boxes = grid(5000);
        for preset in [BvhPreset::FastestBuild, BvhPreset::MediumBuild, BvhPreset::VerySlowBuild] {
            let flat = build(&boxes, preset);
            check(&flat, &boxes);
            assert!(flat.depth > 0 && flat.depth < 64);
        }
    }

    #[test]
    fn degenerate_and_coincident_boxes() {
        let boxes: Vec<_> = (0..100).map(|_| ([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])).collect();
        let flat = build(&boxes, BvhPreset::MediumBuild);
        check(&flat, &boxes);
    }
}
