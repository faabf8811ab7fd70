// The triangle test of Moller and Trumbore (1997), selectable with
// [render] triangle_test = "moller-trumbore". Fast, but not watertight: a ray through
// an edge shared by two triangles can miss both when rounding goes against it.

// Tests triangles first..first+count; returns true when any_hit and one was hit. The
// arithmetic is `real`: f32, or f64 in the f64 precision mode.
fn tri_leaf(first: u32, count: u32, ray: Ray, any_hit: bool, hit: ptr<function, Hit>) -> bool {
    let dir = vec3<real>(ray.dir);
    let origin = vec3<real>(ray.origin);
    for (var i = first; i < first + count; i += 1u) {
        let tri = tri_prims_at(i);
        let v0 = vec3<real>(tri.v0);
        let e1 = vec3<real>(tri.v1) - v0;
        let e2 = vec3<real>(tri.v2) - v0;
        let s1 = cross(dir, e2);
        let det = dot(s1, e1);
        if det == 0.0 {
            continue; // ray parallel to the plane, or a zero-area triangle
        }
        let inv_det = 1.0 / det;
        let s = origin - v0;
        let b1 = dot(s, s1) * inv_det;
        if b1 < 0.0 || b1 > 1.0 {
            continue;
        }
        let s2 = cross(s, e1);
        let b2 = dot(dir, s2) * inv_det;
        if b2 < 0.0 || b1 + b2 > 1.0 {
            continue;
        }
        let t = f32(dot(e2, s2) * inv_det);
        if record_hit(hit, t, ray.tmin, i, KIND_TRI) {
            (*hit).u = f32(b1);
            (*hit).v = f32(b2);
            if any_hit {
                return true;
            }
        }
    }
    return false;
}
