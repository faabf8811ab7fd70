// The intersect stage: closest hit of each ray (camera rays, query rays) or whether
// anything blocks it (shadow rays). trace(ray, any_hit) is composed by the host from the
// kinds the scene has (host/shaders.rs). Rays are read from
// params.offset on; results are written from 0. A batch query may give the order to take
// them in (query_slot: QUERY_ORDERED, host/reorder.rs).

var<immediate> params: PassParams;

// One kernel for both queries (params.query): one copy of the traversal, which is most of
// the compile on drivers that compile at the first dispatch (lavapipe).
@compute @workgroup_size(WORKGROUP_SIZE)
fn intersect(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    let any_hit = (params.query & QUERY_ANY) != 0u;
    let slot = query_slot(i);
    let hit = trace(ray_from_words(rays[params.offset + slot]), any_hit);
    if any_hit {
        occluded[slot] = select(0u, 1u, hit.object != NO_HIT);
    } else {
        hits[slot] = hit_words(hit);
    }
}
