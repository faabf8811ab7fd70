// Counter-based random numbers: a value is a pure function of (seed, pixel, sample, dim),
// so renders are reproducible bit for bit. PCG hash (Jarzynski and Olano 2020).
fn pcg_hash(v: u32) -> u32 {
    let state = v * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

// A uniform float in [0, 1) from 24 random bits.
fn rng_uniform(seed: u32, pixel: u32, sample: u32, dim: u32) -> f32 {
    let h = pcg_hash(pcg_hash(pcg_hash(pcg_hash(seed) ^ pixel) ^ sample) ^ dim);
    return f32(h >> 8u) * (1.0 / 16777216.0);
}
