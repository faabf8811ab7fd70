// Closest-hit and any-hit traversal of a compressed 8-wide BVH (host/bvh/cwbvh.rs,
// layout.wgsl's CwNode) after Ylitie, Karras and Laine (2017), "Efficient incoherent ray
// traversal on GPUs through compressed wide BVHs". A template like lib/bvh.wgsl: KIND is
// replaced by the kind's name (tri); the kind module provides KIND_cwnodes and
// KIND_leaf(first, count, ray, any_hit, hit) -> bool, the same leaf test as the BVH2's.
//
// A node's children sit in slots ordered by octant at build time: visiting the hit inner
// children in the order slot ^ oct_inv (highest first) is near to far for the ray's
// octant. Intersecting a node yields a hit mask: bit 24 + (slot ^ oct_inv) per hit inner
// child, and per hit leaf child its primitives' bits (offset from the node's prim_base)
// in bits 0..24. The traversal keeps a node group (first child index; hit bits 24..32
// and the parent's imask in bits 0..8) and a primitive group (first slot; hit bits);
// the stack holds node groups with hits left, CW_STACK_SIZE of them (the tree's depth,
// which bounds it). Returns true when any_hit and a hit was found.

// The one read of a node (the scene arrays are read through accessor functions).
fn KIND_cw_node(i: u32) -> CwNode {
    return KIND_cwnodes[i];
}

fn KIND_cw_byte(w: vec2<u32>, c: u32) -> u32 {
    return (select(w.x, w.y, c >= 4u) >> ((c & 3u) * 8u)) & 255u;
}

// The hit mask of a node's children for the ray within [tmin, tmax]. Each child's box is
// decoded in world space as p + q * step (q * step is exact, one rounding: the f32 box the
// host made contain the child) and tested by ray_box, the BVH2's conservative slab test.
fn KIND_cw_intersect(n: CwNode, ray: Ray, inv_dir: vec3<f32>, tmax: f32, oct_inv: u32) -> u32 {
    let step = vec3<f32>(
        bitcast<f32>((n.e_imask & 255u) << 23u),
        bitcast<f32>(((n.e_imask >> 8u) & 255u) << 23u),
        bitcast<f32>(((n.e_imask >> 16u) & 255u) << 23u),
    );
    var mask = 0u;
    for (var c = 0u; c < 8u; c += 1u) {
        let child_meta = KIND_cw_byte(n.child_meta, c);
        if child_meta == 0u {
            continue; // empty slot
        }
        let qlo = vec3<f32>(f32(KIND_cw_byte(n.lo_x, c)), f32(KIND_cw_byte(n.lo_y, c)), f32(KIND_cw_byte(n.lo_z, c)));
        let qhi = vec3<f32>(f32(KIND_cw_byte(n.hi_x, c)), f32(KIND_cw_byte(n.hi_y, c)), f32(KIND_cw_byte(n.hi_z, c)));
        let lo = n.p + qlo * step;
        let hi = n.p + qhi * step;
        if ray_box(ray.origin, inv_dir, ray.tmin, tmax, lo, hi) == BOX_MISS {
            continue;
        }
        if ((n.e_imask >> (24u + c)) & 1u) != 0u {
            mask |= 1u << (24u + (c ^ oct_inv));
        } else {
            mask |= (child_meta >> 5u) << (child_meta & 31u);
        }
    }
    return mask;
}

fn traverse_KIND_cw(ray: Ray, any_hit: bool, hit: ptr<function, Hit>) -> bool {
    let inv_dir = safe_inverse(ray.dir);
    // 7 - octant: bit 2 for +x, 1 for +y, 0 for +z (obvhs's ray_get_octant_inv4).
    let oct_inv = select(4u, 0u, ray.dir.x < 0.0) | select(2u, 0u, ray.dir.y < 0.0) | select(1u, 0u, ray.dir.z < 0.0);
    var stack: array<vec2<u32>, CW_STACK_SIZE>;
    var sp = 0u;
    var group = vec2<u32>(0u, 0x80000000u); // the root alone
    var prims = vec2<u32>(0u, 0u);
    loop {
        // The hit leaves' primitives, as runs of consecutive slots, highest first.
        while prims.y != 0u {
            let high = firstLeadingBit(prims.y);
            // One below the lowest bit of the run ending at `high` (all ones: none, so 0).
            let low = firstLeadingBit(~prims.y & ((1u << high) - 1u)) + 1u;
            prims.y &= (1u << low) - 1u;
            if KIND_leaf(prims.x + low, high - low + 1u, ray, any_hit, hit) {
                return true;
            }
        }
        if (group.y & 0xff000000u) == 0u {
            if sp == 0u {
                break;
            }
            sp -= 1u;
            group = stack[sp];
        }
        let bit = firstLeadingBit(group.y);
        group.y &= ~(1u << bit);
        let slot = (bit - 24u) ^ oct_inv;
        // Inner children are stored in slot order: the rank among the parent's imask bits.
        let index = group.x + countOneBits(group.y & ~(0xffffffffu << slot));
        if (group.y & 0xff000000u) != 0u {
            stack[sp] = group;
            sp += 1u;
        }
        let n = KIND_cw_node(index);
        let mask = KIND_cw_intersect(n, ray, inv_dir, (*hit).t, oct_inv);
        group = vec2<u32>(n.child_base, (mask & 0xff000000u) | (n.e_imask >> 24u));
        prims = vec2<u32>(n.prim_base, mask & 0x00ffffffu);
    }
    return false;
}
