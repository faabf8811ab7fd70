// The albedo at a hit: the material's, or its checkerboard of albedo and checker_color,
// squares of side 1 / checker_scale in world space or in (u, v). A small bias keeps
// surfaces lying exactly on a square boundary (a floor at y = 0) on one side of it.
fn surface_albedo(m: Material, hit: Hit) -> vec3<f32> {
    var c = vec3<f32>(0.0);
    if (m.flags & MAT_CHECKER_WORLD) != 0u {
        c = floor(hit.point * m.checker_scale + 1.0e-3);
    } else if (m.flags & MAT_CHECKER_UV) != 0u {
                c = vec3<f32>(floor(surface_uv(hit) * m.checker_scale), 0.0);
    } else {
        return m.albedo;
    }
    let odd = (i32(c.x) + i32(c.y) + i32(c.z)) & 1;
    return select(m.albedo, m.checker_color, odd != 0);
}
