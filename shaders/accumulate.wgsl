// The accumulate stage. The queue is sorted by pixel (camera rays are in pixel order and
// the compact stage keeps children in parent order), so each pixel's rays form a run;
// the first ray of each run sums the run in order and adds it to the pixel: no two
// threads write one pixel, and the sums come out the same bit for bit on every run.
// Each level of the ray tree has its own part of the accumulator (`camera.accum_stride`
// pixels apart): a run split over two chunks continues the level's running sum where the
// first chunk left it, and the levels are summed on the host in level order, so a pixel's
// value does not depend on where chunks and tiles fall (a region renders the same bits as
// the whole image).

var<immediate> params: PassParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn accumulate(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    let pixel = paths[params.offset + i].weight_pixel.w;
    if i > 0u && paths[params.offset + i - 1u].weight_pixel.w == pixel {
        return;
    }
    let slot = params.depth * camera[0].accum_stride + pixel - params.tile_first;
    // Ray i is the run's first: its pixel is known, so the loop tests from i + 1 on.
    var sum = accum[slot].xyz + (contrib[i].xyz + light_sum(i));
    for (var j = i + 1u; j < params.count && paths[params.offset + j].weight_pixel.w == pixel; j += 1u) {
        sum += contrib[j].xyz + light_sum(j);
    }
    accum[slot] = vec4<f32>(sum, 0.0);
}
