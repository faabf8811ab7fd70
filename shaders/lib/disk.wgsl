// The unit disk: the plane y = 0, x^2 + z^2 <= 1, normal +y (both sides report +y).
// t = -o.y / d.y; a ray parallel to the plane gives +-inf or NaN, which shape_nearer
// rejects. One part (0); (u, v) = (azimuth in [0, 1], distance from the centre).

fn disk_intersect(o: vec3<real>, d: vec3<real>, tmin: real, tmax: real, param: real) -> ShapeHit {
    let t = -o.y / d.y;
    if shape_in_unit_disk(o, d, t) {
        return shape_nearer(shape_miss(), t, 0u, tmin, tmax);
    }
    return shape_miss();
}

// The point is put on the plane exactly (y = 0): no error in object space.
fn disk_surface(p: vec3<f32>, part: u32, param: f32) -> ShapeSurface {
    let uv = vec2<f32>(shape_azimuth(p.x, p.z), min(length(p.xz), 1.0));
    return ShapeSurface(vec3<f32>(0.0, 1.0, 0.0), uv, vec3<f32>(p.x, 0.0, p.z), vec3<f32>(0.0));
}
