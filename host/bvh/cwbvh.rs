//! The compressed 8-wide BVH (CWBVH) of Ylitie, Karras and Laine (2017, "Efficient
//! incoherent ray traversal on GPUs through compressed wide BVHs") over triangle boxes:
//! obvhs builds it (`obvhs::cwbvh`, the same builder presets as the BVH2), then every
//! node's quantization grid is redone here so that each child box, decoded in f32 exactly
//! as lib/cwbvh.wgsl decodes it, contains the child's contents. Knows nothing of Vulkan.

use super::BvhPreset;
use crate::layout::CwNode;
use crate::shaders::BvhShape;
use obvhs::cwbvh::node::CwBvhNode;
use std::time::{Duration, Instant};

const _: () = assert!(size_of::<CwBvhNode>() == size_of::<CwNode>());

/// A CWBVH ready for the GPU: nodes (the root is node 0) and the primitive order.
#[derive(Clone, Debug, Default)]
pub struct FlatCwbvh {
    pub nodes: Vec<CwNode>,
    pub depth: u32,                // depth of the deepest node (root = 0)
    pub primitive_order: Vec<u32>, // slot i of the primitive buffer holds primitive_order[i]
    pub build_time: Duration,      // obvhs build and re-quantization
}

impl FlatCwbvh {
    /// Entries the traversal's node-group stack needs. A group is pushed only when a
    /// node's children are entered while some of its hit inner children remain, so the
    /// stack holds at most one group per node on the path from the root, and a node
    /// with inner children lies at depth <= depth - 1: `depth` entries suffice.
    pub fn stack_size(&self) -> u32 {
        self.depth.max(1)
    }

    /// The shape the shader composer needs: the root (node 0) and the stack size.
    pub fn shape(&self) -> BvhShape {
        BvhShape { root: 0, depth: self.stack_size() }
    }
}

/// Build a CWBVH over boxes. `boxes` must not be empty; boxes may be degenerate (points).
pub fn build(boxes: &[([f32; 3], [f32; 3])], preset: BvhPreset) -> FlatCwbvh {
    let start = Instant::now();
    assert!(!boxes.is_empty(), "build a BVH only for a kind that is present");
    // obvhs keeps leaves of at most 3 primitives (the node's 3-bit unary count).
    let bvh = obvhs::cwbvh::builder::build_cwbvh(super::bounded(boxes), preset.params(), &mut Duration::default());
    let slots: Vec<([f32; 3], [f32; 3])> = bvh.primitive_indices.iter().map(|&i| boxes[i as usize]).collect();
    let mut nodes = bvh.nodes;
    requantize(&mut nodes, 0, &slots);
    FlatCwbvh {
        depth: depth(&nodes, 0),
        nodes: nodes.iter().map(|n| bytemuck::cast(*n)).collect(),
        primitive_order: bvh.primitive_indices,
        build_time: start.elapsed(),
    }
}

fn depth(nodes: &[CwBvhNode], i: usize) -> u32 {
    let n = &nodes[i];
    (0..8)
        .filter(|&c| !n.is_child_empty(c) && !n.is_leaf(c))
        .map(|c| 1 + depth(nodes, n.child_node_index(c) as usize))
        .max()
        .unwrap_or(0)
}

/// The grid step 2^(byte - 127) of a node axis.
fn step(byte: u8) -> f32 {
    f32::from_bits(u32::from(byte) << 23)
}

/// A grid plane as the shader computes it: p + q * step, one f32 rounding (q * step is
/// exact: q has 8 bits and step is a power of two, so a fused multiply-add gives the same).
pub fn plane(p: f32, q: u8, byte: u8) -> f32 {
    p + f32::from(q) * step(byte)
}

/// The smallest exponent byte (1..=254) whose grid reaches `max` from `p` in 255 steps.
fn grid_exponent(p: f32, max: f32) -> u8 {
    let guess = ((max - p) / 255.0).max(f32::MIN_POSITIVE);
    let mut b = ((guess.to_bits() >> 23) as u8).clamp(1, 254);
    while b < 254 && plane(p, 255, b) < max {
        b += 1;
    }
    while b > 1 && plane(p, 255, b - 1) >= max {
        b -= 1;
    }
    b
}

/// The largest q with plane(q) <= lo (q = 0 qualifies: p <= lo).
fn quantize_down(p: f32, lo: f32, b: u8) -> u8 {
    let mut q = ((lo - p) / step(b)).floor().clamp(0.0, 255.0) as u8;
    while q > 0 && plane(p, q, b) > lo {
        q -= 1;
    }
    while q < 255 && plane(p, q + 1, b) <= lo {
        q += 1;
    }
    q
}

/// The smallest q with plane(q) >= hi (q = 255 qualifies by the choice of exponent).
fn quantize_up(p: f32, hi: f32, b: u8) -> u8 {
    let mut q = ((hi - p) / step(b)).ceil().clamp(0.0, 255.0) as u8;
    while q < 255 && plane(p, q, b) < hi {
        q += 1;
    }
    while q > 0 && plane(p, q - 1, b) >= hi {
        q -= 1;
    }
    q
}

type Bounds = ([f32; 3], [f32; 3]);

fn union(a: Bounds, b: Bounds) -> Bounds {
    (std::array::from_fn(|k| a.0[k].min(b.0[k])), std::array::from_fn(|k| a.1[k].max(b.1[k])))
}

/// Redo node i's grid (p, e) and its children's bytes from the exact bounds of their
/// contents (`slots`: primitive boxes in slot order); returns node i's exact bounds.
/// obvhs's own rounding of (child - p) / step can land one step inside a child's box;
/// here every decoded plane is checked in the shader's arithmetic.
fn requantize(nodes: &mut [CwBvhNode], i: usize, slots: &[Bounds]) -> Bounds {
    let n = nodes[i];
    let mut child: [Option<Bounds>; 8] = [None; 8];
    for (c, b) in child.iter_mut().enumerate() {
        if n.is_child_empty(c) {
            continue;
        }
        *b = Some(if n.is_leaf(c) {
            let (first, count) = n.child_primitives(c);
            slots[first as usize..(first + count) as usize].iter().copied().reduce(union).expect("leaf has primitives")
        } else {
            requantize(nodes, n.child_node_index(c) as usize, slots)
        });
    }
    let total = child.iter().flatten().copied().reduce(union).expect("node has children");
    let node = &mut nodes[i];
    node.p = glam::Vec3::from(total.0);
    for k in 0..3 {
        node.e[k] = grid_exponent(total.0[k], total.1[k]);
    }
    for (c, b) in child.iter().enumerate() {
        let Some((lo, hi)) = b else { continue };
        let (p, e) = (total.0, node.e);
        node.child_min_x[c] = quantize_down(p[0], lo[0], e[0]);
        node.child_min_y[c] = quantize_down(p[1], lo[1], e[1]);
        node.child_min_z[c] = quantize_down(p[2], lo[2], e[2]);
        node.child_max_x[c] = quantize_up(p[0], hi[0], e[0]);
        node.child_max_y[c] = quantize_up(p[1], hi[1], e[1]);
        node.child_max_z[c] = quantize_up(p[2], hi[2], e[2]);
    }
    total
}

/// Byte `c` of a pair of little-endian words (a `CwNode` per-child field).
pub fn child_byte(w: [u32; 2], c: usize) -> u8 {
    (w[c / 4] >> (8 * (c % 4))) as u8
}

/// Child c's box as lib/cwbvh.wgsl decodes it; None for an empty slot.
pub fn child_box(n: &CwNode, c: usize) -> Option<Bounds> {
    if child_byte(n.child_meta, c) == 0 {
        return None;
    }
    let e = |k: u32| (n.e_imask >> (8 * k)) as u8;
    let lo = [
        plane(n.p[0], child_byte(n.lo_x, c), e(0)),
        plane(n.p[1], child_byte(n.lo_y, c), e(1)),
        plane(n.p[2], child_byte(n.lo_z, c), e(2)),
    ];
    let hi = [
        plane(n.p[0], child_byte(n.hi_x, c), e(0)),
        plane(n.p[1], child_byte(n.hi_y, c), e(1)),
        plane(n.p[2], child_byte(n.hi_z, c), e(2)),
    ];
    Some((lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shader's traversal with every box hit (lib/cwbvh.wgsl, bit for bit): returns
    /// the primitive ranges (first, count) it tests and the deepest its stack went.
    fn traverse_all(flat: &FlatCwbvh, oct_inv: u32) -> (Vec<(u32, u32)>, u32) {
        let mut tested = vec![];
        let mut stack: Vec<[u32; 2]> = vec![];
        let mut deepest = 0;
        let mut group = [0u32, 0x8000_0000];
        let mut prims = [0u32, 0];
        loop {
            while prims[1] != 0 {
                let h = 31 - prims[1].leading_zeros();
                let below = !prims[1] & ((1 << h) - 1);
                let l = if below == 0 { 0 } else { 32 - below.leading_zeros() };
                prims[1] &= (1u32 << l).wrapping_sub(1);
                tested.push((prims[0] + l, h - l + 1));
            }
            if group[1] & 0xff00_0000 == 0 {
                let Some(g) = stack.pop() else { break };
                group = g;
            }
            let bit = 31 - group[1].leading_zeros();
            group[1] &= !(1 << bit);
            let slot = (bit - 24) ^ oct_inv;
            let index = group[0] + (group[1] & !(u32::MAX << slot)).count_ones();
            if group[1] & 0xff00_0000 != 0 {
                stack.push(group);
                deepest = deepest.max(stack.len() as u32);
            }
            let n = flat.nodes[index as usize];
            let mut mask = 0u32;
            for c in 0..8u32 {
                let meta = u32::from(child_byte(n.child_meta, c as usize));
                if meta == 0 {
                    continue;
                }
                if (n.e_imask >> (24 + c)) & 1 != 0 {
                    mask |= 1 << (24 + (c ^ oct_inv));
                } else {
                    mask |= (meta >> 5) << (meta & 31);
                }
            }
            group = [n.child_base, (mask & 0xff00_0000) | (n.e_imask >> 24)];
            prims = [n.prim_base, mask & 0x00ff_ffff];
        }
        (tested, deepest)
    }

    /// Every primitive is tested exactly once whichever the ray octant, the stack stays
    /// within its size, and every decoded child box contains its contents.
    fn check(flat: &FlatCwbvh, boxes: &[Bounds]) {
        let mut order = flat.primitive_order.clone();
        order.sort_unstable();
        assert_eq!(order, (0..boxes.len() as u32).collect::<Vec<_>>(), "primitive_order is a permutation");
        for oct_inv in 0..8 {
            let (tested, deepest) = traverse_all(flat, oct_inv);
            let mut seen = vec![0; boxes.len()];
            for (first, count) in tested {
                for s in first..first + count {
                    seen[s as usize] += 1;
                }
            }
            assert!(seen.iter().all(|&s| s == 1), "each slot tested once (octant {oct_inv})");
            assert!(deepest <= flat.stack_size(), "stack {deepest} > {}", flat.stack_size());
        }
        fn contents(flat: &FlatCwbvh, boxes: &[Bounds], i: usize, depth: u32) -> Bounds {
            assert!(depth <= flat.depth);
            let n = flat.nodes[i];
            let mut total: Option<Bounds> = None;
            for c in 0..8 {
                let Some((lo, hi)) = child_box(&n, c) else { continue };
                let meta = u32::from(child_byte(n.child_meta, c));
                let inside = if (n.e_imask >> (24 + c)) & 1 != 0 {
                    let rank = (n.e_imask >> 24 & ((1 << c) - 1)).count_ones();
                    contents(flat, boxes, (n.child_base + rank) as usize, depth + 1)
                } else {
                    let first = n.prim_base + (meta & 31);
                    (first..first + (meta >> 5).count_ones())
                        .map(|s| boxes[flat.primitive_order[s as usize] as usize])
                        .reduce(union)
                        .unwrap()
                };
                for k in 0..3 {
                    assert!(lo[k] <= inside.0[k] && inside.1[k] <= hi[k], "child {c} of node {i}, axis {k}");
                }
                total = Some(total.map_or(inside, |t| union(t, inside)));
            }
            total.unwrap()
        }
        contents(flat, boxes, 0, 0);
    }

    struct Rng(u64);
    impl Rng {
        fn f(&mut self) -> f32 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (self.0 >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    fn soup(n: usize, scale: f32, offset: f32) -> Vec<Bounds> {
        let mut r = Rng(n as u64);
        (0..n)
            .map(|_| {
                let lo: [f32; 3] = std::array::from_fn(|_| offset + r.f() * scale);
                let hi = std::array::from_fn(|k| lo[k] + r.f() * scale * 0.01);
                (lo, hi)
            })
            .collect()
    }

    #[test]
    fn one_primitive() {
        let boxes = soup(1, 1.0, 0.0);
        let flat = build(&boxes, BvhPreset::MediumBuild);
        assert_eq!(flat.nodes.len(), 1);
        assert_eq!(flat.depth, 0);
        check(&flat, &boxes);
    }

    #[test]
    fn every_preset_covers_every_primitive() {
        for preset in [BvhPreset::FastestBuild, BvhPreset::MediumBuild, BvhPreset::VerySlowBuild] {
            for (n, scale, offset) in [(9, 1.0, 0.0), (5000, 10.0, -5.0), (3000, 1e-3, 1e4), (2000, 1e5, 3e6)] {
                let boxes = soup(n, scale, offset);
                let flat = build(&boxes, preset);
                // Deep trees are allowed (coarse Morton codes over nearly coincident boxes
                // give chains): the stack is sized from the depth.
                check(&flat, &boxes);
            }
        }
    }

    #[test]
    fn nine_primitives_have_inner_and_leaf_children() {
        let boxes = soup(64, 1.0, 0.0);
        let flat = build(&boxes, BvhPreset::MediumBuild);
        let root = flat.nodes[0];
        assert!(root.e_imask >> 24 != 0, "the root has inner children");
        assert!(flat.depth >= 1);
        check(&flat, &boxes);
    }

    #[test]
    fn degenerate_and_coincident_boxes() {
        let boxes: Vec<_> = (0..100).map(|_| ([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])).collect();
        let flat = build(&boxes, BvhPreset::MediumBuild);
        check(&flat, &boxes);
        let flat_plane: Vec<_> =
            soup(500, 1.0, 0.0).into_iter().map(|(lo, hi)| ([lo[0], 0.0, lo[2]], [hi[0], 0.0, hi[2]])).collect();
        check(&build(&flat_plane, BvhPreset::MediumBuild), &flat_plane);
    }

    #[test]
    fn decoded_planes_are_conservative() {
        // Worst cases for the grid: p of large magnitude, contents a hair inside a plane.
        for (p, max) in [(1e6f32, 1e6 + 0.37), (-3.5, 7.25), (0.0, 0.0), (1.0, 1.0 + f32::EPSILON), (-1e-30, 1e-30)] {
            let b = grid_exponent(p, max);
            assert!(plane(p, 255, b) >= max && (b == 1 || plane(p, 255, b - 1) < max));
            for t in [0.0f32, 0.1, 0.5, 0.999, 1.0] {
                let x = p + (max - p) * t;
                let x = x.clamp(p, max);
                let (lo, hi) = (quantize_down(p, x, b), quantize_up(p, x, b));
                assert!(plane(p, lo, b) <= x && x <= plane(p, hi, b), "{p} {max} {x}");
                assert!(lo == 255 || plane(p, lo + 1, b) > x);
                assert!(hi == 0 || plane(p, hi - 1, b) < x);
            }
        }
    }
}
