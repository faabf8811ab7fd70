// The shade stage: at each camera-ray hit, Lambertian reflection of each point light
// (albedo / pi * I cos(theta) / r^2), emitted as a shadow ray per (pixel, light) slot
// with its unoccluded contribution; misses take the background radiance.
// The accumulate stage then adds the unoccluded contributions into the pixel.

var<immediate> params: PassParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn shade(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    let hit = hits[i];
    if hit.object == NO_HIT {
        direct[i] = vec4<f32>(BACKGROUND, 0.0);
        emit_no_shadow_rays(i);
        return;
    }
    direct[i] = vec4<f32>(0.0);
    shade_lights(i, hit, rays[i].dir);
}

// Shadow-ray origins leave the surface by this fraction of the hit point's magnitude
// (plus an absolute floor); issue-tracked error bounds will replace it.
const ORIGIN_OFFSET_REL: f32 = 1.0e-5;
const ORIGIN_OFFSET_ABS: f32 = 1.0e-6;
// Shadow rays stop this fraction short of the light.
const SHADOW_TMAX: f32 = 0.99999;

fn offset_origin(p: vec3<f32>, n: vec3<f32>) -> vec3<f32> {
    let a = abs(p);
    return p + n * (max(max(a.x, a.y), a.z) * ORIGIN_OFFSET_REL + ORIGIN_OFFSET_ABS);
}
