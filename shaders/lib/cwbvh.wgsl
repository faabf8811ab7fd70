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

// The four bytes of a word, lowest first (unpack4xU8 would make naga declare Int8).
fn KIND_cw_bytes(w: u32) -> vec4<u32> {
    return (vec4<u32>(w) >> vec4<u32>(0u, 8u, 16u, 24u)) & vec4<u32>(255u);
}

// The hit bits of four children (slots 4h..4h+4, bytes of word h) for the ray within
// [tmin, tmax]: ray_box, the BVH2's conservative slab test, four boxes at a time. Each box
// is decoded in world space as p + q * step (q * step is exact, so one rounding: the f32
// box the host made contain the child), then the same operations as ray_box, lane by lane.
fn KIND_cw_quad(n: CwNode, h: u32, ray: Ray, inv_dir: vec3<f32>, tmax: f32, step: vec3<f32>, oct_inv: u32) -> u32 {
    let p = cw_p(n);
    let lo_x = (p.x + vec4<f32>(KIND_cw_bytes(n.lo_x[h])) * step.x - ray.origin.x) * inv_dir.x;
    let hi_x = (p.x + vec4<f32>(KIND_cw_bytes(n.lo_x[2u + h])) * step.x - ray.origin.x) * inv_dir.x;
    let lo_y = (p.y + vec4<f32>(KIND_cw_bytes(n.lo_y[h])) * step.y - ray.origin.y) * inv_dir.y;
    let hi_y = (p.y + vec4<f32>(KIND_cw_bytes(n.lo_y[2u + h])) * step.y - ray.origin.y) * inv_dir.y;
    let lo_z = (p.z + vec4<f32>(KIND_cw_bytes(n.lo_z[h])) * step.z - ray.origin.z) * inv_dir.z;
    let hi_z = (p.z + vec4<f32>(KIND_cw_bytes(n.lo_z[2u + h])) * step.z - ray.origin.z) * inv_dir.z;
    let near = max(max(min(lo_x, hi_x), min(lo_y, hi_y)), max(min(lo_z, hi_z), vec4<f32>(ray.tmin)));
    let exit_x = max(lo_x, hi_x) * ROBUST_EXIT;
    let exit_y = max(lo_y, hi_y) * ROBUST_EXIT;
    let exit_z = max(lo_z, hi_z) * ROBUST_EXIT;
    let far = min(min(exit_x, exit_y), min(exit_z, vec4<f32>(tmax)));
    let child_meta = KIND_cw_bytes(cw_child_meta(n, h));
    let slot = vec4<u32>(0u, 1u, 2u, 3u) + 4u * h;
    let inner = ((vec4<u32>(cw_e_imask(n) >> 24u) >> slot) & vec4<u32>(1u)) != vec4<u32>(0u);
    let inner_bits = vec4<u32>(1u) << (vec4<u32>(24u) + (slot ^ vec4<u32>(oct_inv)));
    let leaf_bits = (child_meta >> vec4<u32>(5u)) << (child_meta & vec4<u32>(31u));
    let hit = (near <= far) & (child_meta != vec4<u32>(0u)); // empty slots are never hit
    let bits = select(vec4<u32>(0u), select(leaf_bits, inner_bits, inner), hit);
    return bits.x | bits.y | bits.z | bits.w;
}

// The hit mask of a node's eight children.
fn KIND_cw_intersect(n: CwNode, ray: Ray, inv_dir: vec3<f32>, tmax: f32, oct_inv: u32) -> u32 {
    let step = vec3<f32>(
        bitcast<f32>((cw_e_imask(n) & 255u) << 23u),
        bitcast<f32>(((cw_e_imask(n) >> 8u) & 255u) << 23u),
        bitcast<f32>(((cw_e_imask(n) >> 16u) & 255u) << 23u),
    );
    return KIND_cw_quad(n, 0u, ray, inv_dir, tmax, step, oct_inv) | KIND_cw_quad(n, 1u, ray, inv_dir, tmax, step, oct_inv);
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
        let n = KIND_cwnodes_at(index);
        let mask = KIND_cw_intersect(n, ray, inv_dir, (*hit).t, oct_inv);
        group = vec2<u32>(cw_child_base(n), (mask & 0xff000000u) | (cw_e_imask(n) >> 24u));
        prims = vec2<u32>(cw_prim_base(n), mask & 0x00ffffffu);
    }
    return false;
}
