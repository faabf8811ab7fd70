// A capped cone: apex (0, 1, 0), base radius 1 at y = -1, the body
// f(p) = x^2 + z^2 - ((1 - y) / 2)^2 = 0 for -1 <= y <= 1 (y <= 1 keeps the lower nappe
// of the double cone), closed by the cap x^2 + z^2 <= 1 at y = -1.
// The quadratic a t^2 + 2 b t + c = 0 is solved from the ray's closest approach to the
// origin (o' = o + ts d), which keeps b^2 - a c from cancelling for far rays, with the
// stable pair q / a, c / q (a = 0, a ray parallel to a generator, leaves the one root c / q).
// Parts: 0 body, 1 cap. (u, v): azimuth in [0, 1], and (y + 1) / 2 on the body or the
// distance from the axis on the cap. The apex normal (f's gradient vanishes) is +y.

fn cone_intersect(o: vec3<real>, d: vec3<real>, tmin: real, tmax: real, param: real) -> ShapeHit {
    var best = shape_miss();
    let ts = -dot(o, d) / dot(d, d);
    let p = o + ts * d;
    let h = 1.0 - p.y;
    var a = d.x * d.x + d.z * d.z - 0.25 * d.y * d.y;
    var b = p.x * d.x + p.z * d.z + 0.25 * h * d.y;
    var c = p.x * p.x + p.z * p.z - 0.25 * h * h;
    // A ray near the body (c within 2^-8 of its terms: one running along a generator, or
    // spawned off it) has its coefficients formed again in `wide` (WIDE_CHECK, where the
    // device has f64): the point p rounded to f32 lies off the ray by eps |p|, a large
    // part of such a ray's distance from the surface, and c cancels.
    if WIDE_CHECK && abs(c) <= 0.00390625 * (p.x * p.x + p.z * p.z + 0.25 * h * h) {
        let dw = vec3<wide>(d);
        let pw = vec3<wide>(o) + wide(ts) * dw;
        let hw = 1.0 - pw.y;
        a = real(dw.x * dw.x + dw.z * dw.z - 0.25 * dw.y * dw.y);
        b = real(pw.x * dw.x + pw.z * dw.z + 0.25 * hw * dw.y);
        c = real(pw.x * pw.x + pw.z * pw.z - 0.25 * hw * hw);
    }
    let disc = b * b - a * c;
    if disc >= 0.0 {
        let root = sqrt(disc);
        let q = -(b + select(real(-1.0), real(1.0), b >= 0.0) * root);
        let s0 = q / a;
        let s1 = select(c / q, s0, q == 0.0);
        // The roots' rounding, which grows as they close up (near the apex, or grazing):
        // q's, from disc's gamma(3) (b^2 + |a c|) through the square root, makes each root
        // uncertain by |s| times q's relative error, on top of ts's. A root nearer than
        // that may lie behind the origin (a ray spawned off the body), and is not taken
        // (the role of pbrt-v4's interval roots, 6.8.4).
        let dq = real_gamma(3.0) * (b * b + abs(a * c)) / (2.0 * max(root, 1e-30)) + real_gamma(4.0) * (abs(b) + root);
        let rel = dq / max(abs(q), 1e-30) + real_gamma(4.0);
        if shape_in_slab(o.y, d.y, ts + s0) {
            best = shape_nearer(best, ts + s0, 0u, max(tmin, abs(s0) * rel + real_gamma(2.0) * abs(ts)), tmax);
        }
        if shape_in_slab(o.y, d.y, ts + s1) {
            best = shape_nearer(best, ts + s1, 0u, max(tmin, abs(s1) * rel + real_gamma(2.0) * abs(ts)), tmax);
        }
    }
    let t = (-1.0 - o.y) / d.y;
    if shape_in_unit_disk(o, d, t) {
        best = shape_nearer(best, t, 1u, tmin, tmax);
    }
    return best;
}

// The body's point is re-projected radially onto the radius (1 - y) / 2 of its height:
// within gamma(5) of its x and z (the radius, the length, the ratio and the product each
// round; y needs no change). On the axis (the apex) the point is left where it is, within
// that radius of the surface. The cap's point is put on its plane exactly.
fn cone_surface(p: vec3<f32>, part: u32, param: f32) -> ShapeSurface {
    let u = shape_azimuth(p.x, p.z);
    if part == 0u {
        let radius = 0.5 * (1.0 - p.y);
        let radial = length(p.xz);
        var q = p;
        var err = vec3<f32>(abs(radius), 0.0, abs(radius));
        if radial > 0.0 {
            let k = radius / radial;
            q = vec3<f32>(p.x * k, p.y, p.z * k);
            err = gamma(5.0) * abs(vec3<f32>(q.x, 0.0, q.z));
        }
        // The gradient of f, halved: (x, (1 - y) / 4, z).
        var n = vec3<f32>(q.x, 0.25 * (1.0 - q.y), q.z);
        if !(dot(n, n) > 0.0) {
            n = vec3<f32>(0.0, 1.0, 0.0);
        }
        return ShapeSurface(n, vec2<f32>(u, clamp(p.y * 0.5 + 0.5, 0.0, 1.0)), q, err);
    }
    let uv = vec2<f32>(u, min(length(p.xz), 1.0));
    return ShapeSurface(vec3<f32>(0.0, -1.0, 0.0), uv, vec3<f32>(p.x, -1.0, p.z), vec3<f32>(0.0));
}
