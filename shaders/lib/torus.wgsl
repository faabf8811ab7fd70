// A ring torus around the y axis with major radius 1 and minor radius rho = param < 1
// (the host folds the scene's major radius into the transform):
//   q(p) = (|p|^2 + 1 - rho^2)^2 - 4 (x^2 + z^2) = 0.
// Along the ray this is a quartic in s, the distance from the ray's closest approach to
// the centre along the unit direction (well-scaled coefficients, |s| <= 1 + rho inside
// the bounding sphere). Its real roots are isolated as in Yuksel, "High-Performance
// Polynomial Root Finding for Graphics" (HPG 2022): the quadratic q''' = 0 splits the
// interval where the cubic q' is monotone, the cubic's roots (found in those pieces)
// split it where the quartic is monotone, and each monotone piece holds at most one
// root, found when its ends differ in sign by safeguarded Newton steps (bisection
// whenever Newton leaves the bracket). Two roots close together, as at grazing angles,
// are always separated by a critical point, so no sign change is stepped over. The root
// is then polished by Newton steps on the signed distance (torus_polish).
// One part (0). (u, v): azimuth about y in [0, 1], angle around the tube in [0, 1].

// The monic cubic (c.w unused: s^3 + c.z s^2 + c.y s + c.x) or the monic quartic
// (s^4 + c.w s^3 + c.z s^2 + c.y s + c.x) at s: (value, derivative), by Horner.
fn torus_poly(c: vec4<real>, quartic: bool, s: real) -> vec2<real> {
    if quartic {
        let value = (((s + c.w) * s + c.z) * s + c.y) * s + c.x;
        let slope = ((4.0 * s + 3.0 * c.w) * s + 2.0 * c.z) * s + c.y;
        return vec2<real>(value, slope);
    }
    let value = ((s + c.z) * s + c.y) * s + c.x;
    let slope = (3.0 * s + 2.0 * c.z) * s + c.y;
    return vec2<real>(value, slope);
}

// The root in [a, b] of the polynomial, monotone there, if its values at a and b differ
// in sign (0 counts as positive): (root, 1), else (a, 0).
fn torus_monotone_root(c: vec4<real>, quartic: bool, a: real, b: real) -> vec2<real> {
    if !(a < b) {
        return vec2<real>(a, 0.0);
    }
    let fa = torus_poly(c, quartic, a).x;
    let fb = torus_poly(c, quartic, b).x;
    let a_negative = fa < 0.0;
    if a_negative == (fb < 0.0) {
        return vec2<real>(a, 0.0);
    }
    var l = a;
    var r = b;
    var x = 0.5 * (a + b);
    for (var i = 0u; i < 40u; i += 1u) {
        let f = torus_poly(c, quartic, x);
        if f.x == 0.0 {
            break;
        }
        if (f.x < 0.0) == a_negative {
            l = x;
        } else {
            r = x;
        }
        var next = x - f.x / f.y;
        if !(next > l && next < r) {
            next = 0.5 * (l + r);
        }
        if next == x {
            break;
        }
        x = next;
    }
    return vec2<real>(x, 1.0);
}

// Signed distance to the torus: |(|p.xz| - 1, p.y)| - rho. Its error stays near f32's
// epsilon where the quartic's (|p|^2 + 1 - rho^2)^2 - 4 |p.xz|^2 cancels down to about
// 8 rho times the distance, which for a thin tube limits the root's precision.
fn torus_distance(p: vec3<real>, rho: real) -> real {
    return length(vec2<real>(length(p.xz) - 1.0, p.y)) - rho;
}

// Two Newton steps on the signed distance along the ray from the quartic's root s,
// kept only while they stay inside the root's monotone piece [a, b] (so they cannot
// move to another root) and do not increase the distance.
fn torus_polish(p: vec3<real>, dn: vec3<real>, rho: real, s: real, a: real, b: real) -> real {
    var x = s;
    for (var i = 0u; i < 2u; i += 1u) {
        let q = p + x * dn;
        let radial = length(q.xz);
        let core = vec3<real>(q.x / radial, 0.0, q.z / radial);
        let g = length(q - core) - rho;
        let slope = dot(normalize(q - core), dn);
        let next = x - g / slope;
        if !(next >= a && next <= b) || !(abs(torus_distance(p + next * dn, rho)) <= abs(g)) {
            break;
        }
        x = next;
    }
    return x;
}

// The torus's implicit function along the ray p + s dn (p the closest approach to the
// centre, g = |p|^2, dn unit): q(s) = s^4 + c3 s^3 + c2 s^2 + c1 s + c0, as (c0, c1, c2, c3).
fn torus_quartic(p: vec3<real>, dn: vec3<real>, g: real, rho: real) -> vec4<real> {
    let m = dot(p, dn);
    let e = g + 1.0 - rho * rho;
    let a2 = dn.x * dn.x + dn.z * dn.z;
    let a1 = 2.0 * (p.x * dn.x + p.z * dn.z);
    let a0 = p.x * p.x + p.z * p.z;
    return vec4<real>(e * e - 4.0 * a0, 4.0 * m * e - 4.0 * a1, 4.0 * m * m + 2.0 * e - 4.0 * a2, 4.0 * m);
}

// lo <= r1 <= r2 <= r3 <= hi: the points between which the quartic is monotone (its
// derivative's roots, found in turn between the second derivative's roots k1 <= k2).
fn torus_monotone_splits(quartic: vec4<real>, lo: real, hi: real) -> array<real, 5> {
    // q' / 4, a monic cubic; its derivative 3 s^2 + 2 b2 s + b1 has the roots k1 <= k2.
    let cubic = vec4<real>(0.25 * quartic.y, 0.5 * quartic.z, 0.75 * quartic.w, 0.0);
    var k1 = lo;
    var k2 = lo;
    let disc = cubic.z * cubic.z - 3.0 * cubic.y;
    if disc > 0.0 {
        let w = -(cubic.z + select(real(-1.0), real(1.0), cubic.z >= 0.0) * sqrt(disc));
        let x0 = w / 3.0;
        let x1 = select(cubic.y / w, x0, w == 0.0);
        k1 = clamp(min(x0, x1), lo, hi);
        k2 = clamp(max(x0, x1), lo, hi);
    }
    // The cubic's roots r1 <= r2 <= r3 (a missing one repeats the previous split point).
    let c1 = torus_monotone_root(cubic, false, lo, k1);
    let r1 = select(lo, c1.x, c1.y > 0.5);
    let c2 = torus_monotone_root(cubic, false, k1, k2);
    let r2 = select(r1, c2.x, c2.y > 0.5);
    let c3 = torus_monotone_root(cubic, false, k2, hi);
    let r3 = select(r2, c3.x, c3.y > 0.5);
    return array<real, 5>(lo, r1, r2, r3, hi);
}

fn torus_intersect(o: vec3<real>, d: vec3<real>, tmin: real, tmax: real, rho: real) -> ShapeHit {
    let dl = length(d);
    let dn = d / dl;
    let ts = -dot(o, dn) / dl; // t of the closest approach to the centre
    let p = o - dot(o, dn) * dn;
    let g = dot(p, p);
    // The bounding sphere touches the torus along its outer equator: enlarged by 5%, the
    // interval starts strictly outside (q > 0) unless tmin cuts it.
    let bound = 1.05 * (1.0 + rho);
    if !(g < bound * bound) {
        return shape_miss(); // misses the bounding sphere (or a degenerate direction)
    }
    let h = sqrt(bound * bound - g);
    let lo = max(-h, (tmin - ts) * dl);
    let hi = min(h, (tmax - ts) * dl);
    if !(lo < hi) {
        return shape_miss();
    }
    let quartic = torus_quartic(p, dn, g, rho);
    let split = torus_monotone_splits(quartic, lo, hi);
    for (var i = 0u; i < 4u; i += 1u) {
        let root = torus_monotone_root(quartic, true, split[i], split[i + 1u]);
        if root.y > 0.5 {
            let s = torus_polish(p, dn, rho, root.x, split[i], split[i + 1u]);
            let t = ts + s / dl;
            if t > tmin && t < tmax {
                return ShapeHit(t, 0u);
            }
        }
    }
    return shape_miss();
}

// The point is re-projected onto the torus: c = the nearest point of the core circle (p's
// xz direction, within gamma(3) of itself of the circle), then c + rho (p - c) / |p - c|.
// Its error: c's, carried through the direction to p (scaled by rho / |p - c|), the
// direction's own rounding and the sum's, bounded together by gamma(6) of |c|, |q| and
// (1 + rho) max(1, rho / |p - c|). Off the axis only (a ring torus has no hit there);
// a point on the axis is left where it is, within 1 + rho of the surface.
fn torus_surface(p: vec3<f32>, part: u32, rho: f32) -> ShapeSurface {
    // From the nearest point of the core circle to p.
    let radial = length(p.xz);
    var n = vec3<f32>(0.0, select(-1.0, 1.0, p.y >= 0.0), 0.0);
    var q = p;
    var err = vec3<f32>(1.0 + rho);
    if radial > 0.0 {
        let c = vec3<f32>(p.x / radial, 0.0, p.z / radial);
        n = p - c;
        let tube = length(n);
        if tube > 0.0 {
            q = c + n * (rho / tube);
            err = gamma(6.0) * (abs(c) + abs(q) + vec3<f32>((1.0 + rho) * max(1.0, rho / tube)));
        }
    }
    let v = atan2(p.y, radial - 1.0) * (1.0 / TAU) + 0.5;
    return ShapeSurface(n, vec2<f32>(shape_azimuth(p.x, p.z), v), q, err);
}
