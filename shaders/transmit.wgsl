// Shadow rays through glass (the scene option glass_shadows = "transmit", a non-physical
// alternative to Whitted's opaque glass shadows): the ray goes on in a straight line
// through each glass surface it meets, weighted by 1 - F there and by Beer-Lambert
// absorption inside; any other surface blocks it. Composed into the intersect stage.

// Surfaces a shadow ray may cross before it counts as blocked.
const MAX_GLASS_CROSSINGS: u32 = 16u;

@compute @workgroup_size(WORKGROUP_SIZE)
fn transmit(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    var ray = ray_from_words(rays[params.offset + i]);
    var weight = vec3<f32>(1.0);
    // A shadow ray that ends (towards a point or spot light) ends at origin + dir; one to
    // a directional light runs to infinity. Past each glass surface a new ray leaves the
    // hit point by the scene's ray-origin strategy (lib/spawn_*.wgsl), towards the same end.
    let ends = ray.tmax < f32_infinity();
    let goal = ray.origin + ray.dir;
    for (var k = 0u; k < MAX_GLASS_CROSSINGS; k += 1u) {
        if ray.tmin >= ray.tmax {
            break;
        }
        let hit = trace_closest(ray);
        if hit.object == NO_HIT {
            transmittance[i] = vec4<f32>(weight, 0.0);
            return;
        }
        let m = materials[hit.material];
        if (m.flags & MAT_GLASS) == 0u {
            break;
        }
        let d = normalize(ray.dir);
        let front = dot(hit.normal, d) < 0.0;
        let n = select(-hit.normal, hit.normal, front);
        let f = fresnel_dielectric(min(-dot(n, d), 1.0), select(1.0 / m.ior, m.ior, front));
        weight *= 1.0 - f;
        if !front {
            // Inside the glass since the ray's origin, the last surface crossed.
            weight *= exp(-m.absorption * hit.t * length(ray.dir));
        }
        let p = PointError(hit.point, hit.error);
        if ends {
            ray = spawn_ray_to(p, hit.normal, goal);
        } else {
            ray = spawn_ray(p, hit.normal, ray.dir);
        }
    }
    transmittance[i] = vec4<f32>(0.0);
}
