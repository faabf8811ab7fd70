// The steps of a BVH2 traversal that lib/bvh.wgsl's and lib/bvh_while.wgsl's loops share:
// the composer puts each step's lines where a loop says `// NODE_STEP` or `// LEAF_STEP`
// (text, not functions: passed by pointer, the stack and its index made llvmpipe's loop
// 1-3% longer). A `// STEP NAME` line starts a step; other comment lines are left out.
//
// NODE_STEP, at an inner node: tests word's two child boxes against the ray within
// [ray.tmin, hit.t] and moves word to the nearer child hit, pushing the farther one when
// both are, or pops the stack when neither is; with the stack empty, sets done and breaks
// out of the loop it is in.
// STEP NODE_STEP
let node = KIND_nodes_at(word);
let tl = ray_box(ray.origin, inv_dir, ray.tmin, (*hit).t, bvh_box(node.left_min), bvh_box(node.left_max));
let tr = ray_box(ray.origin, inv_dir, ray.tmin, (*hit).t, bvh_box(node.right_min), bvh_box(node.right_max));
let left = bvh_left(node);
let right = bvh_right(node);
let hit_l = tl != BOX_MISS;
let hit_r = tr != BOX_MISS;
if hit_l && hit_r {
    let left_first = tl <= tr;
    stack[sp] = select(left, right, left_first);
    sp += 1u;
    word = select(right, left, left_first);
} else if hit_l {
    word = left;
} else if hit_r {
    word = right;
} else {
    if sp == 0u {
        done = true;
        break;
    }
    sp -= 1u;
    word = stack[sp];
}
// LEAF_STEP, at a leaf word: tests its primitives (returning true for an any-hit query
// that found one), then pops the stack, or breaks out of the loop it is in when it is
// empty.
// STEP LEAF_STEP
let first = word & LEAF_FIRST_MASK;
let count = ((word >> LEAF_COUNT_SHIFT) & 15u) + 1u;
if KIND_leaf(first, count, ray, any_hit, hit) {
    return true;
}
if sp == 0u {
    break;
}
sp -= 1u;
word = stack[sp];
