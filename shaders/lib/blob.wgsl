// Blobby objects (metaballs, layout::SHAPE_BLOB) in object space: the surface
// F(p) = T of the summed field F(p) = sum_i w_i (1 - |p - c_i|^2 / R_i^2)^3 (each term 0
// beyond its radius of influence R_i), inside where F > T. The header record after the
// BVH's records holds the ball count, T and L, a Lipschitz bound of F: |grad F| <= L =
// sum_i |w_i| 96 / (25 sqrt 5) / R_i (scene::blob_lipschitz derives it), so along the
// ray o + t d, |dF/dt| <= L |d|.
// The root finder searches only where some ball's sphere of influence meets the ray
// (outside them all F = 0 < T): from the first entry to the last exit within (tmin,
// tmax). From t, no root of F - T lies closer than |F(t) - T| / (L |d|), so that step
// cannot pass over the surface, however thin; steps are at least BLOB_MIN_STEP of the
// interval (only a sliver in which F exceeds T by less than L |d| times that step could
// be stepped over) and at most BLOB_MAX_STEPS are taken (a ray still searching then
// counts as a miss). A sign change is refined by bisection. One part (0); the normal
// is -grad F, analytic; (u, v) the normal's longitude and colatitude.

const BLOB_MIN_STEP: f32 = 1e-5;
const BLOB_MAX_STEPS: u32 = 4096u;

// The field and the march are in the tests' `real` arithmetic (f64 in the f64 mode).
fn blob_field(header: u32, p: vec3<real>) -> real {
    let n = shape_prims_at(header).object;
    var f = real(0.0);
    for (var i = 1u; i <= n; i += 1u) {
        let b = shape_prims_at(header + i);
        let q = p - vec3<real>(b.to_object0.xyz);
        let radius = real(b.to_object0.w);
        let x = 1.0 - dot(q, q) / (radius * radius);
        if x > 0.0 {
            f += real(b.to_object1.x) * x * x * x;
        }
    }
    return f;
}

fn blob_intersect(o: vec3<real>, d: vec3<real>, tmin: real, tmax: real, param: f32) -> ShapeHit {
    let header = bitcast<u32>(param);
    let h = shape_prims_at(header);
    let threshold = real(h.param);
    let rate = real(h.to_object0.x) * length(d);
    // The ray's stretch through the union of the spheres of influence.
    var lo = tmax;
    var hi = tmin;
    let a = dot(d, d);
    for (var i = 1u; i <= h.object; i += 1u) {
        let b = shape_prims_at(header + i);
        let oc = o - vec3<real>(b.to_object0.xyz);
        let radius = real(b.to_object0.w);
        let bb = dot(oc, d);
        let l = oc - (bb / a) * d;
        let disc = a * (radius * radius - dot(l, l));
        if disc >= 0.0 {
            let root = sqrt(disc);
            let t0 = (-bb - root) / a;
            let t1 = (-bb + root) / a;
            if t1 > tmin && t0 < tmax {
                lo = min(lo, max(t0, tmin));
                hi = max(hi, min(t1, tmax));
            }
        }
    }
    if !(lo < hi) || !(rate > 0.0) {
        return shape_miss();
    }
    let min_step = real(BLOB_MIN_STEP) * (hi - lo);
    // Two units in the last place relative to a value: 2^-22 in f32, 2^-51 in f64.
    let ulp2 = 4.0 * REAL_EPSILON;
    var t = lo;
    var g = blob_field(header, o + t * d) - threshold;
    let start_inside = g > 0.0;
    for (var k = 0u; k < BLOB_MAX_STEPS; k += 1u) {
        if t >= hi {
            return shape_miss();
        }
        // At least two units in the last place of t: seen from far away, min_step can be
        // below the resolution of t, and a step that rounds to nothing stalls the march.
        let next = min(t + max(max(abs(g) / rate, min_step), abs(t) * ulp2), hi);
        let gn = blob_field(header, o + next * d) - threshold;
        if (gn > 0.0) != start_inside {
            // Bisect [t, next] down to the arithmetic's resolution.
            var l = t;
            var r = next;
            for (var j = 0u; j < max(40u, REAL_BISECTIONS); j += 1u) {
                let m = 0.5 * (l + r);
                if m <= l || m >= r {
                    break;
                }
                if (blob_field(header, o + m * d) - threshold > 0.0) == start_inside {
                    l = m;
                } else {
                    r = m;
                }
            }
            if r > tmin && r < tmax {
                return ShapeHit(r, 0u);
            }
            return shape_miss();
        }
        t = next;
        g = gn;
    }
    return shape_miss();
}

// No closed-form projection exists: the bound is the field's. At p the field misses the
// threshold by |F(p) - T| plus its own rounding (per ball: q = p - c rounds by gamma(1)
// (|p| + |c|) per component, x = 1 - |q|^2 / R^2 then by gamma(4) (1 + |q|^2 / R^2) and
// the rounding of q through |q|^2, w x^3 by 3 |w| x^2 that and gamma(3) of itself; the sum
// by gamma(count + 1)), and the surface lies within that residual over |grad F| of p along
// the gradient, to first order: twice that distance bounds every component.
fn blob_surface(p: vec3<f32>, part: u32, param: f32) -> ShapeSurface {
    let header = bitcast<u32>(param);
    let h = shape_prims_at(header);
    let n = h.object;
    var grad = vec3<f32>(0.0);
    var field = 0.0;
    var sum_abs = 0.0;
    var rounding = 0.0;
    for (var i = 1u; i <= n; i += 1u) {
        let b = shape_prims_at(header + i);
        let q = p - b.to_object0.xyz;
        let inv_r2 = 1.0 / (b.to_object0.w * b.to_object0.w);
        let x = 1.0 - dot(q, q) * inv_r2;
        if x > 0.0 {
            let w = b.to_object1.x;
            field += w * x * x * x;
            sum_abs += abs(w) * x * x * x;
            let dq = gamma(1.0) * (abs(p) + abs(b.to_object0.xyz));
            let dx = gamma(4.0) * (1.0 + dot(q, q) * inv_r2) + 2.0 * dot(abs(q), dq) * inv_r2;
            rounding += abs(w) * (3.0 * x * x * dx + gamma(3.0) * x * x * x);
            grad += (-6.0 * w * x * x * inv_r2) * q;
        }
    }
    rounding += gamma(f32(n) + 1.0) * (sum_abs + h.param);
    var normal = -grad;
    var err = vec3<f32>(0.0);
    if dot(normal, normal) > 0.0 {
        err = vec3<f32>(2.0 * (abs(field - h.param) + rounding) / length(grad));
    } else {
        normal = vec3<f32>(0.0, 1.0, 0.0);
    }
    let u = normalize(normal);
    return ShapeSurface(normal, vec2<f32>(shape_azimuth(u.x, u.z), acos(clamp(u.y, -1.0, 1.0)) / PI), p, err);
}
