// Spawned rays by a fixed epsilon (ray_origin = "epsilon" or { epsilon = d }): the classic
// remedy, kept for comparison. The origin is the hit point itself and hits nearer than
// RAY_EPSILON (a world distance, from the generated header) are ignored; shadow rays stop
// the same distance short of their end. Too small at large scales (acne), too large at
// small ones (missed contacts). The error bound of the hit point is not used.

// A ray leaving p along w (any length) to infinity; n unused.
fn spawn_ray(p: PointError, n: vec3<f32>, w: vec3<f32>) -> Ray {
    return Ray(p.p, RAY_EPSILON / length(w), w, f32_infinity());
}

// A ray from p towards goal, t = 1 at the goal.
fn spawn_ray_to(p: PointError, n: vec3<f32>, goal: vec3<f32>) -> Ray {
    let d = goal - p.p;
    let k = RAY_EPSILON / length(d);
    return Ray(p.p, k, d, 1.0 - k);
}
