// The light contributions of ray i, each weighted by its shadow ray's transmittance
// (glass_shadows = "transmit").
fn light_sum(i: u32) -> vec3<f32> {
    var sum = vec3<f32>(0.0);
    for (var l = 0u; l < LIGHT_COUNT; l += 1u) {
        let slot = i * LIGHT_COUNT + l;
        sum += shadow_contrib[slot].xyz * transmittance[slot].xyz;
    }
    return sum;
}
