// Root finding by Lipschitz-bounded steps for one implicit surface whose scene entry gives
// L >= |grad f|: a template, instantiated per surface with IMPL replaced by its prefix
// (implicit_<i>, see lib/implicit.wgsl). Along o + t d, |df/dt| <= L |d|, so from t no
// root lies closer than |f(t)| / (L |d|): a step of that length cannot pass over the
// surface, however thin (if L is a true bound). Steps are at least ROOT_MIN_STEP of the
// stretch inside the bounds box (only a sliver in which |f| stays below L |d| times that
// step could be stepped over) and at most ROOT_MAX_STEPS are taken (a ray still searching
// then counts as a miss). A sign change is refined by bisection to the resolution of the
// tests' arithmetic (f64 in the f64 mode); the
// final bracket [l, r] holds the root, so the hit point is within (r - l) |d| of it.

fn IMPL_intersect(o_real: vec3<real>, d_real: vec3<real>, tmin_real: real, tmax_real: real) -> ShapeHit {
    // Marched in f32; a sign change is bisected in `real` (f64 in the f64 mode).
    let o = vec3<f32>(o_real);
    let d = vec3<f32>(d_real);
    let span = implicit_clip(o, d, f32(tmin_real), f32(tmax_real), IMPL_LO, IMPL_HI);
    if !(span.x < span.y) {
        return shape_miss();
    }
    // Marched as entry + s d from the box entry, s in [0, len]: s keeps f32's resolution
    // where t would not (a stretch much shorter than t itself).
    let entry = o + span.x * d;
    let len = span.y - span.x;
    let rate = IMPL_LIPSCHITZ * length(d);
    let min_step = ROOT_MIN_STEP * len;
    var s = 0.0;
    var g = IMPL_value(entry);
    let inside = g < 0.0;
    for (var k = 0u; k < ROOT_MAX_STEPS; k += 1u) {
        if s >= len {
            return shape_miss();
        }
        let next = min(s + max(abs(g) / rate, min_step), len);
        let gn = IMPL_value(entry + next * d);
        if (gn < 0.0) != inside || gn == 0.0 {
            let entry_real = o_real + real(span.x) * d_real;
            var l = real(s);
            var r = real(next);
            for (var j = 0u; j < max(40u, REAL_BISECTIONS); j += 1u) {
                let m = 0.5 * (l + r);
                if m <= l || m >= r {
                    break;
                }
                let gm = IMPL_value_real(entry_real + m * d_real);
                if (gm < 0.0) == inside && gm != 0.0 {
                    l = m;
                } else {
                    r = m;
                }
            }
            return ShapeHit(real(span.x) + r, 0u);
        }
        s = next;
        g = gn;
    }
    return shape_miss();
}
