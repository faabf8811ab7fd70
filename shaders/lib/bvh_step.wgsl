// One step of a BVH2 traversal at an inner node: the composer puts these lines where
// lib/bvh.wgsl and lib/bvh_while.wgsl say `// NODE_STEP`, inside their loops (text, not
// a function: passed by pointer, the stack and its index made llvmpipe's loop 1-3%
// longer). Tests word's two child boxes against the ray within [ray.tmin, hit.t] and moves
// word to the nearer child hit, pushing the farther one when both are, or pops the stack
// when neither is; with the stack empty, sets done and breaks out of the loop it is in.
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
