// The accumulate stage. The queue is sorted by pixel (camera rays are in pixel order and
// the compact stage keeps children in parent order), so each pixel's rays form a run;
// the first ray of each run sums the run in order and adds it to the pixel: no two
// threads write one pixel, and the sums come out the same bit for bit on every run.

var<immediate> params: PassParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn accumulate(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    let pixel = paths[params.offset + i].pixel;
    if i > 0u && paths[params.offset + i - 1u].pixel == pixel {
        return;
    }
    var sum = vec3<f32>(0.0);
    for (var j = i; j < params.count && paths[params.offset + j].pixel == pixel; j += 1u) {
        sum += contrib[j].xyz + light_sum(j);
    }
    accum[pixel - params.tile_first] += vec4<f32>(sum, 0.0);
}
