// The spawn stage of batch queries (host/query.rs, Tracer::spawn): for each hit, the ray
// the shade stage would spawn from it, by the same lib/spawn_*.wgsl functions (the scene's
// ray-origin strategy). spawn_to[i] is homogeneous: w = 0, a direction (the ray runs to
// infinity); w = 1, a point to stop short of (a shadow ray towards a light). A miss
// spawns an empty ray (tmin 1 > tmax 0).

var<immediate> params: PassParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn spawn(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    let hit = hit_from_words(hits[i]);
    let to = spawn_to[i];
    if hit.object == NO_HIT {
        spawned[i] = ray_words(Ray(vec3<f32>(0.0), 1.0, vec3<f32>(0.0, 0.0, 1.0), 0.0));
        return;
    }
    let p = PointError(hit.point, hit.error);
    if to.w == 0.0 {
        spawned[i] = ray_words(spawn_ray(p, hit.normal, to.xyz));
    } else {
        spawned[i] = ray_words(spawn_ray_to(p, hit.normal, to.xyz));
    }
}
