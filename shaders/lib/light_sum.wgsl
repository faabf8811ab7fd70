// The unoccluded light contributions of ray i.
fn light_sum(i: u32) -> vec3<f32> {
    var sum = vec3<f32>(0.0);
    for (var l = 0u; l < LIGHT_COUNT; l += 1u) {
        let slot = i * LIGHT_COUNT + l;
        if occluded[slot] == 0u {
            sum += shadow_contrib[slot].xyz;
        }
    }
    return sum;
}
