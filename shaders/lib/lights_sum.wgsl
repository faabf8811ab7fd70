fn light_sum(pixel: u32) -> vec3<f32> {
    var sum = vec3<f32>(0.0);
    for (var l = 0u; l < LIGHT_COUNT; l += 1u) {
        let slot = pixel * LIGHT_COUNT + l;
        if occluded[slot] == 0u {
            sum += shadow_contrib[slot].xyz;
        }
    }
    return sum;
}
