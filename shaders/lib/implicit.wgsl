// Implicit surfaces (layout::SHAPE_IMPLICIT): f(p) = 0 inside an object-space box, inside
// where f < 0. The host compiles each scene's expressions (host/shaders/implicit.rs) into
//   implicit_<i>_value(p) -> f32                   f at a point
//   implicit_<i>_value_real(p) -> real             the same in `real` (f64 in the f64
//                                                  mode; sin, cos and powers in f32)
//   implicit_<i>_slope(lo, hi, d) -> vec4<f32>     intervals holding f (xy) and df/dt (zw)
//                                                  over the box [lo, hi], along o + t d
//   implicit_<i>_gradient(p) -> vec3<f32>          grad f (forward-mode dual numbers)
// and a root finder per surface (lib/implicit_interval.wgsl or implicit_lipschitz.wgsl),
// built from the helpers below; implicit_intersect / implicit_surface switch on the
// surface's index, which the shape record's param holds as bits.
//
// Intervals are vec2<f32>(lo, hi). WGSL has no directed rounding, so every rounded bound
// moves outwards: by IV_ROUND relative after + - * (1 ulp: twice round-to-nearest's
// error), by IV_EPS after / and sqrt (4 ulp: the Vulkan bounds are 2.5 and 3), plus
// IV_TINY (underflow); sin and cos by an absolute amount growing with the argument (see
// iv_wave). Bounds are clamped to [-IV_BIG, IV_BIG]: no
// bound is ever infinite or NaN (0 * inf and inf - inf cannot arise); a quotient by an
// interval touching 0 is the whole line [-IV_BIG, IV_BIG].

const IV_ROUND: f32 = 1.1920929e-7; // 2^-23
const IV_EPS: f32 = 4.76837158e-7; // 2^-21
const IV_TINY: f32 = 1.0e-30;
const IV_BIG: f32 = 1.0e18;
const INV_TAU: f32 = 0.159154943091895;

fn iv_clamp(v: vec2<f32>) -> vec2<f32> {
    return clamp(v, vec2<f32>(-IV_BIG), vec2<f32>(IV_BIG));
}

// v with each bound moved outwards by rel of its size plus IV_TINY.
fn iv_out(v: vec2<f32>, rel: f32) -> vec2<f32> {
    let c = iv_clamp(v);
    let w = abs(c) * rel + IV_TINY;
    return iv_clamp(vec2<f32>(c.x - w.x, c.y + w.y));
}

fn iv_hull4(p: vec4<f32>) -> vec2<f32> {
    return vec2<f32>(min(min(p.x, p.y), min(p.z, p.w)), max(max(p.x, p.y), max(p.z, p.w)));
}

fn iv_add(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    return iv_out(a + b, IV_ROUND);
}

fn iv_sub(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    return iv_out(vec2<f32>(a.x - b.y, a.y - b.x), IV_ROUND);
}

fn iv_neg(a: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(-a.y, -a.x);
}

fn iv_mul(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    return iv_out(iv_hull4(vec4<f32>(a.x * b.x, a.x * b.y, a.y * b.x, a.y * b.y)), IV_ROUND);
}

// a * a: never negative (tighter than iv_mul(a, a)).
fn iv_sqr(a: vec2<f32>) -> vec2<f32> {
    let s = a * a;
    if a.x >= 0.0 {
        return iv_out(s, IV_ROUND);
    }
    if a.y <= 0.0 {
        return iv_out(s.yx, IV_ROUND);
    }
    return iv_out(vec2<f32>(0.0, max(s.x, s.y)), IV_ROUND);
}

fn iv_div(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    if b.x <= IV_TINY && b.y >= -IV_TINY {
        return vec2<f32>(-IV_BIG, IV_BIG);
    }
    return iv_out(iv_hull4(vec4<f32>(a.x / b.x, a.x / b.y, a.y / b.x, a.y / b.y)), IV_EPS);
}

// a^n from the bounds' powers p = (a.x^n, a.y^n) (computed by repeated squaring, n - 1
// roundings at most: rel covers them): monotone for odd n, and for even n never negative.
fn iv_powi(a: vec2<f32>, p: vec2<f32>, odd: bool, rel: f32) -> vec2<f32> {
    if odd || a.x >= 0.0 {
        return iv_out(p, rel);
    }
    if a.y <= 0.0 {
        return iv_out(p.yx, rel);
    }
    return iv_out(vec2<f32>(0.0, max(p.x, p.y)), rel);
}

// max(x, 0)^r (r not an integer), as exp2(r log2 x) with 0 handled: 0 for r > 0, IV_BIG for r < 0.
fn implicit_pow(x: f32, r: f32) -> f32 {
    if x <= 0.0 {
        return select(0.0, IV_BIG, r < 0.0);
    }
    return exp2(r * log2(x));
}

// max(a, 0)^r: monotone (increasing for r > 0, decreasing for r < 0). exp2 and log2 carry
// errors of a few ulp each, and log2's error is multiplied by |r log2 x|: each bound moves
// out by 2^-19 (1 + |r log2 x|) of its size.
fn iv_powr(a: vec2<f32>, r: f32) -> vec2<f32> {
    let e = vec2<f32>(implicit_pow(a.x, r), implicit_pow(a.y, r));
    let l = abs(r * log2(max(max(a, vec2<f32>(0.0)), vec2<f32>(1.0e-30))));
    let rel = 1.9073486e-6 * (1.0 + l);
    let v = iv_clamp(vec2<f32>(min(e.x, e.y), max(e.x, e.y)));
    let w = abs(v) * select(rel.yx, rel, e.x <= e.y) + IV_TINY;
    return iv_clamp(vec2<f32>(v.x - w.x, v.y + w.y));
}

fn iv_sqrt(a: vec2<f32>) -> vec2<f32> {
    return iv_out(sqrt(max(a, vec2<f32>(0.0))), IV_EPS);
}

fn iv_abs(a: vec2<f32>) -> vec2<f32> {
    if a.x >= 0.0 {
        return a;
    }
    if a.y <= 0.0 {
        return vec2<f32>(-a.y, -a.x);
    }
    return vec2<f32>(0.0, max(-a.x, a.y));
}

fn iv_min(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    return min(a, b);
}

fn iv_max(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    return max(a, b);
}

fn iv_hull(a: vec2<f32>, b: vec2<f32>) -> vec2<f32> {
    return vec2<f32>(min(a.x, b.x), max(a.y, b.y));
}

// Slopes (intervals of df/dt) of abs, min and max from their arguments' values va, vb and
// slopes sa, sb: where the value interval decides which branch is taken, that branch's
// slope; else the hull of both (abs: of s and -s).
fn iv_abs_slope(va: vec2<f32>, sa: vec2<f32>) -> vec2<f32> {
    if va.x >= 0.0 {
        return sa;
    }
    if va.y <= 0.0 {
        return iv_neg(sa);
    }
    let m = max(abs(sa.x), abs(sa.y));
    return vec2<f32>(-m, m);
}

fn iv_min_slope(va: vec2<f32>, vb: vec2<f32>, sa: vec2<f32>, sb: vec2<f32>) -> vec2<f32> {
    if va.y < vb.x {
        return sa;
    }
    if vb.y < va.x {
        return sb;
    }
    return iv_hull(sa, sb);
}

fn iv_max_slope(va: vec2<f32>, vb: vec2<f32>, sa: vec2<f32>, sb: vec2<f32>) -> vec2<f32> {
    if va.x > vb.y {
        return sa;
    }
    if vb.x > va.y {
        return sb;
    }
    return iv_hull(sa, sb);
}

// The range of a wave (sin or cos) over a, given its values va and vb at the bounds. In
// turns u = x / 2 pi + shift (shift 0 for sin, 1/4 for cos) the maxima lie at u = 1/4 + k
// and the minima at u = 3/4 + k; an interval holding one reaches 1 (or -1). The turn
// bounds move out by 2^-21 of their size plus 1e-6, the values by 1e-6 plus 2^-22 of the
// argument (range reduction of f32 arguments loses about that much). Arguments beyond
// 1e5 in size, or intervals longer than 6 (< 2 pi), give [-1, 1].
fn iv_wave(a: vec2<f32>, va: f32, vb: f32, shift: f32) -> vec2<f32> {
    let m = max(abs(a.x), abs(a.y));
    if !(a.y - a.x < 6.0) || !(m < 1.0e5) {
        return vec2<f32>(-1.0, 1.0);
    }
    let turns = m * INV_TAU * IV_EPS + 1.0e-6;
    let ulo = a.x * INV_TAU + shift - turns;
    let uhi = a.y * INV_TAU + shift + turns;
    let has_max = floor(uhi - 0.25) >= ceil(ulo - 0.25);
    let has_min = floor(uhi - 0.75) >= ceil(ulo - 0.75);
    let slack = 1.0e-6 + m * 2.38418579e-7;
    let lo = select(min(va, vb) - slack, -1.0, has_min);
    let hi = select(max(va, vb) + slack, 1.0, has_max);
    return clamp(vec2<f32>(lo, hi), vec2<f32>(-1.0), vec2<f32>(1.0));
}

fn iv_sin(a: vec2<f32>) -> vec2<f32> {
    return iv_wave(a, sin(a.x), sin(a.y), 0.0);
}

fn iv_cos(a: vec2<f32>) -> vec2<f32> {
    return iv_wave(a, cos(a.x), cos(a.y), 0.25);
}

// The box holding the points o + t d for t in [a, b]: the bounds' rounding is at most 2^-23
// of |o| + |t d| (one product, one sum), and moves them out by twice that.
fn iv_segment(o: vec3<f32>, d: vec3<f32>, a: f32, b: f32) -> array<vec3<f32>, 2> {
    let pa = o + a * d;
    let pb = o + b * d;
    let slack = (abs(o) + max(abs(a), abs(b)) * abs(d)) * (2.0 * IV_ROUND) + vec3<f32>(IV_TINY);
    return array<vec3<f32>, 2>(min(pa, pb) - slack, max(pa, pb) + slack);
}

// Dual numbers (value, d/dx, d/dy, d/dz) for gradients.
fn dual_mul(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(a.x * b.x, a.x * b.yzw + b.x * a.yzw);
}

fn dual_div(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(a.x / b.x, (a.yzw * b.x - a.x * b.yzw) / (b.x * b.x));
}

fn dual_sqrt(a: vec4<f32>) -> vec4<f32> {
    if a.x <= 0.0 {
        return vec4<f32>(0.0);
    }
    let s = sqrt(a.x);
    return vec4<f32>(s, a.yzw * (0.5 / s));
}

fn dual_abs(a: vec4<f32>) -> vec4<f32> {
    return select(a, -a, a.x < 0.0);
}

fn dual_sin(a: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(sin(a.x), cos(a.x) * a.yzw);
}

fn dual_cos(a: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(cos(a.x), -sin(a.x) * a.yzw);
}

fn dual_min(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return select(b, a, a.x <= b.x);
}

fn dual_max(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return select(b, a, a.x >= b.x);
}

// a^n from below = a.x^(n - 1), n >= 1.
fn dual_powi(a: vec4<f32>, below: f32, n: f32) -> vec4<f32> {
    return vec4<f32>(below * a.x, (n * below) * a.yzw);
}

fn dual_powr(a: vec4<f32>, r: f32) -> vec4<f32> {
    if a.x <= 0.0 {
        return vec4<f32>(implicit_pow(a.x, r), 0.0, 0.0, 0.0);
    }
    let v = implicit_pow(a.x, r);
    return vec4<f32>(v, (r * v / a.x) * a.yzw);
}

// The ray's stretch (near, far) inside the box [lo, hi] and (tmin, tmax); empty when
// near >= far. Zero direction components as in the BVH's slab test (safe_inverse).
fn implicit_clip(o: vec3<f32>, d: vec3<f32>, tmin: f32, tmax: f32, lo: vec3<f32>, hi: vec3<f32>) -> vec2<f32> {
    let inv = safe_inverse(d);
    let t0 = (lo - o) * inv;
    let t1 = (hi - o) * inv;
    let near = max(max(min(t0.x, t1.x), min(t0.y, t1.y)), max(min(t0.z, t1.z), tmin));
    let far = min(min(max(t0.x, t1.x), max(t0.y, t1.y)), min(max(t0.z, t1.z), tmax));
    return vec2<f32>(near, far);
}

// The surface record at the object point p of a hit from grad f at p and f([p, p]), the
// outward-rounded interval of f at p (it holds the exact f(p) whatever the rounding of
// its evaluation): the normal points to f > 0 (outwards); (u, v) are the normal's
// longitude and colatitude, as for blobs. The surface lies within |f(p)| / |grad f| of p
// to first order; twice that, taken on every axis, is p's error bound (as for blobs),
// at least gamma(3) |p| and, where the gradient vanishes or overflows, 1e-3 of |p| + 1.
fn implicit_gradient_surface(p: vec3<f32>, g: vec3<f32>, f: vec2<f32>) -> ShapeSurface {
    let residual = max(abs(f.x), abs(f.y));
    let slope = length(g);
    var dist = 1.0e-3 * (max(max(abs(p.x), abs(p.y)), abs(p.z)) + 1.0);
    if slope > 0.0 && slope < 3.0e38 && residual < 3.0e38 {
        dist = min(2.0 * residual / slope, dist);
    }
    let err = max(vec3<f32>(dist), gamma(3.0) * abs(p));
    // Scaled by its largest component first, so that neither a huge nor a tiny gradient
    // overflows or underflows in normalize; a zero or non-finite one gives +y.
    let m = max(max(abs(g.x), abs(g.y)), abs(g.z));
    var normal = vec3<f32>(0.0, 1.0, 0.0);
    if m > 0.0 && m < 3.0e38 {
        normal = g / m;
    }
    let u = normalize(normal);
    return ShapeSurface(normal, vec2<f32>(shape_azimuth(u.x, u.z), acos(clamp(u.y, -1.0, 1.0)) / PI), p, err);
}
