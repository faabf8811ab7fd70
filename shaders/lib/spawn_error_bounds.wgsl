// Spawned rays by error bounds (ray_origin = "error-bounds", the default; pbrt 4th ed.
// 6.8.6): the origin is the hit point moved along the geometric normal, to the side the
// ray leaves on, by dot(|n|, err) (the farthest the error box reaches along n), then each
// component rounded one float further from the surface, which covers the rounding of
// the move itself. The ray starts outside the error box, so it cannot re-hit the
// surface it leaves, and tmin is 0. Used by the shade stage, the glass-shadow stepping
// and the query API's spawn kernel alike.

// The origin of a ray leaving p (with its error) in direction w; n: the geometric normal
// (unit, either side).
fn offset_ray_origin(p: PointError, n: vec3<f32>, w: vec3<f32>) -> vec3<f32> {
    let side = select(-n, n, dot(w, n) >= 0.0);
    let po = p.p + dot(abs(n), p.err) * side;
    let down = select(po, next_float_down(po), side < vec3<f32>(0.0));
    return select(down, next_float_up(po), side > vec3<f32>(0.0));
}

// A ray leaving p along w (any length) to infinity.
fn spawn_ray(p: PointError, n: vec3<f32>, w: vec3<f32>) -> Ray {
    return Ray(offset_ray_origin(p, n, w), 0.0, w, f32_infinity());
}

// Each component of d = goal - origin is rounded by at most 2^-24 of itself, so the
// ray's points for t <= 1 - 2^-23 stay short of the goal in every component.
const SPAWN_TO_TMAX: f32 = 0.99999988;

// A ray from p towards goal (a point without error, such as a point light), t = 1 at
// the goal, stopping short of it.
fn spawn_ray_to(p: PointError, n: vec3<f32>, goal: vec3<f32>) -> Ray {
    let origin = offset_ray_origin(p, n, goal - p.p);
    return Ray(origin, 0.0, goal - origin, SPAWN_TO_TMAX);
}
