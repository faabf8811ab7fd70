// The unit sphere |p| = 1 in object space (a transformed [[sphere]]): the quadratic
// |o + t d|^2 = 1 with the discriminant as a (1 - |l|^2), l the closest approach to the
// centre, which keeps its precision far from the sphere (Haines et al., Ray Tracing
// Gems ch. 7). One part (0); (u, v) = longitude and colatitude in [0, 1] as lib/sphere.wgsl.

fn unit_sphere_intersect(o: vec3<real>, d: vec3<real>, tmin: real, tmax: real, param: real) -> ShapeHit {
    let a = dot(d, d);
    let b = dot(o, d); // half the linear coefficient
    let c = dot(o, o) - 1.0;
    let l = o - (b / a) * d;
    let disc = a * (1.0 - dot(l, l));
    if !(disc >= 0.0) {
        return shape_miss();
    }
    let t = shape_quadratic_roots(a, b, c, disc);
    return shape_nearer(shape_nearer(shape_miss(), t.x, 0u, tmin, tmax), t.y, 0u, tmin, tmax);
}

// Re-projected onto the sphere, p / |p| is within gamma(5) of itself of it (pbrt-v4 6.8.5).
fn unit_sphere_surface(p: vec3<f32>, part: u32, param: f32) -> ShapeSurface {
    let n = p * (1.0 / length(p));
    let uv = vec2<f32>(shape_azimuth(n.x, n.z), acos(clamp(n.y, -1.0, 1.0)) / PI);
    return ShapeSurface(n, uv, n, gamma(5.0) * abs(n));
}
