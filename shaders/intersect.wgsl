// The intersect stage: closest hit of each ray (camera rays, query rays) or whether
// anything blocks it (shadow rays). trace(ray, any_hit) is composed by the host from the
// kinds the scene has (host/shaders.rs). Rays are read from
// params.offset on; results are written from 0.

var<immediate> params: PassParams;

// One kernel for both queries (params.query): one copy of the traversal, which is most of
// the compile on drivers that compile at the first dispatch (lavapipe).
@compute @workgroup_size(WORKGROUP_SIZE)
fn intersect(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    let any_hit = params.query == QUERY_ANY;
    let hit = trace(rays[params.offset + i], any_hit);
    if any_hit {
        occluded[i] = select(0u, 1u, hit.object != NO_HIT);
    } else {
        hits[i] = hit;
    }
}
