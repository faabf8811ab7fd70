// A torus's spans for CSG (lib/csg.wgsl): every real root of torus.wgsl's quartic in the
// bounding sphere (which starts and ends outside the torus), isolated and refined the
// same way, taken in pairs: at most 2 spans, each of part 0. An odd count (a grazing
// double root split by rounding) drops the last root.

fn csg_torus_spans(o: vec3<f32>, d: vec3<f32>, rho: f32, level: u32, code: u32) {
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
    let m = dot(p, dn);
    let e = g + 1.0 - rho * rho;
    let a2 = dn.x * dn.x + dn.z * dn.z;
    let a1 = 2.0 * (p.x * dn.x + p.z * dn.z);
    let a0 = p.x * p.x + p.z * p.z;
    let quartic = vec4<f32>(e * e - 4.0 * a0, 4.0 * m * e - 4.0 * a1, 4.0 * m * m + 2.0 * e - 4.0 * a2, 4.0 * m);
    let cubic = vec4<f32>(0.25 * quartic.y, 0.5 * quartic.z, 0.75 * quartic.w, 0.0);
    var k1 = lo;
    var k2 = lo;
    let disc = cubic.z * cubic.z - 3.0 * cubic.y;
    if disc > 0.0 {
        let w = -(cubic.z + select(-1.0, 1.0, cubic.z >= 0.0) * sqrt(disc));
        let x0 = w / 3.0;
        let x1 = select(cubic.y / w, x0, w == 0.0);
        k1 = clamp(min(x0, x1), lo, hi);
        k2 = clamp(max(x0, x1), lo, hi);
    }
    let c1 = torus_monotone_root(cubic, false, lo, k1);
    let r1 = select(lo, c1.x, c1.y > 0.5);
    let c2 = torus_monotone_root(cubic, false, k1, k2);
    let r2 = select(r1, c2.x, c2.y > 0.5);
    let c3 = torus_monotone_root(cubic, false, k2, hi);
    let r3 = select(r2, c3.x, c3.y > 0.5);
    let split = array<f32, 5>(lo, r1, r2, r3, hi);
    var roots = array<f32, 4>(0.0, 0.0, 0.0, 0.0);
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
