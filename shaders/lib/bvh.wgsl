// Closest-hit and any-hit traversal of one primitive kind's BVH (host/bvh, layout.wgsl's
// BvhNode). A template: the composer instantiates it once per kind present in the scene,
// replacing KIND by the kind's name (tri, sphere); the kind module provides
// KIND_nodes, KIND_ROOT and KIND_leaf(first, count, ray, any_hit, hit) -> bool, and the
// composer puts lib/bvh_step.wgsl's steps in. One node or one leaf per step; trees of
// shaders::WHILE_WHILE_NODES nodes or more get lib/bvh_while.wgsl's loop instead.
//
// The stack holds far children; STACK_SIZE is the deepest BVH's depth, so it cannot
// overflow. Nearest child first. Returns true when any_hit and a hit was found.
fn traverse_KIND(ray: Ray, any_hit: bool, hit: ptr<function, Hit>) -> bool {
    let inv_dir = safe_inverse(ray.dir);
    var stack: array<u32, STACK_SIZE>;
    var sp = 0u;
    var word = KIND_ROOT;
    var done = false; // set by the node step as it breaks out, the stack empty
    loop {
        if (word & LEAF_BIT) != 0u {
            // LEAF_STEP
            continue;
        }
        // NODE_STEP
    }
    return false;
}
