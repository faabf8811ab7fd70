// The accumulate stage: per pixel, in a fixed order (so renders are bit-reproducible),
// the background or emitted radiance plus every unoccluded light contribution.

var<immediate> params: PassParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn accumulate(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    var sum = direct[i].xyz;
    sum += light_sum(i);
    accum[i] += vec4<f32>(sum, 1.0);
}
