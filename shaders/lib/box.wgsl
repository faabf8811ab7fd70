// The box [-1, 1]^3 by the slab test (Kay and Kajiya 1986; Williams et al. 2005): per
// axis the ray is inside the slab for t between (-1 - o) / d and (1 - o) / d; the box is
// entered at the largest entry and left at the smallest exit. An axis the ray is
// parallel to (1 / d = +-inf) gives +-inf, as IEEE intends, except when o lies exactly
// on one of its faces, where (1 - o) * inf would be 0 * inf = NaN: there the slab is
// taken as closed, so it is (-inf, inf) when |o| <= 1 and empty otherwise.
// Parts: the face hit, 2 * axis + (0 for the +face, 1 for the -face).
// (u, v): the face's other two coordinates in axis order, mapped from [-1, 1] to [0, 1].

fn box_intersect(o: vec3<real>, d: vec3<real>, tmin: real, tmax: real, param: real) -> ShapeHit {
    let inv = 1.0 / d;
    let ta = (vec3<real>(-1.0) - o) * inv;
    let tb = (vec3<real>(1.0) - o) * inv;
    let big = abs(inv); // +inf exactly on the parallel axes
    let parallel = big > vec3<real>(3.0e38);
    let inside = abs(o) <= vec3<real>(1.0);
    let lo = select(min(ta, tb), select(big, -big, inside), parallel);
    let hi = select(max(ta, tb), select(-big, big, inside), parallel);
    // Entry: the largest lo, and its axis (the first on ties).
    var near = lo.x;
    var near_axis = 0u;
    if lo.y > near {
        near = lo.y;
        near_axis = 1u;
    }
    if lo.z > near {
        near = lo.z;
        near_axis = 2u;
    }
    var far = hi.x;
    var far_axis = 0u;
    if hi.y < far {
        far = hi.y;
        far_axis = 1u;
    }
    if hi.z < far {
        far = hi.z;
        far_axis = 2u;
    }
    if !(near <= far) {
        return shape_miss();
    }
    // Entered through the face facing the ray (-face when d > 0), left through the other.
    let near_part = 2u * near_axis + select(0u, 1u, d[near_axis] > 0.0);
    let far_part = 2u * far_axis + select(1u, 0u, d[far_axis] > 0.0);
    let entry = shape_nearer(shape_miss(), near, near_part, tmin, tmax);
    if entry.part != SHAPE_NO_PART {
        return entry;
    }
    return shape_nearer(shape_miss(), far, far_part, tmin, tmax);
}

// The point is put on its face's plane exactly (the face's coordinate = +-1): no error in
// object space.
fn box_surface(p: vec3<f32>, part: u32, param: f32) -> ShapeSurface {
    let axis = min(part / 2u, 2u);
    var n = vec3<f32>(0.0);
    n[axis] = select(1.0, -1.0, (part & 1u) == 1u);
    var q = p;
    q[axis] = n[axis];
    let uv = select(select(p.xy, p.xz, axis == 1u), p.yz, axis == 0u);
    return ShapeSurface(n, clamp(uv * 0.5 + 0.5, vec2<f32>(0.0), vec2<f32>(1.0)), q, vec3<f32>(0.0));
}
