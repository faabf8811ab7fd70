// Infinite planes dot(n, p - point) = 0, tested one by one (they have no bounding box), in
// the point-normal form t = dot(n, point - o) / dot(n, d): the plane's own point and
// normal as the scene gives them, never an f32 offset dot(n, point), whose rounding (of
// the order of |point| and of the normal's normalisation) moves the plane by more than an
// origin spawned just above it, far from the world origin, lies off it. The arithmetic is
// `real` (f32, or f64 in the f64 mode), and `wide` where the numerator's terms cancel
// (f64 where the device has it: point - o and the products are then exact, and the sum
// rounds once). A ray parallel to a plane gives t = +-inf or NaN, which no comparison
// accepts.

fn plane_all(ray: Ray, any_hit: bool, hit: ptr<function, Hit>) -> bool {
    for (var i = 0u; i < PLANE_COUNT; i += 1u) {
        let p = plane_prims_at(i);
        // In f32 first: the numerator and the denominator keep their digits unless their
        // terms cancel (an origin near the plane far from its point, or a ray grazing it,
        // under a tilted normal; never for an axis normal, whose one term is the whole
        // sum), and then they are formed in `wide`.
        let to_point = vec3<real>(p.point) - vec3<real>(ray.origin);
        let n = vec3<real>(p.normal);
        let dir = vec3<real>(ray.dir);
        let num = dot(n, to_point);
        let den = dot(n, dir);
        var t = f32(num / den);
        let cancels = abs(num) < 0.5 * dot(abs(n), abs(to_point)) || abs(den) < 0.5 * dot(abs(n), abs(dir));
        if WIDE_CHECK && cancels {
            let nw = vec3<wide>(p.normal);
            t = f32(dot(nw, vec3<wide>(p.point) - vec3<wide>(ray.origin)) / dot(nw, vec3<wide>(ray.dir)));
        }
        if record_hit(hit, t, ray.tmin, i, KIND_PLANE) && any_hit {
            return true;
        }
    }
    return false;
}

// The hit point is projected onto the plane, q = x - (dot(n, x - point) / |n|^2) n for the
// ray's point x, in `wide` arithmetic, then rounded to f32. Its distance from the plane
// is bounded by that rounding (gamma(2) dot(|u|, |q|), u the unit normal), the residual's
// and the move's own rounding when `wide` is f32 (gamma(8) of the terms about the plane's
// point: dot(|u|, |x - point|) + |r|, which also covers the unit normal's rounding), and,
// so that a ray spawned outside the bound computes the right sign there, the next test's
// rounding of its numerator (gamma(4) dot(|u|, |q - point|)). As every component's bound
// it reaches at least as far along u.
fn plane_finalize(ray: Ray, hit: ptr<function, Hit>) {
    let p = plane_prims_at((*hit).prim);
    let u = normalize(p.normal);
    (*hit).normal = u;
    let n = vec3<wide>(p.normal);
    let x = vec3<wide>(ray.origin) + wide((*hit).t) * vec3<wide>(ray.dir);
    let local = x - vec3<wide>(p.point);
    let r = dot(n, local) / dot(n, n);
    let q = vec3<f32>(x - r * n);
    let residual = dot(abs(u), abs(vec3<f32>(local))) + abs(f32(r)) * length(p.normal);
    let bound = gamma(2.0) * dot(abs(u), abs(q)) + gamma(8.0) * residual + gamma(4.0) * dot(abs(u), abs(q - p.point));
    (*hit).point = q;
    (*hit).error = vec3<f32>(bound);
    (*hit).object = p.object;
    (*hit).material = p.material;
    (*hit).prim = 0u;
    // A plane has no (u, v) of its own: (0, 0), never what a closer candidate it beat
    // (a triangle's barycentrics) left there.
    (*hit).u = 0.0;
    (*hit).v = 0.0;
}
