// Spheres: |o + t d - c|^2 = r^2, a quadratic in t. The discriminant is computed as
// a (r^2 - |l|^2), l the centre-to-closest-approach vector, which keeps its precision
// for small spheres far away (Haines et al., Ray Tracing Gems ch. 7; pbrt-v4 6.8).
// The arithmetic is `real`: f32, or f64 in the f64 precision mode.

fn sphere_leaf(first: u32, count: u32, ray: Ray, any_hit: bool, hit: ptr<function, Hit>) -> bool {
    let dir = vec3<real>(ray.dir);
    let a = dot(dir, dir);
    for (var i = first; i < first + count; i += 1u) {
        let s = sphere_prims_at(i);
        let oc = vec3<real>(ray.origin) - vec3<real>(s.center);
        let r = real(s.radius);
        let b = dot(oc, dir); // half the linear coefficient
        let c = dot(oc, oc) - r * r;
        let l = oc - (b / a) * dir;
        let disc = a * (r * r - dot(l, l));
        if disc < 0.0 {
            continue;
        }
        let q = -(b + select(real(-1.0), real(1.0), b >= 0.0) * sqrt(disc));
        var t0 = q / a;
        var t1 = select(c / q, t0, q == 0.0);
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

// The hit point is re-projected onto the sphere (pbrt-v4 6.8.5): q = p - c scaled to
// length r is within gamma(5) |q| of the sphere about c, and c + q adds a rounding of
// gamma(1) |c + q| (gamma(6) and gamma(2) with the subtraction's rounding folded in).
fn sphere_finalize(ray: Ray, hit: ptr<function, Hit>) {
    let s = sphere_prims_at((*hit).prim);
    let raw = ray.origin + (*hit).t * ray.dir - s.center;
    let q = raw * (s.radius / length(raw));
    let p = s.center + q;
    let n = q / s.radius;
    (*hit).normal = normalize(n);
    (*hit).point = p;
    (*hit).error = gamma(6.0) * abs(q) + gamma(2.0) * abs(p);
    (*hit).object = s.object;
    (*hit).material = s.material;
    (*hit).prim = 0u;
    // (u, v): longitude and latitude in [0, 1].
    (*hit).u = atan2(n.z, n.x) * (0.5 / PI) + 0.5;
    (*hit).v = acos(clamp(n.y, -1.0, 1.0)) / PI;
}
