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

/// A box as obvhs's builders take it, read in place from the caller's slice.
#[derive(bytemuck::TransparentWrapper)]
#[repr(transparent)]
struct Bounded(([f32; 3], [f32; 3]));

/// The boxes as obvhs's builders take them, without a copy.
fn bounded(boxes: &[([f32; 3], [f32; 3])]) -> &[Bounded] {
    bytemuck::TransparentWrapper::wrap_slice(boxes)
}

impl obvhs::Boundable for Bounded {
    fn aabb(&self) -> Aabb {
        let (lo, hi) = self.0;
        Aabb::new(glam::Vec3A::from(lo), glam::Vec3A::from(hi))
    }
}

fn leaf_word(first: u32, count: u32) -> u32 {
    debug_assert!((1..=MAX_LEAF_PRIMS).contains(&count));
    assert!(first < MAX_LEAF_FIRST, "BVH leaf index {first} exceeds the GPU encoding");
    LEAF_BIT | ((count - 1) << LEAF_COUNT_SHIFT) | first
}

/// A leaf word's first primitive slot and primitive count (`leaf_word` undone).
pub fn leaf_range(word: u32) -> (u32, u32) {
    debug_assert!(word & LEAF_BIT != 0);
    (word & (MAX_LEAF_FIRST - 1), ((word >> LEAF_COUNT_SHIFT) & (MAX_LEAF_PRIMS - 1)) + 1)
}

/// Build a BVH over boxes. `boxes` must not be empty; boxes may be degenerate (points).
///
/// The presets that run no reinsertion after obvhs's leaf collapse (`fast-build` and
/// faster) collapse while flattening instead (`flatten`): the same rule on the same tree,
/// without obvhs's rewrite of the whole BVH. On a 1M-triangle `very-fast-build` tree, 2
/// cores, obvhs's collapse and a flattening took 106-144 ms, `flatten` alone 30-41 ms
/// (medians of 7). The other presets run obvhs's own pipeline, whose second reinsertion
/// needs the collapsed tree.
pub fn build(boxes: &[([f32; 3], [f32; 3])], preset: BvhPreset) -> FlatBvh {
    let start = Instant::now();
    assert!(!boxes.is_empty(), "build a BVH only for a kind that is present");
    let params = preset.params();
    let prims = bounded(boxes);
    let mut flat = if params.reinsertion_batch_ratio * params.post_collapse_reinsertion_batch_ratio_multiplier > 0.0 {
        // obvhs collapsed the leaves already: flatten merges nothing more.
        flatten(&obvhs::bvh2::builder::build_bvh2(prims, params, &mut Duration::default()), 1, 0.0)
    } else {
        flatten(&uncollapsed(prims, &params), params.max_prims_per_leaf, params.collapse_traversal_cost)
    };
    flat.build_time = start.elapsed();
    flat
}

/// obvhs's pipeline up to the leaf collapse: PLOC, then reinsertion.
fn uncollapsed(prims: &[Bounded], params: &BvhBuildParams) -> Bvh2 {
    let mut bvh = obvhs::ploc::PlocBuilder::with_capacity(prims.len()).build(
        params.ploc_search_distance,
        prims,
        (0..prims.len() as u32).collect(),
        params.sort_precision,
        params.search_depth_threshold,
    );
    obvhs::bvh2::reinsertion::ReinsertionOptimizer::default().run(&mut bvh, params.reinsertion_batch_ratio, None);
    bvh
}

/// What a subtree became while flattening: primitives that may still merge into a leaf
/// higher up (`first..first + count` of the primitive order), or an inner node.
#[derive(Clone, Copy)]
enum Flattened {
    Leaf { first: u32, count: u32 },
    Inner(u32),
}

/// Nodes and primitives of one subtree, indices local to it, and its deepest leaf.
#[derive(Default)]
struct Part {
    nodes: Vec<BvhNode>,
    prims: Vec<u32>,
    depth: u32,
}

/// The rule of the flattening: nodes whose children are both still leaves merge into one
/// when `collapse` says so, and otherwise become an inner node holding both children.
struct Flattener<'a> {
    bvh: &'a Bvh2,
    max_prims: u32,
    traversal_cost: f32,
}

impl Flattener<'_> {
    fn children(&self, i: usize) -> (usize, usize) {
        let first = self.bvh.nodes[i].first_index as usize;
        (first, first + 1)
    }

    /// obvhs's leaf collapse rule (`obvhs::bvh2::leaf_collapser::collapse`).
    fn collapse(&self, i: usize, nl: u32, nr: u32) -> bool {
        let src = &self.bvh.nodes;
        let (l, r) = self.children(i);
        let total = nl + nr;
        total <= self.max_prims
            && src[i].aabb().half_area() * (total as f32 - self.traversal_cost)
                <= src[l].aabb().half_area() * nl as f32 + src[r].aabb().half_area() * nr as f32
    }

    /// Node `i` at `depth` from what its children became. New inner nodes are numbered from
    /// `base` in the order they are pushed.
    fn join(&self, i: usize, depth: u32, (a, b): (Flattened, Flattened), base: u32, part: &mut Part) -> Flattened {
        if let (Flattened::Leaf { first: fl, count: nl }, Flattened::Leaf { first: fr, count: nr }) = (a, b) {
            if self.collapse(i, nl, nr) {
                // The walk laid the right child's primitives out just before the left's.
                debug_assert_eq!(fr + nr, fl);
                return Flattened::Leaf { first: fr, count: nl + nr };
            }
        }
        let mut word = |f: Flattened| match f {
            Flattened::Leaf { first, count } => {
                part.depth = part.depth.max(depth + 1);
                leaf_word(first, count)
            }
            Flattened::Inner(w) => w,
        };
        let (left, right) = (word(a), word(b));
        let (l, r) = self.children(i);
        let (la, ra) = (self.bvh.nodes[l].aabb(), self.bvh.nodes[r].aabb());
        part.nodes.push(BvhNode {
            left_min: la.min.into(),
            left_max: la.max.into(),
            right_min: ra.min.into(),
            right_max: ra.max.into(),
            left,
            right,
            ..Default::default()
        });
        Flattened::Inner(base + part.nodes.len() as u32 - 1)
    }

    /// The subtree at `root` (at `depth`), in post-order with the right child first: reversed,
    /// that is pre-order with the left child first.
    fn walk(&self, root: usize, depth: u32, part: &mut Part) -> Flattened {
        let src = &self.bvh.nodes;
        let mut todo = vec![(root, depth, false)];
        let mut done: Vec<Flattened> = Vec::new();
        while let Some((i, d, children_done)) = todo.pop() {
            let n = &src[i];
            if n.is_leaf() {
                if self.max_prims <= 1 {
                    // Nothing merges: obvhs's primitive order serves as it is.
                    done.push(Flattened::Leaf { first: n.first_index, count: n.prim_count });
                } else {
                    let (first, count) = (n.first_index as usize, n.prim_count as usize);
                    done.push(Flattened::Leaf { first: part.prims.len() as u32, count: count as u32 });
                    part.prims.extend_from_slice(&self.bvh.primitive_indices[first..first + count]);
                }
            } else if children_done {
                let a = done.pop().expect("left child");
                let b = done.pop().expect("right child");
                let f = self.join(i, d, (a, b), 0, part);
                done.push(f);
            } else {
                let (l, r) = self.children(i);
                todo.push((i, d, true));
                todo.push((l, d + 1, false));
                todo.push((r, d + 1, false));
            }
        }
        done.pop().expect("the root")
    }

    /// The subtrees at `split` levels below `i`, or leaves above that, right to left as `walk`
    /// visits them.
    fn frontier(&self, i: usize, depth: u32, split: u32, out: &mut Vec<(usize, u32)>) {
        if depth == split || self.bvh.nodes[i].is_leaf() {
            out.push((i, depth));
        } else {
            let (l, r) = self.children(i);
            self.frontier(r, depth + 1, split, out);
            self.frontier(l, depth + 1, split, out);
        }
    }

    /// The levels above the frontier, from the frontier's results in the order it listed them.
    fn top(
        &self,
        i: usize,
        depth: u32,
        split: u32,
        below: &mut impl Iterator<Item = Flattened>,
        base: u32,
        part: &mut Part,
    ) -> Flattened {
        if depth == split || self.bvh.nodes[i].is_leaf() {
            return below.next().expect("one result per frontier subtree");
        }
        let (l, r) = self.children(i);
        let b = self.top(r, depth + 1, split, below, base, part);
        let a = self.top(l, depth + 1, split, below, base, part);
        self.join(i, depth, (a, b), base, part)
    }
}

/// Subtrees flattened on their own threads for a tree of at least this many nodes.
const PARALLEL_FLATTEN_NODES: usize = 1 << 16;
/// Levels above the subtrees that are flattened in parallel: up to 32 subtrees.
const PARALLEL_FLATTEN_LEVELS: u32 = 5;

/// Flatten an obvhs BVH2 into inner nodes holding both children, collapsing subtrees into
/// leaves on the way by obvhs's rule (`obvhs::bvh2::leaf_collapser::collapse`): bottom up,
/// two sibling leaves merge into their parent when it holds at most `max_prims` primitives
/// and `area(parent) (n - traversal_cost) <= area(left) n_left + area(right) n_right`.
/// `max_prims` 1 collapses nothing.
///
/// One post-order walk over obvhs's nodes decides the collapse and writes the nodes. Its
/// time goes in cache misses (obvhs's nodes lie in PLOC's merge order, not in the walk's),
/// so in a large tree the subtrees `PARALLEL_FLATTEN_LEVELS` down are walked in parallel,
/// then laid out one after another and renumbered. Reversed, the walk's order is the
/// depth-first pre-order with the left child first: the root is node 0 and a left child
/// follows its parent, as in a plain depth-first flattening (in a large tree, the nodes above
/// the parallel subtrees come first). Without collapse, leaves keep obvhs's primitive order;
/// collapsed leaves' primitives are laid out right to left.
fn flatten(bvh: &Bvh2, max_prims: u32, traversal_cost: f32) -> FlatBvh {
    let split = if bvh.nodes.len() >= PARALLEL_FLATTEN_NODES { PARALLEL_FLATTEN_LEVELS } else { 0 };
    flatten_split(bvh, max_prims, traversal_cost, split)
}

/// `flatten` with the subtrees `split` levels down walked in parallel.
fn flatten_split(bvh: &Bvh2, max_prims: u32, traversal_cost: f32, split: u32) -> FlatBvh {
    use rayon::prelude::*;
    let f = Flattener { bvh, max_prims, traversal_cost };
    let mut frontier = Vec::new();
    f.frontier(0, 0, split, &mut frontier);
    // Room for a balanced share of the inner nodes, twice over: pages never written cost nothing.
    let room = bvh.nodes.len() / frontier.len();
    let parts: Vec<(Part, Flattened)> = frontier
        .par_iter()
        .map(|&(i, depth)| {
            let mut part = Part { nodes: Vec::with_capacity(room), ..Default::default() };
            let res = f.walk(i, depth, &mut part);
            (part, res)
        })
        .collect();
    // Where each part's nodes and primitives start in the post-order concatenation.
    let mut node_start = Vec::with_capacity(parts.len() + 1);
    let mut prim_start = Vec::with_capacity(parts.len());
    let (mut nodes, mut prims) = (0u32, 0u32);
    for (part, _) in &parts {
        node_start.push(nodes);
        prim_start.push(prims);
        nodes += part.nodes.len() as u32;
        prims += part.prims.len() as u32;
    }
    node_start.push(nodes);
    let rebase = |res: Flattened, k: usize| match res {
        Flattened::Leaf { first, count } => Flattened::Leaf { first: first + prim_start[k], count },
        Flattened::Inner(w) => Flattened::Inner(w + node_start[k]),
    };
    let mut top = Part::default();
    let mut below = parts.iter().enumerate().map(|(k, (_, res))| rebase(*res, k));
    let root = f.top(0, 0, split, &mut below, nodes, &mut top);
    let total = nodes + top.nodes.len() as u32;
    // Post-order index k becomes total - 1 - k, so that the root is node 0.
    let reverse = |w: u32| if w & LEAF_BIT != 0 { w } else { total - 1 - w };
    let nodes_of = |k: usize| if k < parts.len() { &parts[k].0.nodes } else { &top.nodes };
    let node_at = |g: u32| {
        let post = total - 1 - g;
        let k = node_start.partition_point(|&s| s <= post) - 1;
        let mut n = nodes_of(k)[(post - node_start[k]) as usize];
        for w in [&mut n.left, &mut n.right] {
            *w = match (k < parts.len(), *w & LEAF_BIT != 0) {
                (true, true) => {
                    let (first, count) = leaf_range(*w);
                    leaf_word(first + prim_start[k], count)
                }
                (true, false) => reverse(*w + node_start[k]),
                (false, _) => reverse(*w),
            };
        }
        n
    };
    FlatBvh {
        nodes: (0..total).into_par_iter().map(node_at).collect(),
        root: match root {
            Flattened::Leaf { first, count } => leaf_word(first, count),
            Flattened::Inner(w) => reverse(w),
        },
        depth: parts.iter().map(|(p, _)| p.depth).chain([top.depth]).max().unwrap_or(0),
        primitive_order: if max_prims <= 1 {
            bvh.primitive_indices.clone()
        } else {
            parts.par_iter().flat_map_iter(|(p, _)| p.prims.iter().copied()).collect()
        },
        build_time: Duration::ZERO,
    }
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
                let (first, count) = leaf_range(word);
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

    /// The tree walked left child first: each inner node's boxes, each leaf's primitives
    /// (sorted), whatever the order of the nodes in memory.
    fn canonical(flat: &FlatBvh) -> Vec<Vec<u32>> {
        let mut out = Vec::new();
        let mut todo = vec![flat.root];
        while let Some(word) = todo.pop() {
            if word & LEAF_BIT != 0 {
                let (first, count) = leaf_range(word);
                let (first, count) = (first as usize, count as usize);
                let mut prims = flat.primitive_order[first..first + count].to_vec();
                prims.sort_unstable();
                out.push(prims);
            } else {
                let n = &flat.nodes[word as usize];
                let boxes = [n.left_min, n.left_max, n.right_min, n.right_max];
                out.push(boxes.iter().flatten().map(|v| v.to_bits()).collect());
                todo.push(n.right);
                todo.push(n.left);
            }
        }
        out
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

    /// Collapsing while flattening gives the tree that obvhs's own collapse gives: the same
    /// nodes, leaves and primitive order, on uniform and on uneven boxes.
    #[test]
    fn collapse_while_flattening_matches_obvhs() {
        let uneven: Vec<_> = (0..20_000u32)
            .map(|i| {
                let h = i.wrapping_mul(2_654_435_761);
                let p = [(h % 1000) as f32, (h / 1000 % 1000) as f32, (i % 97) as f32];
                let size = if i % 11 == 0 { 300.0 } else { 0.5 + (h % 7) as f32 };
                (p, [p[0] + size, p[1] + size * 0.5, p[2] + 1.0])
            })
            .collect();
        for boxes in [grid(20_000), uneven] {
            for preset in [BvhPreset::FastestBuild, BvhPreset::VeryFastBuild, BvhPreset::FastBuild] {
                let p = preset.params();
                let mut bvh = uncollapsed(bounded(&boxes), &p);
                let walks: Vec<_> = [0, 1, 5, 30]
                    .map(|split| flatten_split(&bvh, p.max_prims_per_leaf, p.collapse_traversal_cost, split))
                    .into();
                obvhs::bvh2::leaf_collapser::collapse(&mut bvh, p.max_prims_per_leaf, p.collapse_traversal_cost);
                let theirs = flatten(&bvh, 1, 0.0);
                check(&theirs, &boxes);
                for ours in &walks {
                    check(ours, &boxes);
                    assert_eq!((ours.nodes.len(), ours.depth), (theirs.nodes.len(), theirs.depth), "{preset:?}");
                    assert!(canonical(ours) == canonical(&theirs), "{preset:?}: another tree");
                }
                let ours = &walks[0];
                // One walk (split 0) gives the plain depth-first order: a left child follows its parent.
                for (k, n) in ours.nodes.iter().enumerate() {
                    assert!(n.left & LEAF_BIT != 0 || n.left as usize == k + 1, "{preset:?}: node {k}");
                }
                assert_eq!(ours.root, 0);
                if preset != BvhPreset::FastestBuild {
                    assert!(ours.nodes.len() < boxes.len() / 2, "{preset:?} collapsed leaves");
                }
            }
        }
    }

    #[test]
    fn degenerate_and_coincident_boxes() {
        let boxes: Vec<_> = (0..100).map(|_| ([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])).collect();
        let flat = build(&boxes, BvhPreset::MediumBuild);
        check(&flat, &boxes);
    }
}
