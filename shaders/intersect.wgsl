// The intersect stage: closest hit of each ray (camera rays, query rays) or whether
// anything blocks it (shadow rays). trace_closest and trace_any are composed by the
// host from the kinds the scene has (host/shaders.rs). Rays are read from
// params.offset on; results are written from 0.

var<immediate> params: PassParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn closest(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    hits[i] = trace_closest(rays[params.offset + i]);
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn occlusion(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    occluded[i] = select(0u, 1u, trace_any(rays[params.offset + i]));
}
