// Radiance of a ray that escapes, by its unit direction: linear in y between
// BACKGROUND_BOTTOM (straight down) and BACKGROUND_TOP (straight up); equal for a constant.
fn background(d: vec3<f32>) -> vec3<f32> {
    return mix(BACKGROUND_BOTTOM, BACKGROUND_TOP, 0.5 * (d.y + 1.0));
}
