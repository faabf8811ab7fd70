// An equirectangular environment image for escaping rays: longitude around +y (the image's
// centre column looks along -z), latitude from the top row (+y) to the bottom row (-y).
fn background(d: vec3<f32>) -> vec3<f32> {
    let u = atan2(d.x, -d.z) * (0.5 / PI) + 0.5;
    let v = 1.0 - acos(clamp(d.y, -1.0, 1.0)) / PI;
    return sample_texture(ENVIRONMENT, vec2<f32>(u, v), false) * ENVIRONMENT_SCALE;
}
