// A torus's spans for CSG (lib/csg.wgsl): every real root of torus.wgsl's quartic in the
// bounding sphere (which starts and ends outside the torus), isolated and refined the
// same way, taken in pairs: at most 2 spans, each of part 0. An odd count (a grazing
// double root split by rounding) drops the last root.

fn csg_torus_spans(o: vec3<real>, d: vec3<real>, rho: real, level: u32, code: u32) {
    let dl = length(d);
    let dn = d / dl;
    let ts = -dot(o, dn) / dl;
    let p = o - dot(o, dn) * dn;
    let g = dot(p, p);
    let bound = 1.05 * (1.0 + rho);
    if !(g < bound * bound) {
        return;
    }
    let h = sqrt(bound * bound - g);
    let lo = -h;
    let hi = h;
    let quartic = torus_quartic(p, dn, g, rho);
    let split = torus_monotone_splits(quartic, lo, hi);
    var roots = array<real, 4>(0.0, 0.0, 0.0, 0.0);
    var n = 0u;
    for (var i = 0u; i < 4u; i += 1u) {
        let root = torus_monotone_root(quartic, true, split[i], split[i + 1u]);
        if root.y > 0.5 {
            let s = torus_polish(p, dn, rho, root.x, split[i], split[i + 1u]);
            roots[n] = ts + s / dl;
            n += 1u;
        }
    }
    if n >= 2u {
        csg_push(level, roots[0], code, roots[1], code);
    }
    if n >= 4u {
        csg_push(level, roots[2], code, roots[3], code);
    }
}
