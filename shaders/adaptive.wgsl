// The adaptive-sampling stage, composed only for adaptive renders. After generate.wgsl's
// camera rays, renamed generate_active by the composer, which takes its pixels from the
// active list: the error estimate and the compaction of the pixels that stay active, as
// compact.wgsl's prefix sum over runs of WORKGROUP_SIZE pixels (lib/scan.wgsl). estimate
// flags each pixel of the tile, active_sums counts each run's flags and scans the run
// totals (one workgroup) and writes the total to active_count[0], active_scatter (a
// thread per run) writes the active list in pixel order and the new sample count of each
// pixel on it. The list is in pixel order whatever the
// workgroup size, and every sample's value depends only on (seed, pixel, sample).
//
// params (PassParams) of the three: count = pixels of the tile, sample = the samples
// every still-active pixel holds (n), depth = the samples it holds after the round (n'),
// min_weight = the target error, tile_first = the tile's first pixel.

const ACTIVE_BIT: u32 = 0x80000000u;

fn srgb(x: f32) -> f32 {
    if x <= 0.0031308 {
        return 12.92 * x;
    }
    return 1.055 * pow(x, 1.0 / 2.4) - 0.055;
}

// Tile pixel i's sum: the accumulator holds one sum per ray-tree level (accum_stride
// pixels apart), added in level order as the host adds them.
fn pixel_sum(i: u32) -> vec3<f32> {
    let stride = camera[0].accum_stride;
    var s = accum[i].xyz;
    for (var at = stride + i; at < arrayLength(&accum); at += stride) {
        s += accum[at].xyz;
    }
    return s;
}

// Tile pixel i's mean as a PNG shows it (and FLIP sees it): clamped, sRGB-encoded.
fn tone_mapped(i: u32) -> vec3<f32> {
    let c = clamp(pixel_sum(i) / f32(spp_count[i]), vec3<f32>(0.0), vec3<f32>(1.0));
    return vec3<f32>(srgb(c.x), srgb(c.y), srgb(c.z));
}

// The estimated error of tile pixel i: the largest difference, in any channel, between
// its tone-mapped mean and that of one of its 8 neighbours (those in the image and in the
// tile), over the square root of its sample count.
fn estimated_error(i: u32) -> f32 {
    let cam = camera[0];
    let pixel = params.tile_first + i;
    let x = pixel % cam.width;
    let y = pixel / cam.width;
    let own = tone_mapped(i);
    var contrast = 0.0;
    for (var dy = 0u; dy < 3u; dy += 1u) {
        for (var dx = 0u; dx < 3u; dx += 1u) {
            if (dx == 1u && dy == 1u) || x + dx < 1u || y + dy < 1u || x + dx > cam.width || y + dy > cam.height {
                continue;
            }
            let q = (y + dy - 1u) * cam.width + (x + dx - 1u);
            if q < params.tile_first || q - params.tile_first >= params.count {
                continue;
            }
            let d = abs(tone_mapped(q - params.tile_first) - own);
            contrast = max(contrast, max(d.x, max(d.y, d.z)));
        }
    }
    return contrast / sqrt(f32(spp_count[i]));
}

@compute @workgroup_size(WORKGROUP_SIZE)
fn estimate(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let i = thread_index(group, local);
    if i >= params.count {
        return;
    }
    var flag = 0u;
    if spp_count[i] == params.sample && estimated_error(i) > params.min_weight {
        flag = ACTIVE_BIT;
    }
    active_offset[i] = flag;
}

// One workgroup: each thread counts the flagged pixels of its runs of WORKGROUP_SIZE
// pixels into block_sums (the runs scan_block_sums gives the same thread), then the run
// totals become exclusive offsets (lib/scan.wgsl). No barrier per pixel: on lavapipe a
// workgroup barrier switches every invocation's coroutine (compact.wgsl).
@compute @workgroup_size(WORKGROUP_SIZE)
fn active_sums(@builtin(local_invocation_index) local: u32) {
    let blocks = (params.count + WORKGROUP_SIZE - 1u) / WORKGROUP_SIZE;
    let per = (blocks + WORKGROUP_SIZE - 1u) / WORKGROUP_SIZE;
    let start = min(local * per, blocks);
    let end = min(start + per, blocks);
    for (var b = start; b < end; b += 1u) {
        var n = 0u;
        for (var i = b * WORKGROUP_SIZE; i < run_end(b * WORKGROUP_SIZE); i += 1u) {
            n += active_offset[i] >> 31u;
        }
        block_sums[b] = n;
    }
    let total = scan_block_sums(local);
    if local == WORKGROUP_SIZE - 1u {
        active_count[0] = total;
    }
}

// A thread per run of WORKGROUP_SIZE pixels: its active pixels, in pixel order, from the
// run's offset on.
@compute @workgroup_size(WORKGROUP_SIZE)
fn active_scatter(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) local: u32) {
    let r = thread_index(group, local);
    let first = r * WORKGROUP_SIZE;
    if first >= params.count {
        return;
    }
    var next = block_sums[r];
    for (var i = first; i < run_end(first); i += 1u) {
        if (active_offset[i] & ACTIVE_BIT) != 0u {
            active_pixels[next] = params.tile_first + i;
            spp_count[i] = params.depth;
            next += 1u;
        }
    }
}
