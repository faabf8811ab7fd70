fn no_hit() -> Hit {
    var h: Hit;
    h.object = NO_HIT;
    h.t = -1.0;
    return h;
}

// Slab test of the box [lo, hi] against a ray given by origin and 1/dir, within (tmin, tmax).
// Returns the entry distance, or a value > tmax on a miss. inv_dir is finite
// (safe_inverse), so no slab distance is NaN. Each slab's exit distance is enlarged by
// 1 + 2 gamma(3) (Ize 2013; pbrt-v4 6.1.2), which bounds the rounding of the subtraction
// and the multiplication: a ray through a box's corner or edge, where a primitive's vertex
// lies, is never culled by rounding. The min and max are lt_min/lt_max: see there.
fn ray_box(origin: vec3<f32>, inv_dir: vec3<f32>, tmin: f32, tmax: f32, lo: vec3<f32>, hi: vec3<f32>) -> f32 {
    let t0 = (lo - origin) * inv_dir;
    let t1 = (hi - origin) * inv_dir;
    let entry = lt_min3(t0, t1);
    let exit = lt_max3(t0, t1) * ROBUST_EXIT;
    let near = lt_max(lt_max(entry.x, entry.y), lt_max(entry.z, tmin));
    let far = lt_min(lt_min(exit.x, exit.y), lt_min(exit.z, tmax));
    return select(BOX_MISS, near, near <= far);
}

// min and max written as a comparison and a select, for operands that are never NaN: the
// same values as min/max there. WGSL's min/max may not return NaN for one NaN operand,
// which llvmpipe (lavapipe) builds as a min, a NaN test and a blend, three instructions;
// `a < b ? a : b` is x86's single minps. The slab test, the hot loop of every traversal,
// has twelve per box.
fn lt_min(a: f32, b: f32) -> f32 {
    return select(b, a, a < b);
}

fn lt_max(a: f32, b: f32) -> f32 {
    return select(b, a, a > b);
}

fn lt_min3(a: vec3<f32>, b: vec3<f32>) -> vec3<f32> {
    return select(b, a, a < b);
}

fn lt_max3(a: vec3<f32>, b: vec3<f32>) -> vec3<f32> {
    return select(b, a, a > b);
}

// 1 + 2 gamma(3), gamma(n) = n eps / (1 - n eps), eps = 2^-24.
const ROBUST_EXIT: f32 = 1.0000003576;

const BOX_MISS: f32 = 3.0e38;

// An affine map given by the three rows (xyz: linear part, w: translation) of a 3x4
// matrix: world to object for shapes and instances, which store M^-1.
struct Affine {
    row0: vec4<f32>,
    row1: vec4<f32>,
    row2: vec4<f32>,
}

// Every ray is traced with its direction scaled by a power of two 2^-e so that its largest
// component lies in [1, 2) (and t, tmin and tmax by 2^e): exact, so the answer cannot
// depend on the direction's length (a t scales by exactly 2^-k when d does by 2^k), and no
// test squares a direction into overflow (|d| > 1.8e19) or underflow (|d| < 1e-22).
// Zero, denormal and infinite largest components are left alone (e = 0).
fn ray_scale_exponent(d: vec3<f32>) -> i32 {
    let m = max(max(abs(d.x), abs(d.y)), abs(d.z));
    let biased = i32((bitcast<u32>(m) >> 23u) & 0xffu);
    return select(biased - 127, 0, biased == 0 || biased == 255);
}

fn ray_scaled(ray: Ray, e: i32) -> Ray {
    return Ray(ray.origin, ldexp(ray.tmin, e), ldexp(ray.dir, vec3<i32>(-e)), ldexp(ray.tmax, e));
}

// M's translation T, split into T_hi (the w of M's rows) and T_lo = T - T_hi (the w of
// M^-1's rows, which need none: points go to object space as L^-1 ((p - T_hi) - T_lo)).
fn affine_translation(m: Affine) -> vec3<f32> {
    return vec3<f32>(m.row0.w, m.row1.w, m.row2.w);
}

// A world point into object space, L^-1 ((p - T_hi) - T_lo) for M = (L, T): the point is
// taken relative to the object's origin in world space first, where a shape far from the
// world origin and the points near it are close (the subtraction is then exact, Sterbenz),
// and only then by L^-1; folding the translation into M^-1 would round p's large
// coordinates and cancel them afterwards, losing the digits that place the hit.
fn affine_point_to_object(to_object: Affine, to_world: Affine, p: vec3<f32>) -> vec3<f32> {
    return affine_dir(to_object, (p - affine_translation(to_world)) - affine_translation(to_object));
}

fn affine_point(m: Affine, p: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(m.row0.xyz, p) + m.row0.w, dot(m.row1.xyz, p) + m.row1.w, dot(m.row2.xyz, p) + m.row2.w);
}

// Directions are not normalised: t is the same before and after the map.
fn affine_dir(m: Affine, d: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(m.row0.xyz, d), dot(m.row1.xyz, d), dot(m.row2.xyz, d));
}

// For m = M^-1: the world normal (M^-1)^T n of an object-space normal n, normalised.
fn affine_normal_back(m: Affine, n: vec3<f32>) -> vec3<f32> {
    return normalize(m.row0.xyz * n.x + m.row1.xyz * n.y + m.row2.xyz * n.z);
}

// 1 / d for the slab test, with zero (and denormal) components replaced by +-1e-30 first:
// an exact 1 / 0 = inf would turn (lo - o) * inf into NaN for a ray starting exactly on a
// slab's plane (an axis-aligned ray through a vertex at 0), and NaN makes min/max
// undefined. With a huge finite inverse the slab is [0, huge): the ray counts as touching
// it, the conservative answer. Rays parallel to a slab and outside it still miss.
fn safe_inverse(d: vec3<f32>) -> vec3<f32> {
    let tiny = 1.0e-30;
    let sign = select(vec3<f32>(-1.0), vec3<f32>(1.0), d >= vec3<f32>(0.0));
    return 1.0 / select(d, sign * tiny, abs(d) < vec3<f32>(tiny));
}

// Records a candidate hit at t when it lies in (tmin, closest so far); returns whether it
// did. During traversal Hit.prim holds the primitive's slot and Hit.object its kind tag.
fn record_hit(hit: ptr<function, Hit>, t: f32, tmin: f32, slot: u32, kind: u32) -> bool {
    if t > tmin && t < (*hit).t {
        (*hit).t = t;
        (*hit).prim = slot;
        (*hit).object = kind;
        return true;
    }
    return false;
}

// sum_j |m_ij| a_j: the linear part's absolute values applied to a (non-negative) vector.
fn affine_abs_dir(m: Affine, a: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(dot(abs(m.row0.xyz), a), dot(abs(m.row1.xyz), a), dot(abs(m.row2.xyz), a));
}

// sum_j |m_ij| a_j + |t_i|, for a = |p|: bounds the magnitudes in the terms of m p.
fn affine_abs_point(m: Affine, a: vec3<f32>) -> vec3<f32> {
    return affine_abs_dir(m, a) + abs(vec3<f32>(m.row0.w, m.row1.w, m.row2.w));
}

// An object-space point with error, moved to world space by to_world = M: the point
// M q and its error (pbrt-v4 6.8.6): (1 + gamma(3)) |M| err_q from q's own error, and
// gamma(3) (|M| |q| + |T|) from rounding the product, plus |T_lo|, the part of M's
// translation that the f32 map leaves out. A ray spawned near p is moved back into object
// space by affine_point_to_object, which rounds by up to gamma(5) |L^-1| (|p - T_hi| +
// |T_lo|) there (two subtractions and a dot product), gamma(6) because L and L^-1 are each
// rounded to f32 from one f64 map: |M| times that joins the world error, so the spawned
// origin is outside the surface in object space too.
fn point_error_to_world(to_world: Affine, to_object: Affine, q: PointError) -> PointError {
    let p = affine_point(to_world, q.p);
    let t_lo = abs(affine_translation(to_object));
    var err = (1.0 + gamma(3.0)) * affine_abs_dir(to_world, q.err) + gamma(3.0) * affine_abs_point(to_world, abs(q.p)) + t_lo;
    let local = abs(p - affine_translation(to_world)) + err + t_lo;
    err += affine_abs_dir(to_world, gamma(6.0) * affine_abs_dir(to_object, local));
    return PointError(p, err);
}

// The point of barycentrics (1 - b1 - b2, b1, b2) and its error, gamma(7) sum |b_i p_i|
// (pbrt-v4 6.8.5): on the triangle's plane up to that, whatever the barycentrics' own error.
fn barycentric_point(v0: vec3<f32>, v1: vec3<f32>, v2: vec3<f32>, b1: f32, b2: f32) -> PointError {
    let b0 = 1.0 - b1 - b2;
    let p = v0 * b0 + v1 * b1 + v2 * b2;
    return PointError(p, gamma(7.0) * (abs(v0 * b0) + abs(v1 * b1) + abs(v2 * b2)));
}
