// Direct light: one shadow ray per (ray, light) slot, slot = ray * LIGHT_COUNT + light,
// carrying the contribution the light makes if nothing blocks it.

// Irradiance E at p facing the light (before the cosine) and the direction towards it
// (for point and spot lights unnormalised: p + dir is the light).
struct LightSample {
    irradiance: vec3<f32>,
    dir: vec3<f32>,
}

fn sample_light(light: Light, p: vec3<f32>) -> LightSample {
    if light.kind == LIGHT_DIRECTIONAL {
        return LightSample(light.intensity, -light.direction);
    }
    let to_light = light.position - p;
    var e = light.intensity / dot(to_light, to_light);
    if light.kind == LIGHT_SPOT {
        let cos_axis = dot(-normalize(to_light), light.direction);
        e *= smoothstep(light.cos_outer, light.cos_inner, cos_axis);
    }
    return LightSample(e, to_light);
}

// n: the unit normal on the viewer's side; d: the unit incoming direction. Shadow rays
// leave by the scene's ray-origin strategy (lib/spawn_*.wgsl): towards a point or spot
// light, stopping short of it; towards a directional light, to infinity.
// Unlit surfaces and misses (lit false) get empty slots.
fn shade_lights(i: u32, hit: Hit, m: Material, n: vec3<f32>, d: vec3<f32>, weight: vec3<f32>, lit: bool) {
    let albedo = textured(m, hit, surface_albedo(m, hit));
    let p = PointError(hit.point, hit.error);
    for (var l = 0u; l < LIGHT_COUNT; l += 1u) {
        let light = lights[l];
        let s = sample_light(light, hit.point);
        let wi = normalize(s.dir);
        let cos_theta = dot(n, wi);
        // One store of each slot on every path: on lavapipe each store site is a scatter
        // of its own, and fewer of them compile faster.
        var ray = Ray(vec3<f32>(0.0), 1.0, vec3<f32>(0.0, 0.0, 1.0), 0.0); // empty interval
        var c = vec4<f32>(0.0);
        if lit && cos_theta > 0.0 && any(s.irradiance != vec3<f32>(0.0)) {
            if light.kind == LIGHT_DIRECTIONAL {
                ray = spawn_ray(p, hit.normal, s.dir);
            } else {
                ray = spawn_ray_to(p, hit.normal, light.position);
            }
            let brdf = albedo * (1.0 / PI) * cos_theta + phong_specular(m, n, d, wi);
            c = vec4<f32>(weight * brdf * s.irradiance, 0.0);
        }
        let slot = i * LIGHT_COUNT + l;
        shadow_rays[slot] = ray_words(ray);
        shadow_contrib[slot] = c;
    }
}
