// Structs shared with the host; their Rust twins are in host/layout.rs and a unit test
// compares every member offset. vec3<f32> is 16-byte aligned: each is followed by a word.

struct Ray {
    origin: vec3<f32>,
    tmin: f32,
    dir: vec3<f32>, // not necessarily unit length
    tmax: f32,
}

// A Ray as the ray queues hold it: two vec4<f32>s over the same 32 bytes, named after the
// Ray field each starts with (origin: origin, tmin; dir: dir, tmax). llvmpipe loads and
// stores a storage buffer lane by lane, per load or store instruction, so two cost less
// than Ray's four (as HitWords below).
struct RayWords {
    origin: vec4<f32>,
    dir: vec4<f32>,
}

fn ray_words(r: Ray) -> RayWords {
    return RayWords(vec4<f32>(r.origin, r.tmin), vec4<f32>(r.dir, r.tmax));
}

fn ray_from_words(w: RayWords) -> Ray {
    return Ray(w.origin.xyz, w.origin.w, w.dir.xyz, w.dir.w);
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
    error: vec3<f32>, // per-component bound on the point's floating-point error (pbrt 6.8)
    pad0: u32,
}

// A Hit as the hits buffer holds it: four vec4<u32>s over the same 64 bytes, each named
// after the Hit field it starts with (t: t, prim, object, material; point: point, u;
// normal: normal, v; error: error, pad0). llvmpipe stores and loads a storage buffer lane
// by lane, per store or load instruction, so four of them cost less than Hit's ten
// (docs/benchmarks.md, "Where the intersect kernel's time goes").
struct HitWords {
    t: vec4<u32>,
    point: vec4<u32>,
    normal: vec4<u32>,
    error: vec4<u32>,
}

fn hit_words(h: Hit) -> HitWords {
    return HitWords(
        vec4<u32>(bitcast<u32>(h.t), h.prim, h.object, h.material),
        vec4<u32>(bitcast<vec3<u32>>(h.point), bitcast<u32>(h.u)),
        vec4<u32>(bitcast<vec3<u32>>(h.normal), bitcast<u32>(h.v)),
        vec4<u32>(bitcast<vec3<u32>>(h.error), h.pad0),
    );
}

fn hit_from_words(w: HitWords) -> Hit {
    return Hit(
        bitcast<f32>(w.t.x), w.t.y, w.t.z, w.t.w,
        bitcast<vec3<f32>>(w.point.xyz), bitcast<f32>(w.point.w),
        bitcast<vec3<f32>>(w.normal.xyz), bitcast<f32>(w.normal.w),
        bitcast<vec3<f32>>(w.error.xyz), w.error.w,
    );
}

// Child words: inner child = node index; leaf = LEAF_BIT | (count - 1) << LEAF_COUNT_SHIFT | first.
// Four vec4<u32>s over host layout::BvhNode's bytes: xyz the boxes' f32 bits, w of
// left_min the left child word, w of left_max the right one (bvh_box, bvh_left,
// bvh_right). Child words stay integers: node indices below 2^23 are denormals as f32.
// llvmpipe (lavapipe) loads a storage buffer lane by lane, with a bounds test per
// component and a lane test per load instruction, so one vec4 load costs less than a
// vec3 and a u32 (docs/benchmarks.md, "Where the intersect kernel's time goes").
struct BvhNode {
    left_min: vec4<u32>,
    left_max: vec4<u32>,
    right_min: vec4<u32>,
    right_max: vec4<u32>,
}

fn bvh_box(lanes: vec4<u32>) -> vec3<f32> {
    return bitcast<vec3<f32>>(lanes.xyz);
}

fn bvh_left(n: BvhNode) -> u32 {
    return n.left_min.w;
}

fn bvh_right(n: BvhNode) -> u32 {
    return n.left_max.w;
}

// A compressed 8-wide BVH node (host layout::CwNode, lib/cwbvh.wgsl): child c's box is
// p + q * 2^(e - 127) per axis, q its bytes in lo_* / hi_* (byte c % 4 of word c / 4).
// Five vec4<u32>s over the host's 80 bytes, each named after the host field it starts
// with, for five loads instead of eleven (the reason is BvhNode's): p is xyz p's f32 bits,
// w e_imask; child_base is child_base, prim_base, child_meta[0], child_meta[1]; lo_x is
// lo_x[0], lo_x[1], hi_x[0], hi_x[1], and so for y and z. Read through the cw_* functions.
struct CwNode {
    p: vec4<u32>,
    child_base: vec4<u32>,
    lo_x: vec4<u32>,
    lo_y: vec4<u32>,
    lo_z: vec4<u32>,
}

fn cw_p(n: CwNode) -> vec3<f32> {
    return bitcast<vec3<f32>>(n.p.xyz);
}

fn cw_e_imask(n: CwNode) -> u32 {
    return n.p.w;
}

fn cw_child_base(n: CwNode) -> u32 {
    return n.child_base.x;
}

fn cw_prim_base(n: CwNode) -> u32 {
    return n.child_base.y;
}

// child_meta word h (children 4h..4h+4); hi_*[h] is likewise lo_*[2u + h].
fn cw_child_meta(n: CwNode, h: u32) -> u32 {
    return n.child_base[2u + h];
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

// Points p with dot(normal, p - point) == 0; the normal is not unit length.
struct Plane {
    point: vec3<f32>,
    object: u32,
    normal: vec3<f32>,
    material: u32,
}

// An analytic shape (host/layout.rs): rows of the world-to-object map M^-1 (xyz linear,
// w translation), the kind (SHAPE_*), ids, param (torus: minor / major radius), and the
// rows of the object-to-world map M (hit points and their error bounds go back by it).
struct Shape {
    to_object0: vec4<f32>,
    to_object1: vec4<f32>,
    to_object2: vec4<f32>,
    kind: u32,
    object: u32,
    material: u32,
    param: f32,
    to_world0: vec4<f32>,
    to_world1: vec4<f32>,
    to_world2: vec4<f32>,
}

// An instance of a shared mesh (host/layout.rs): rows of the world-to-object map M^-1,
// the rebased child word of its mesh's BLAS root, ids, the sign of det M, and the rows
// of the object-to-world map M.
struct Instance {
    to_object0: vec4<f32>,
    to_object1: vec4<f32>,
    to_object2: vec4<f32>,
    root: u32,
    object: u32,
    material: u32,
    det_sign: f32,
    to_world0: vec4<f32>,
    to_world1: vec4<f32>,
    to_world2: vec4<f32>,
}

const SHAPE_SPHERE: u32 = 0u;
const SHAPE_DISK: u32 = 1u;
const SHAPE_BOX: u32 = 2u;
const SHAPE_CYLINDER: u32 = 3u;
const SHAPE_CONE: u32 = 4u;
const SHAPE_TORUS: u32 = 5u;
const SHAPE_BLOB: u32 = 6u;
const SHAPE_CSG: u32 = 7u;
const SHAPE_IMPLICIT: u32 = 8u;
const CSG_UNION: u32 = 16u;
const CSG_INTERSECTION: u32 = 17u;
const CSG_DIFFERENCE: u32 = 18u;

// flags: MAT_* bits below.
struct Material {
    albedo: vec3<f32>,
    flags: u32,
    specular: vec3<f32>,
    exponent: f32,
    ambient: vec3<f32>,
    ior: f32,
    mirror: vec3<f32>,
    checker_scale: f32,
        absorption: vec3<f32>,
    texture: u32, // NO_TEXTURE: none
    checker_color: vec3<f32>,
    pad1: u32,
}

const MAT_LIT: u32 = 1u;
const MAT_GLASS: u32 = 2u;
const MAT_MIRROR: u32 = 4u;
const MAT_CHECKER_WORLD: u32 = 8u;
const MAT_CHECKER_UV: u32 = 16u;

// kind: LIGHT_* below. direction: where the light travels.
struct Light {
    position: vec3<f32>,
    kind: u32,
    intensity: vec3<f32>,
    cos_inner: f32,
    direction: vec3<f32>,
    cos_outer: f32,
}

const NO_TEXTURE: u32 = 0xffffffffu;
// Set in an object_uv_base entry whose barycentrics (b1, b2) arrive swapped (a mirroring instance).
const UV_SWAP_BIT: u32 = 0x80000000u;

// Texels from offset on: rows top to bottom, linear RGBA.
struct TextureInfo {
    offset: u32,
    width: u32,
    height: u32,
    pad0: u32,
}

struct TriangleUv {
    uv0: vec2<f32>,
    uv1: vec2<f32>,
    uv2: vec2<f32>,
}

const LIGHT_POINT: u32 = 0u;
const LIGHT_DIRECTIONAL: u32 = 1u;
const LIGHT_SPOT: u32 = 2u;

struct PathState {
    weight: vec3<f32>,
    pixel: u32,
}

// A PathState as the path queues hold it: one vec4<u32> over its 16 bytes, the weight's
// f32 bits in xyz and the pixel in w (one load or store instead of two on llvmpipe; the
// pixel stays an integer: small ones are denormals as f32). A pixel alone is read as
// `.weight_pixel.w`, one component.
struct PathWords {
    weight_pixel: vec4<u32>,
}

fn path_words(p: PathState) -> PathWords {
    return PathWords(vec4<u32>(bitcast<vec3<u32>>(p.weight), p.pixel));
}

fn path_from_words(w: PathWords) -> PathState {
    return PathState(bitcast<vec3<f32>>(w.weight_pixel.xyz), w.weight_pixel.w);
}

struct CameraParams {
    eye: vec3<f32>,
    width: u32,
    forward: vec3<f32>,
    height: u32,
    right: vec3<f32>, // half image-plane width at distance 1
    jitter: u32,
    up: vec3<f32>, // half image-plane height at distance 1
    region_x: u32, // the rendered region of the image: first column,
    region_y: u32, // first row,
    region_width: u32, // width
    accum_stride: u32, // pixels of one ray-tree level's part of the accumulator
    pad0: u32,
}

struct PassParams {
    count: u32,
    sample: u32,
    seed: u32,
    offset: u32, // queue index of the chunk's first ray
    depth: u32,
    max_depth: u32,
    min_weight: f32,
    tile_first: u32, // first pixel of the tile
    query: u32, // intersect stage: QUERY_CLOSEST or QUERY_ANY, | QUERY_ORDERED
}

const QUERY_CLOSEST: u32 = 0u;
const QUERY_ANY: u32 = 1u;
const QUERY_ORDERED: u32 = 2u; // flag: thread k takes ray_order[k] (batch queries)

const NO_HIT: u32 = 0xffffffffu;
const LEAF_BIT: u32 = 0x80000000u;
const LEAF_COUNT_SHIFT: u32 = 27u;
const LEAF_FIRST_MASK: u32 = 0x07ffffffu;
