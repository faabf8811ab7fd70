// Point lights: one shadow ray per (pixel, light) slot, slot = pixel * LIGHT_COUNT + light.

fn emit_no_shadow_rays(pixel: u32) {
    for (var l = 0u; l < LIGHT_COUNT; l += 1u) {
        let slot = pixel * LIGHT_COUNT + l;
        shadow_rays[slot] = Ray(vec3<f32>(0.0), 1.0, vec3<f32>(0.0, 0.0, 1.0), 0.0);
        shadow_contrib[slot] = vec4<f32>(0.0);
    }
}

fn shade_lights(pixel: u32, hit: Hit, incoming: vec3<f32>) {
    let albedo = materials[hit.material].albedo;
    // Face the normal towards the viewer: both sides of a surface are lit.
    let n = select(hit.normal, -hit.normal, dot(hit.normal, incoming) > 0.0);
    let origin = offset_origin(hit.point, n);
    for (var l = 0u; l < LIGHT_COUNT; l += 1u) {
        let slot = pixel * LIGHT_COUNT + l;
        let light = lights[l];
        let to_light = light.position - hit.point;
        let dist2 = dot(to_light, to_light);
        let cos_theta = dot(n, to_light) * inverseSqrt(dist2);
        if cos_theta <= 0.0 {
            shadow_rays[slot] = Ray(origin, 1.0, to_light, 0.0); // inactive: tmin > tmax
            shadow_contrib[slot] = vec4<f32>(0.0);
            continue;
        }
        // Unnormalised direction: t = 1 is the light.
        shadow_rays[slot] = Ray(origin, 0.0, light.position - origin, SHADOW_TMAX);
        shadow_contrib[slot] = vec4<f32>(albedo * (1.0 / PI) * light.intensity * (cos_theta / dist2), 0.0);
    }
}
