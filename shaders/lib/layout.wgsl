// Structs shared with the host; their Rust twins are in host/layout.rs and a unit test
// compares every member offset. vec3<f32> is 16-byte aligned: each is followed by a word.

struct Ray {
    origin: vec3<f32>,
    tmin: f32,
    dir: vec3<f32>, // not necessarily unit length
    tmax: f32,
}

// object == NO_HIT marks a miss.
struct Hit {
    t: f32,
    prim: u32,
    object: u32,
    material: u32,
    point: vec3<f32>,
    u: f32,
    normal: vec3<f32>, // unit geometric normal, outward
    v: f32,
}

// Child words: inner child = node index; leaf = LEAF_BIT | (count - 1) << LEAF_COUNT_SHIFT | first.
struct BvhNode {
    left_min: vec3<f32>,
    left: u32,
    left_max: vec3<f32>,
    right: u32,
    right_min: vec3<f32>,
    pad0: u32,
    right_max: vec3<f32>,
    pad1: u32,
}

struct Triangle {
    v0: vec3<f32>,
    prim: u32,
    v1: vec3<f32>,
    object: u32,
    v2: vec3<f32>,
    material: u32,
}

struct Sphere {
    center: vec3<f32>,
    radius: f32,
    object: u32,
    material: u32,
    pad0: u32,
    pad1: u32,
}

// Points p with dot(normal, p) == offset.
struct Plane {
    normal: vec3<f32>,
    offset: f32,
    object: u32,
    material: u32,
    pad0: u32,
    pad1: u32,
}

struct Material {
    albedo: vec3<f32>,
    pad0: u32,
}

struct PointLight {
    position: vec3<f32>,
    pad0: u32,
    intensity: vec3<f32>, // W/sr
    pad1: u32,
}

struct CameraParams {
    eye: vec3<f32>,
    width: u32,
    forward: vec3<f32>,
    height: u32,
    right: vec3<f32>, // half image-plane width at distance 1
    jitter: u32,
    up: vec3<f32>, // half image-plane height at distance 1
    pad0: u32,
}

struct PassParams {
    count: u32,
    sample: u32,
    seed: u32,
    first: u32, // first pixel of the tile
}

const NO_HIT: u32 = 0xffffffffu;
const LEAF_BIT: u32 = 0x80000000u;
const LEAF_COUNT_SHIFT: u32 = 27u;
const LEAF_FIRST_MASK: u32 = 0x07ffffffu;
