// The shade stage (Whitted 1980). For each ray of the chunk: on a miss, the background;
// on a hit, the ambient term, a shadow ray per light (unless the surface is a pure
// mirror or glass) carrying its unoccluded diffuse + Phong contribution, and up to two
// children: the mirror ray, or glass's reflected and refracted rays (a true ray tree:
// both are followed). Children go to fixed slots 2i and 2i + 1 with their count in
// child_count; the compact stage packs them, in parent order, into the next queue.

var<immediate> params: PassParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn shade(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    let ray = rays[params.offset + i];
    var weight = paths[params.offset + i].weight;
    let pixel = paths[params.offset + i].pixel;
    let hit = hits[i];
    child_count[i] = 0u;
    let d = normalize(ray.dir);
    if hit.object == NO_HIT {
        contrib[i] = vec4<f32>(weight * background(d), 0.0);
        emit_no_shadow_rays(i);
        return;
    }
    let m = materials[hit.material];
    let front = dot(hit.normal, d) < 0.0;
    // The normal on the side the ray came from.
    let n = select(-hit.normal, hit.normal, front);
    if !front && (m.flags & MAT_GLASS) != 0u {
        // The ray travelled inside this glass from its last interface: Beer-Lambert.
        weight *= exp(-m.absorption * hit.t * length(ray.dir));
    }
    var radiance = weight * m.ambient * AMBIENT;
    contrib[i] = vec4<f32>(radiance, 0.0);
    if (m.flags & MAT_LIT) != 0u {
        shade_lights(i, hit, m, n, d, weight);
    } else {
        emit_no_shadow_rays(i);
    }
    if params.depth >= params.max_depth {
        return;
    }
    let p = PointError(hit.point, hit.error);
    if (m.flags & MAT_GLASS) != 0u {
        spawn_glass(i, pixel, p, hit.normal, n, d, front, m.ior, weight);
    } else if (m.flags & MAT_MIRROR) != 0u {
        spawn_child(i, pixel, p, hit.normal, reflect(d, n), weight * m.mirror);
    }
}

// Queue a child ray leaving p (with its error bound) in direction dir, unless its weight
// is below the cut-off. ng: the geometric normal; spawn_ray (lib/spawn_*.wgsl, the scene's
// ray-origin strategy) moves the origin to the side dir leaves on.
fn spawn_child(i: u32, pixel: u32, p: PointError, ng: vec3<f32>, dir: vec3<f32>, weight: vec3<f32>) {
    if max(max(weight.x, weight.y), weight.z) < params.min_weight {
        return;
    }
    let k = child_count[i];
    child_rays[2u * i + k] = spawn_ray(p, ng, dir);
    child_paths[2u * i + k] = PathState(weight, pixel);
    child_count[i] = k + 1u;
}
