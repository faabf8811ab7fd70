// Closest-hit and any-hit traversal of one primitive kind's BVH as "while-while" (Aila
// and Laine 2009): inner nodes until the ray's next word is a leaf, then the leaf test.
// The same visits in the same order as lib/bvh.wgsl's loop, which the composer takes
// instead for trees below shaders::WHILE_WHILE_NODES nodes; the same template contract
// (KIND_nodes, KIND_ROOT, KIND_leaf; lib/bvh_step.wgsl's steps).
//
// A SIMD device (lavapipe) runs both sides of a branch its lanes take apart. In
// lib/bvh.wgsl's loop the leaf test runs in most steps for the few lanes at a leaf; here
// the lanes wait for each other in the inner loop and test their leaves together. On a
// large tree that saves more than the inner loop costs, and on a small one less
// (docs/benchmarks.md, "Uniform tables and while-while traversal").
fn traverse_KIND(ray: Ray, any_hit: bool, hit: ptr<function, Hit>) -> bool {
    let inv_dir = safe_inverse(ray.dir);
    var stack: array<u32, STACK_SIZE>;
    var sp = 0u;
    var word = KIND_ROOT;
    loop {
        var done = false;
        while (word & LEAF_BIT) == 0u {
            // NODE_STEP
        }
        if done {
            break;
        }
        // LEAF_STEP
    }
    return false;
}
