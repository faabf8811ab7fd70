// Infinite planes dot(n, p) = offset, tested one by one (they have no bounding box).
// A ray parallel to a plane gives t = +-inf or NaN, which no comparison accepts.

fn plane_all(ray: Ray, any_hit: bool, hit: ptr<function, Hit>) -> bool {
    for (var i = 0u; i < PLANE_COUNT; i += 1u) {
        let p = plane_prims[i];
        let t = (p.offset - dot(p.normal, ray.origin)) / dot(p.normal, ray.dir);
        if record_hit(hit, t, ray.tmin, i, KIND_PLANE) && any_hit {
            return true;
        }
    }
    return false;
}

fn plane_finalize(ray: Ray, hit: ptr<function, Hit>) {
    let p = plane_prims[(*hit).prim];
    (*hit).normal = p.normal;
    (*hit).point = ray.origin + (*hit).t * ray.dir;
    (*hit).object = p.object;
    (*hit).material = p.material;
    (*hit).prim = 0u;
}
