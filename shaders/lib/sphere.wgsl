// Spheres: |o + t d - c|^2 = r^2, a quadratic in t. The discriminant is computed as
// a (r^2 - |l|^2), l the centre-to-closest-approach vector, which keeps its precision
// for small spheres far away (Haines et al., Ray Tracing Gems ch. 7; pbrt-v4 6.8).
// The arithmetic is `real`: f32, or f64 in the f64 precision mode. In f32, a ray whose
// r^2 - |l|^2 lies within that difference's rounding bound (a silhouette ray, or any ray
// from far away: l's rounding grows with |o - c|) is decided again in `wide` arithmetic
// (WIDE_CHECK, where the device has f64), as the watertight triangle test redoes
// its exactly-zero edge functions: only those rays pay for it.

// The roots (t0, t1) of the sphere's quadratic, in `wide` arithmetic, and its
// discriminant (negative: no root).
fn sphere_roots_wide(oc: vec3<wide>, d: vec3<wide>, r: wide) -> vec3<wide> {
    let a = dot(d, d);
    let b = dot(oc, d);
    let l = oc - (b / a) * d;
    let disc = a * (r * r - dot(l, l));
    if !(disc >= 0.0) {
        return vec3<wide>(0.0, 0.0, -1.0);
    }
    let q = -(b + select(wide(-1.0), wide(1.0), b >= 0.0) * sqrt(disc));
    let t0 = q / a;
    return vec3<wide>(t0, select((dot(oc, oc) - r * r) / q, t0, q == 0.0), disc);
}

fn sphere_leaf(first: u32, count: u32, ray: Ray, any_hit: bool, hit: ptr<function, Hit>) -> bool {
    let dir = vec3<real>(ray.dir);
    let a = dot(dir, dir);
    let dmax = max(max(abs(dir.x), abs(dir.y)), abs(dir.z));
    for (var i = first; i < first + count; i += 1u) {
        let s = sphere_prims_at(i);
        let oc = vec3<real>(ray.origin) - vec3<real>(s.center);
        let r = real(s.radius);
        let b = dot(oc, dir); // half the linear coefficient
        let c = dot(oc, oc) - r * r;
        let l = oc - (b / a) * dir;
        let ll = dot(l, l);
        var disc = a * (r * r - ll);
        var t0: real;
        var t1: real;
        // A bound on the rounding of r^2 - |l|^2: each component of l is within gamma(10)
        // (|o - c|'s largest + |b / a| |d|'s largest) of its value (o - c, the two dot
        // products, the quotient and the product, each rounded).
        let el = real_gamma(10.0) * (max(max(abs(oc.x), abs(oc.y)), abs(oc.z)) + abs(b / a) * dmax);
        let bound = 3.5 * sqrt(ll) * el + 3.0 * el * el + real_gamma(3.0) * (ll + r * r);
        // Also an origin near the surface (a ray spawned off it, or one from just above
        // a tiny sphere): c = |o - c|^2 - r^2 cancels, and t = c / q with it.
        let near = abs(c) <= 0.00390625 * (dot(oc, oc) + r * r);
        if WIDE_CHECK && (abs(r * r - ll) <= bound || near) {
            let w = sphere_roots_wide(vec3<wide>(ray.origin) - vec3<wide>(s.center), vec3<wide>(ray.dir), wide(s.radius));
            disc = real(w.z);
            t0 = real(w.x);
            t1 = real(w.y);
            if disc < 0.0 {
                continue;
            }
        } else {
            if disc < 0.0 {
                continue;
            }
            let q = -(b + select(real(-1.0), real(1.0), b >= 0.0) * sqrt(disc));
            t0 = q / a;
            t1 = select(c / q, t0, q == 0.0);
        }
        if t0 > t1 {
            let tmp = t0;
            t0 = t1;
            t1 = tmp;
        }
        var t = f32(t0);
        if t <= ray.tmin {
            t = f32(t1);
        }
        if record_hit(hit, t, ray.tmin, i, KIND_SPHERE) && any_hit {
            return true;
        }
    }
    return false;
}

// The hit point relative to the centre, (o - c) + t d, never o + t d - c: for a sphere far
// from the world origin seen from near it, o - c is exact (Sterbenz) and so is the
// position on the sphere, where o + t d rounds at the scale of |c| and the subtraction of
// c cancels those digits (the normal of a unit sphere 10^6 away came out 0.5 rad off).
// In `wide` arithmetic (f64 where the device has it), at the root of the quadratic solved
// again in that arithmetic (the one nearer the f32 root): an origin far from the sphere
// makes the f32 t's rounding a large step along the ray (|d| t eps, 0.1 for a unit sphere
// 10^6 away), which the f64 root removes. Where the f64 quadratic has no root (a grazing
// ray the f32 test let through) the f32 root stays. A point that lands on the centre (a
// sphere below the ray's resolution) takes the normal facing the ray, never NaN.
fn sphere_local_point(ray: Ray, s: Sphere, t: f32) -> vec3<f32> {
    let oc = vec3<wide>(ray.origin) - vec3<wide>(s.center);
    let d = vec3<wide>(ray.dir);
    let w = sphere_roots_wide(oc, d, wide(s.radius));
    var tw = wide(t);
    if w.z >= 0.0 {
        tw = select(w.y, w.x, abs(w.x - tw) <= abs(w.y - tw));
    }
    return vec3<f32>(oc + tw * d);
}

// The point is re-projected onto the sphere (pbrt-v4 6.8.5): q = x scaled to length r is
// within gamma(5) |q| of the sphere about c, and c + q adds a rounding of gamma(1) |c + q|
// (gamma(6) and gamma(2) with the local point's own rounding folded in).
fn sphere_finalize(ray: Ray, hit: ptr<function, Hit>) {
    let s = sphere_prims_at((*hit).prim);
    let raw = sphere_local_point(ray, s, (*hit).t);
    let len = length(raw);
    let n = select(-normalize(ray.dir), raw / len, len > 0.0 && len < f32_infinity());
    let q = n * s.radius;
    let p = s.center + q;
    (*hit).normal = n;
    (*hit).point = p;
    (*hit).error = gamma(6.0) * abs(q) + gamma(2.0) * abs(p);
    (*hit).object = s.object;
    (*hit).material = s.material;
    (*hit).prim = 0u;
    // (u, v): longitude and latitude in [0, 1].
    (*hit).u = atan2(n.z, n.x) * (0.5 / PI) + 0.5;
    (*hit).v = acos(clamp(n.y, -1.0, 1.0)) / PI;
}
