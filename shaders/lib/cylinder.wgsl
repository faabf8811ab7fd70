// The lecture's capped cylinder: the body x^2 + z^2 = 1 for -1 <= y <= 1 (the quadratic
// (ox + t dx)^2 + (oz + t dz)^2 = 1, its discriminant as a (1 - |l|^2) with l the
// closest approach to the axis, as for spheres), closed by the caps
// x^2 + z^2 <= 1 at y = 1 and y = -1 (t = (+-1 - oy) / dy). Parts: 0 body, 1 top cap,
// 2 bottom cap. (u, v): azimuth in [0, 1], and (y + 1) / 2 on the body or the distance
// from the axis on a cap.

fn cylinder_intersect(o: vec3<real>, d: vec3<real>, tmin: real, tmax: real, param: real) -> ShapeHit {
    var best = shape_miss();
    let a = d.x * d.x + d.z * d.z;
    if a > 0.0 {
        let b = o.x * d.x + o.z * d.z; // half the linear coefficient
        // In `wide` (exact for f32 coordinates in f64): near the body, x^2 + z^2 - 1
        // cancels, and its f32 rounding (eps of the squares) was a large part of a ray's
        // distance from the body when the ray runs along it.
        let c = real(wide(o.x) * wide(o.x) + wide(o.z) * wide(o.z) - 1.0);
        let l = o.xz - (b / a) * d.xz;
        let disc = a * (1.0 - dot(l, l));
        if disc >= 0.0 {
            let t = shape_quadratic_roots(a, b, c, disc);
            if shape_in_slab(o.y, d.y, t.x) {
                best = shape_nearer(best, t.x, 0u, tmin, tmax);
            }
            if shape_in_slab(o.y, d.y, t.y) {
                best = shape_nearer(best, t.y, 0u, tmin, tmax);
            }
        }
    }
    for (var cap = 1u; cap <= 2u; cap += 1u) {
        let y = select(real(-1.0), real(1.0), cap == 1u);
        let t = (y - o.y) / d.y;
        if shape_in_unit_disk(o, d, t) {
            best = shape_nearer(best, t, cap, tmin, tmax);
        }
    }
    return best;
}

// The body's point is re-projected radially onto x^2 + z^2 = 1, within gamma(3) of its x
// and z (pbrt-v4 6.8.5; y needs no change); a cap's point is put on its plane exactly.
fn cylinder_surface(p: vec3<f32>, part: u32, param: f32) -> ShapeSurface {
    let u = shape_azimuth(p.x, p.z);
    if part == 0u {
        let radial = length(p.xz);
        let q = vec3<f32>(p.x / radial, p.y, p.z / radial);
        let uv = vec2<f32>(u, clamp(p.y * 0.5 + 0.5, 0.0, 1.0));
        return ShapeSurface(vec3<f32>(q.x, 0.0, q.z), uv, q, gamma(3.0) * abs(vec3<f32>(q.x, 0.0, q.z)));
    }
    let n = vec3<f32>(0.0, select(-1.0, 1.0, part == 1u), 0.0);
    return ShapeSurface(n, vec2<f32>(u, min(length(p.xz), 1.0)), vec3<f32>(p.x, n.y, p.z), vec3<f32>(0.0));
}
