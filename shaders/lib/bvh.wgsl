// Closest-hit and any-hit traversal of one primitive kind's BVH (host/bvh, layout.wgsl's
// BvhNode). A template: the composer instantiates it once per kind present in the scene,
// replacing KIND by the kind's name (tri, sphere); the kind module provides
// KIND_nodes, KIND_ROOT and KIND_leaf(first, count, ray, any_hit, hit) -> bool.
//
// The stack holds far children; STACK_SIZE is the deepest BVH's depth, so it cannot
// overflow. Nearest child first. Returns true when any_hit and a hit was found.
fn traverse_KIND(ray: Ray, any_hit: bool, hit: ptr<function, Hit>) -> bool {
    let inv_dir = safe_inverse(ray.dir);
    var stack: array<u32, STACK_SIZE>;
    var sp = 0u;
    var word = KIND_ROOT;
    loop {
        // Inner nodes, nearest child first, until this ray's next word is a leaf or its
        // stack is empty ("while-while", Aila and Laine 2009). A SIMD device runs both
        // sides of a branch its lanes take apart: waiting here, the lanes test their
        // leaves together below, instead of the leaf test running in most steps for a few.
        var done = false;
        while (word & LEAF_BIT) == 0u {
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
        }
        if done {
            break;
        }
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
    }
    return false;
}
