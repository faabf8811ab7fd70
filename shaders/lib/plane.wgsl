// Infinite planes dot(n, p) = offset, tested one by one (they have no bounding box).
// A ray parallel to a plane gives t = +-inf or NaN, which no comparison accepts. The
// arithmetic is `real`: f32, or f64 in the f64 precision mode.

fn plane_all(ray: Ray, any_hit: bool, hit: ptr<function, Hit>) -> bool {
    for (var i = 0u; i < PLANE_COUNT; i += 1u) {
        let p = plane_prims_at(i);
        let n = vec3<real>(p.normal);
        let t = f32((real(p.offset) - dot(n, vec3<real>(ray.origin))) / dot(n, vec3<real>(ray.dir)));
        if record_hit(hit, t, ray.tmin, i, KIND_PLANE) && any_hit {
            return true;
        }
    }
    return false;
}

// The hit point is projected onto the plane: p' = p - (dot(n, p) - offset) n. Its distance
// from the plane is at most the rounding of the residual (gamma(4) of dot(|n|, |p|) +
// |offset|), of the move (gamma(2) of |p'| and of |r|), and of |n|^2 = 1 (gamma(3) |r|).
// The bound adds the rounding of the next test's own residual near q (gamma(4) of
// dot(|n|, |q|) + |offset|), so that a ray spawned outside it computes the right sign
// there; as every component's bound it reaches at least as far along n.
fn plane_finalize(ray: Ray, hit: ptr<function, Hit>) {
    let p = plane_prims_at((*hit).prim);
    (*hit).normal = p.normal;
    let raw = ray.origin + (*hit).t * ray.dir;
    let r = dot(p.normal, raw) - p.offset;
    let q = raw - r * p.normal;
    let scale = dot(abs(p.normal), abs(q)) + abs(p.offset);
    let bound = gamma(6.0) * (scale + dot(abs(p.normal), abs(raw)) + 2.0 * abs(r)) + gamma(4.0) * scale;
    (*hit).point = q;
    (*hit).error = vec3<f32>(bound);
    (*hit).object = p.object;
    (*hit).material = p.material;
    (*hit).prim = 0u;
}
