// Analytic shapes (layout.wgsl's Shape): each kind is intersected in its own object
// space. A world ray (o, d) becomes (M^-1 o, M^-1 d) (the origin taken relative to the
// shape's own origin first: lib/ray.wgsl's affine_point_to_object), the direction NOT normalised, so
// a hit's t is the same in both spaces; normals return by the inverse transpose. The
// kind modules (unit_sphere, disk, box, cylinder, cone, torus.wgsl) each provide
//   KIND_intersect(o, d, tmin, tmax, param) -> ShapeHit: the closest hit in (tmin, tmax)
//   KIND_surface(p, part, param) -> ShapeSurface: at the object point p = o + t d of a
//     hit, the point re-projected onto the surface with a bound on its error (pbrt-v4
//     6.8.5: exact for planar faces and caps, gamma(n) of the coordinates where a
//     curved surface is re-projected), the normal and (u, v)
// and the host composes shape_leaf / shape_finalize over the kinds present.

// A candidate hit in object space: t (in the tests' `real` arithmetic), and which part
// of the shape (a face, a cap); part == SHAPE_NO_PART for none.
struct ShapeHit {
    t: real,
    part: u32,
}

// Object-space surface data at a hit: the outward normal (any length), (u, v), and the
// hit point on the surface with its error bound.
struct ShapeSurface {
    normal: vec3<f32>,
    uv: vec2<f32>,
    point: vec3<f32>,
    error: vec3<f32>,
}

const SHAPE_NO_PART: u32 = 0xffffffffu;
const TAU: f32 = 6.28318530717959;

// The two roots (t0, t1) of a t^2 + 2 b t + c = 0, unordered, given its discriminant
// disc = b^2 - a c >= 0 as the caller computes it (a (1 - |l|^2) for the quadrics, which
// keeps its precision far from the surface): t0 = q / a and t1 = c / q with
// q = -(b + sign(b) sqrt(disc)), so neither root cancels; t1 = t0 for a double root at q = 0.
fn shape_quadratic_roots(a: real, b: real, c: real, disc: real) -> vec2<real> {
    let q = -(b + select(real(-1.0), real(1.0), b >= 0.0) * sqrt(disc));
    let t0 = q / a;
    return vec2<real>(t0, select(c / q, t0, q == 0.0));
}

// Whether o + t d lies in [-1, 1], as (o - 1) + t d <= 0 <= (o + 1) + t d: o -+ 1 is exact
// where o is near the bound (Sterbenz), where o + t d would round to the bound itself (a
// ray grazing a cap from just above it took the body's root above the cap).
fn shape_in_slab(o: real, d: real, t: real) -> bool {
    return (o - 1.0) + t * d <= 0.0 && (o + 1.0) + t * d >= 0.0;
}

// Whether the point of o + t d in a cap's or disk's plane lies in the unit disk about the
// y axis, x^2 + z^2 <= 1, in `wide` (f64 where the device has it): the point's f32
// rounding and the squares' were a large part of the margin of a ray grazing the rim.
fn shape_in_unit_disk(o: vec3<real>, d: vec3<real>, t: real) -> bool {
    let x = wide(o.x) + wide(t) * wide(d.x);
    let z = wide(o.z) + wide(t) * wide(d.z);
    return x * x + z * z <= 1.0;
}

fn shape_miss() -> ShapeHit {
    return ShapeHit(0.0, SHAPE_NO_PART);
}

// best, or (t, part) if t lies in (tmin, tmax) and is closer. NaN and +-inf never pass.
fn shape_nearer(best: ShapeHit, t: real, part: u32, tmin: real, tmax: real) -> ShapeHit {
    if t > tmin && t < tmax && (best.part == SHAPE_NO_PART || t < best.t) {
        return ShapeHit(t, part);
    }
    return best;
}

// The nearest t a kind's test may return (as its tmin when the ray's is smaller): the
// roots' own rounding, gamma(16) of the object-space coordinates in play (|o| and the
// shapes' extent 2), as a distance along d. A ray spawned just off the surface (lib/
// spawn_error_bounds.wgsl) is outside it by a few ulps of its world position, which for
// a shape about as far from the world origin as its own size is as little as the roots'
// rounding; closer hits than this may lie behind the origin (the role of pbrt-v4's
// conservative t tests, 6.8.4), and are not taken. CSG trees, whose nodes each have their
// own object space, are left alone.
fn shape_t_floor(o: vec3<real>, d: vec3<real>) -> real {
    let a = abs(o);
    return real_gamma(16.0) * (max(max(a.x, a.y), a.z) + 2.0) / length(d);
}

fn shape_point_to_object(s: Shape, p: vec3<f32>) -> vec3<f32> {
    return affine_point_to_object(Affine(s.to_object0, s.to_object1, s.to_object2), Affine(s.to_world0, s.to_world1, s.to_world2), p);
}

fn shape_dir_to_object(s: Shape, d: vec3<f32>) -> vec3<f32> {
    return affine_dir(Affine(s.to_object0, s.to_object1, s.to_object2), d);
}

// The same two maps for the tests, computed in `wide` (f64 where the device has it) and
// rounded once to `real`: each object-space coordinate is then right to its own last
// place, where f32's dot products left eps of |p - T| in it (a ray from just off a
// rotated disk's plane, its o.y a small difference of large terms, lost t's digits).
// Points and directions come in `real` (a CSG tree's nodes each map the ray again).
fn shape_point_to_object_real(s: Shape, p: vec3<real>) -> vec3<real> {
    let t_hi = vec3<wide>(vec3<f32>(s.to_world0.w, s.to_world1.w, s.to_world2.w));
    let t_lo = vec3<wide>(vec3<f32>(s.to_object0.w, s.to_object1.w, s.to_object2.w));
    return vec3<real>(shape_linear_wide(s, (vec3<wide>(p) - t_hi) - t_lo));
}

fn shape_dir_to_object_real(s: Shape, d: vec3<real>) -> vec3<real> {
    return vec3<real>(shape_linear_wide(s, vec3<wide>(d)));
}

fn shape_linear_wide(s: Shape, v: vec3<wide>) -> vec3<wide> {
    return vec3<wide>(dot(vec3<wide>(s.to_object0.xyz), v), dot(vec3<wide>(s.to_object1.xyz), v), dot(vec3<wide>(s.to_object2.xyz), v));
}

// (M^-1)^T n: the rows of M^-1 weighted by n's components.
fn shape_normal_to_world(s: Shape, n: vec3<f32>) -> vec3<f32> {
        return affine_normal_back(Affine(s.to_object0, s.to_object1, s.to_object2), n);
}

// The azimuth of (x, z) about the y axis, mapped to [0, 1] (as the world sphere's u).
fn shape_azimuth(x: f32, z: f32) -> f32 {
    return atan2(z, x) * (1.0 / TAU) + 0.5;
}

// The world-space hit from the object-space surface data: the point and its error by M
// (lib/ray.wgsl's point_error_to_world), the normal by (M^-1)^T.
fn shape_finish(s: Shape, ray: Ray, surface: ShapeSurface, hit: ptr<function, Hit>) {
    (*hit).normal = shape_normal_to_world(s, surface.normal);
    let to_object = Affine(s.to_object0, s.to_object1, s.to_object2);
    let p = point_error_to_world(Affine(s.to_world0, s.to_world1, s.to_world2), to_object, PointError(surface.point, surface.error));
    (*hit).point = p.p;
    (*hit).error = p.err;
    (*hit).u = surface.uv.x;
    (*hit).v = surface.uv.y;
    (*hit).object = s.object;
    (*hit).material = s.material;
    (*hit).prim = 0u;
}
