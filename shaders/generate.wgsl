// The generate stage: one camera ray per pixel of the tile starting at pixel
// `params.tile_first` of the rendered region (row-major in the region); the queue's path
// states start at weight 1, for sample pass `params.sample`, and carry the pixel's index in
// the region. The jitter hashes the pixel's index in the whole image, so a region renders
// the same pixels as the whole image, bit for bit.

var<immediate> params: PassParams;

@compute @workgroup_size(WORKGROUP_SIZE)
fn generate(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    let cam = camera[0];
    let local_pixel = params.tile_first + i;
    let x = cam.region_x + local_pixel % cam.region_width;
    let y = cam.region_y + local_pixel / cam.region_width;
    let pixel = y * cam.width + x;
    var offset = vec2<f32>(0.5, 0.5);
    if cam.jitter != 0u {
        offset = vec2<f32>(rng_uniform(params.seed, pixel, params.sample, 0u), rng_uniform(params.seed, pixel, params.sample, 1u));
    }
    let sx = 2.0 * (f32(x) + offset.x) / f32(cam.width) - 1.0;
    let sy = 2.0 * (f32(y) + offset.y) / f32(cam.height) - 1.0;
    let dir = normalize(cam.forward + sx * cam.right - sy * cam.up);
    rays[i] = ray_words(Ray(cam.eye, 0.0, dir, MAX_F32));
    paths[i] = path_words(PathState(vec3<f32>(1.0), local_pixel));
}

const MAX_F32: f32 = 3.40282347e38;
