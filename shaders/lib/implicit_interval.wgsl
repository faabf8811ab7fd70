// Root finding by interval subdivision for one implicit surface (Mitchell 1990, "Robust
// ray intersection with interval arithmetic"): a template, which the composer
// instantiates per surface replacing IMPL by its prefix (implicit_<i>, see
// lib/implicit.wgsl). The ray's stretch inside the bounds box, from its entry e = o +
// t_entry d, is cut in halves recursively, depth first and nearest half first, with no
// stack: cell `index` at `depth` is s in [len index / 2^depth, len (index + 1) / 2^depth]
// along e + s d. For each cell the generated code gives intervals holding f and df/dt:
//   - f's interval excludes 0: no root, the cell is skipped;
//   - df/dt's excludes 0: f is monotone there, so the cell holds a root exactly when f
//     changes sign across it, and then only one, found by bisection to 8 units of the
//     tests' arithmetic's roundoff of t (2^-21 of t in f32, 2^-50 in f64, f evaluated in
//     it): the first root of the ray, since every cell before it was shown to hold
//     none, however thin the surface;
//   - else the cell is split, down to leaves 2^-21 of their t wide or at ROOT_MAX_DEPTH,
//     where a bounded interval of f holding 0 is a (touching) root at the leaf's middle,
//     and an unbounded one (a pole, e.g. of 1 / x) is none.
// At most ROOT_MAX_CELLS cells are evaluated; a ray that needs more is reported as a hit
// at the first cell left unresolved (it never misses the surface, but may report one
// where the intervals could not be resolved in time).
//
// Error bound: the reported t lies in a bracket [l, r] (the last bisection step, or the
// leaf) with the first root of f (its constants rounded to f32; point values of f are
// rounded as well), so the object-space hit point lies within (r - l) |d| of it; in the
// world within (r - l) |d_world|. (r - l) <= 2^-21 max(|l|, |r|).

fn IMPL_intersect(o_real: vec3<real>, d_real: vec3<real>, tmin_real: real, tmax_real: real) -> ShapeHit {
    // The cells are searched in f32; a sign change is bisected in `real` (f64 in the f64
    // mode, down to its resolution, with f in real: implicit_root_bisect).
    let o = vec3<f32>(o_real);
    let d = vec3<f32>(d_real);
    let span = implicit_clip(o, d, f32(tmin_real), f32(tmax_real), IMPL_LO, IMPL_HI);
    if !(span.x < span.y) {
        return shape_miss();
    }
    let entry = o + span.x * d;
    let len = span.y - span.x;
    var depth = 0u;
    var index = 0u;
    var a = 0.0;
    for (var cells = 0u; cells < ROOT_MAX_CELLS; cells += 1u) {
        let scale = bitcast<f32>((127u - depth) << 23u); // 2^-depth, exactly
        a = len * (f32(index) * scale);
        var b = len * (f32(index + 1u) * scale);
        if index + 1u == (1u << depth) {
            b = len;
        }
        let cell = iv_segment(entry, d, a, b);
        let f = IMPL_slope(cell[0], cell[1], d);
        if f.x <= 0.0 && f.y >= 0.0 {
            let monotone = f.z > 0.0 || f.w < 0.0;
            let bounded = max(abs(f.x), abs(f.y)) < IV_BIG;
            let leaf = depth >= ROOT_MAX_DEPTH
                || b - a <= ROOT_T_RESOLUTION * max(abs(span.x + a), abs(span.x + b));
            if !monotone && !leaf {
                depth += 1u;
                index *= 2u;
                continue;
            }
            if monotone || bounded {
                let fa = IMPL_value(entry + a * d);
                let fb = IMPL_value(entry + b * d);
                if (fa < 0.0) != (fb < 0.0) {
                    let entry_real = o_real + real(span.x) * d_real;
                    var l = real(a);
                    var r = real(b);
                    for (var j = 0u; j < max(64u, REAL_BISECTIONS); j += 1u) {
                        let m = 0.5 * (l + r);
                        if m <= l || m >= r || r - l <= 8.0 * REAL_EPSILON * abs(real(span.x) + m) {
                            break;
                        }
                        if (IMPL_value_real(entry_real + m * d_real) < 0.0) == (fa < 0.0) {
                            l = m;
                        } else {
                            r = m;
                        }
                    }
                    return ShapeHit(real(span.x) + 0.5 * (l + r), 0u);
                }
                if !monotone {
                    return ShapeHit(real(span.x + 0.5 * (a + b)), 0u);
                }
            }
        }
        // The next cell in depth-first order: up past the right halves, then across.
        while (index & 1u) == 1u {
            index >>= 1u;
            depth -= 1u;
        }
        if depth == 0u {
            return shape_miss();
        }
        index += 1u;
    }
    return ShapeHit(real(span.x + a), 0u);
}
