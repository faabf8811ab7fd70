//! Every struct shared with WGSL, `#[repr(C)]` + Pod, sizes asserted at compile time.
//! The WGSL twins live in `shaders/lib/layout.wgsl`; a unit test below parses that file
//! with naga and compares every member offset and struct size with these.
//!
//! `vec3<f32>` in a WGSL storage buffer is 16-byte aligned, so each is written here as
//! `[f32; 3]` followed by a named 4-byte word that fills the lane.

use bytemuck::{Pod, Zeroable};

/// A ray: points `origin + t * dir` for `t` in [tmin, tmax]. `dir` need not be unit
/// length (t is then in units of |dir|). repr(C), Pod, 32 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Ray {
    pub origin: [f32; 3],
    pub tmin: f32,
    pub dir: [f32; 3],
    pub tmax: f32, // may be +inf
}
const _: () = assert!(size_of::<Ray>() == 32);

/// `Hit::object` of a ray that hit nothing.
pub const NO_HIT: u32 = u32::MAX;

/// The closest hit of a ray. repr(C), Pod, 64 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Hit {
    pub t: f32,           // ray parameter of the hit; undefined on a miss
    pub prim: u32,        // primitive index within its object (triangle index in its mesh, else 0)
    pub object: u32,      // object id (see `Scene::object_id`), NO_HIT on a miss
    pub material: u32,    // material index of the object
    pub point: [f32; 3],  // world-space hit point, origin + t * dir
    pub u: f32,           // surface parameter: barycentric b1 on triangles
    pub normal: [f32; 3], // unit geometric normal, outward (front side for triangles: CCW)
    pub v: f32,           // surface parameter: barycentric b2 on triangles
    /// A conservative bound on each component of `point`'s floating-point error: the
    /// surface passes through the box point +- error (Pharr et al., pbrt 4th ed. 6.8).
    /// Spawned rays start outside it (`Tracer::spawn`).
    pub error: [f32; 3],
    pub pad0: u32,
}
const _: () = assert!(size_of::<Hit>() == 64);

impl Hit {
    pub fn is_hit(&self) -> bool {
        self.object != NO_HIT
    }
}

/// Bit set in a BVH child word when the child is a leaf.
pub const LEAF_BIT: u32 = 1 << 31;
/// A leaf word holds `count - 1` in 4 bits at this shift and the first primitive in the low bits.
pub const LEAF_COUNT_SHIFT: u32 = 27;
/// The most primitives one leaf may hold.
pub const MAX_LEAF_PRIMS: u32 = 16;
/// The first primitive of a leaf must fit below this.
pub const MAX_LEAF_FIRST: u32 = 1 << LEAF_COUNT_SHIFT;

/// An inner node of a binary BVH storing both children's boxes, so that one fetch tests
/// two boxes (Aila and Laine 2009). Child words: an inner child is its node index; a leaf
/// child is `LEAF_BIT | (count - 1) << LEAF_COUNT_SHIFT | first` where primitives
/// `first..first + count` are contiguous in the primitive buffer. repr(C), Pod, 64 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct BvhNode {
    pub left_min: [f32; 3],
    pub left: u32, // child word of the left child
    pub left_max: [f32; 3],
    pub right: u32, // child word of the right child
    pub right_min: [f32; 3],
    pub pad0: u32,
    pub right_max: [f32; 3],
    pub pad1: u32,
}
const _: () = assert!(size_of::<BvhNode>() == 64);
// The WGSL struct is four vec4s (layout.wgsl): the child words are the w lanes of the first two.
const _: () = assert!(std::mem::offset_of!(BvhNode, left) == 12 && std::mem::offset_of!(BvhNode, right) == 28);

/// A node of the compressed 8-wide BVH (Ylitie, Karras and Laine 2017, "Efficient
/// incoherent ray traversal on GPUs through compressed wide BVHs"), byte for byte obvhs's
/// `CwBvhNode` (host/bvh/cwbvh.rs). Child c's box is `p + q * 2^(e - 127)` per axis for
/// its bytes q = lo_*[c], hi_*[c] (byte c of a pair of words is bits 8 (c % 4).. of word
/// c / 4), computed in f32 exactly so; host/bvh/cwbvh.rs quantizes so that box contains the
/// child's contents. repr(C), Pod, 80 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct CwNode {
    pub p: [f32; 3],          // origin of the quantization grid: the minimum of the node's contents
    pub e_imask: u32, // bytes: biased f32 exponents of the grid step in x, y, z; imask (bit c: child c is a node)
    pub child_base: u32, // index of the first child node; inner children follow in slot order
    pub prim_base: u32, // first primitive slot of the leaf children
    pub child_meta: [u32; 2], // per child, a byte: 0 empty; inner 0b001_11sss (24 + slot s); leaf: unary count (1..=3) in bits 5..8, offset from prim_base in bits 0..5
    pub lo_x: [u32; 2],       // per child, quantized box bytes
    pub hi_x: [u32; 2],
    pub lo_y: [u32; 2],
    pub hi_y: [u32; 2],
    pub lo_z: [u32; 2],
    pub hi_z: [u32; 2],
}
const _: () = assert!(size_of::<CwNode>() == 80);
// The WGSL struct is five vec4s (layout.wgsl): each 16 bytes must hold the fields it is read as.
const _: () = assert!(
    std::mem::offset_of!(CwNode, e_imask) == 12
        && std::mem::offset_of!(CwNode, child_meta) == 24
        && std::mem::offset_of!(CwNode, hi_x) == 40
        && std::mem::offset_of!(CwNode, hi_y) == 56
        && std::mem::offset_of!(CwNode, hi_z) == 72
);

/// A triangle, vertices in world space. repr(C), Pod, 48 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Triangle {
    pub v0: [f32; 3],
    pub prim: u32, // index of the triangle within its mesh
    pub v1: [f32; 3],
    pub object: u32, // object id of its mesh
    pub v2: [f32; 3],
    pub material: u32, // material index
}
const _: () = assert!(size_of::<Triangle>() == 48);

/// A sphere. repr(C), Pod, 32 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Sphere {
    pub center: [f32; 3],
    pub radius: f32,
    pub object: u32,
    pub material: u32,
    pub pad0: u32,
    pub pad1: u32,
}
const _: () = assert!(size_of::<Sphere>() == 32);

/// An infinite plane: the points p with dot(normal, p - point) == 0, the scene's point
/// and normal as given (the normal only scaled by a power of two, which is exact, so that
/// its largest component lies in [1, 2)). repr(C), Pod, 32 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Plane {
    pub point: [f32; 3],
    pub object: u32,
    pub normal: [f32; 3], // not unit length
    pub material: u32,
}
const _: () = assert!(size_of::<Plane>() == 32);

/// `Shape::kind` values: which canonical object-space shape a record holds (see
/// `scene::ShapeKind` for each shape's definition). The WGSL twins are SHAPE_* in
/// layout.wgsl.
pub const SHAPE_SPHERE: u32 = 0;
pub const SHAPE_DISK: u32 = 1;
pub const SHAPE_BOX: u32 = 2;
pub const SHAPE_CYLINDER: u32 = 3;
pub const SHAPE_CONE: u32 = 4;
pub const SHAPE_TORUS: u32 = 5;
/// A CSG object's BVH leaf: `param` holds (as bits) the index in the shape buffer of its
/// tree's header record, which is followed by the tree's nodes in postfix order
/// (primitives as ordinary shape records, set operations as CSG_* records).
pub const SHAPE_CSG: u32 = 7;
/// A blobby object: `param` holds (as bits) the index of its header record (ball count
/// in `object`, the threshold in `param`, the field's Lipschitz bound in `to_object0.x`),
/// which is followed by its balls (`to_object0` = centre and radius, `to_object1.x` =
/// weight), all after the BVH's records.
pub const SHAPE_BLOB: u32 = 6;
/// An implicit surface (scene::Implicit): `param` holds (as bits) its index among the
/// scene's implicit surfaces, whose functions and bounds the shaders are compiled with
/// (host/shaders/implicit.rs); the record's M^-1 places it.
pub const SHAPE_IMPLICIT: u32 = 8;
/// `Shape::kind` of a CSG tree's op nodes (only after a CSG header, never in the BVH).
pub const CSG_UNION: u32 = 16;
pub const CSG_INTERSECTION: u32 = 17;
pub const CSG_DIFFERENCE: u32 = 18;

/// An analytic shape: a canonical shape in object space and the affine map from world
/// to object space (M^-1, rows 0..2 of the 4x4 matrix; row 3 is [0, 0, 0, 1]). A world
/// ray (o, d) is intersected as (M^-1 o, M^-1 d) without normalising the direction, so
/// t is the same in both spaces; normals go back by the inverse transpose, (M^-1)^T n,
/// and hit points (with their error bounds) by M. repr(C), Pod, 112 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Shape {
    pub to_object0: [f32; 4], // row 0 of M^-1: xyz the linear part, w the low part of M's translation
    pub to_object1: [f32; 4], // row 1
    pub to_object2: [f32; 4], // row 2
    pub kind: u32,            // SHAPE_*
    pub object: u32,          // object id
    pub material: u32,        // material index
    pub param: f32,           // torus: minor / major radius (the major radius is folded into M); else 0
    pub to_world0: [f32; 4],  // row 0 of M: xyz the linear part, w the translation
    pub to_world1: [f32; 4],  // row 1
    pub to_world2: [f32; 4],  // row 2
}
const _: () = assert!(size_of::<Shape>() == 112);

/// An instance of a shared mesh (two-level BVH): the world-to-object map M^-1 (rows
/// 0..2, as in `Shape`), and the child word of the root of its mesh's bottom-level BVH,
/// already rebased into the concatenated node and triangle buffers (`blas_nodes`,
/// `blas_prims`). A world ray is traversed there as (M^-1 o, M^-1 d), the direction not
/// normalised, so t is the same in both spaces; hit points go back by M. repr(C), Pod,
/// 112 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Instance {
    pub to_object0: [f32; 4], // row 0 of M^-1: xyz the linear part, w the low part of M's translation
    pub to_object1: [f32; 4], // row 1
    pub to_object2: [f32; 4], // row 2
    pub root: u32,            // child word of the mesh's BLAS root, rebased
    pub object: u32,          // object id
    pub material: u32,        // material index
    pub det_sign: f32,        // sign of det M (-1: mirrored; barycentrics as for a baked mesh)
    pub to_world0: [f32; 4],  // row 0 of M: xyz the linear part, w the translation
    pub to_world1: [f32; 4],  // row 1
    pub to_world2: [f32; 4],  // row 2
}
const _: () = assert!(size_of::<Instance>() == 112);

/// Material flag: shading sends shadow rays (diffuse, Phong or checker terms present).
pub const MAT_LIT: u32 = 1;
/// Material flag: a smooth dielectric (ior, absorption).
pub const MAT_GLASS: u32 = 2;
/// Material flag: a perfect mirror term (mirror).
pub const MAT_MIRROR: u32 = 4;
/// Material flag: checkerboard albedo in world space.
pub const MAT_CHECKER_WORLD: u32 = 8;
/// Material flag: checkerboard albedo in (u, v).
pub const MAT_CHECKER_UV: u32 = 16;

/// A material in Whitted's model (see `scene::Material`). repr(C), Pod, 96 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Material {
    pub albedo: [f32; 3],        // Lambertian reflectance, linear RGB
    pub flags: u32,              // MAT_* bits
    pub specular: [f32; 3],      // Phong ks
    pub exponent: f32,           // Phong n
    pub ambient: [f32; 3],       // Phong ka (times the scene's ambient radiance)
    pub ior: f32,                // index of refraction (MAT_GLASS)
    pub mirror: [f32; 3],        // mirror reflectance (MAT_MIRROR)
    pub checker_scale: f32,      // checker squares per unit
    pub absorption: [f32; 3],    // Beer-Lambert coefficient per unit length inside glass
    pub texture: u32,            // index into the texture table multiplying the albedo, or NO_TEXTURE
    pub checker_color: [f32; 3], // the checker's second albedo
    pub pad1: u32,
}
const _: () = assert!(size_of::<Material>() == 96);

/// `Material::texture` of an untextured material; `object_uv_base` of a mesh without (u, v).
pub const NO_TEXTURE: u32 = u32::MAX;
/// Set in an `object_uv_base` entry whose barycentrics (b1, b2) arrive swapped (a mirroring instance).
pub const UV_SWAP_BIT: u32 = 1 << 31;

/// Where a texture's texels start in the texel buffer, and its size. repr(C), Pod, 16 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct TextureInfo {
    pub offset: u32, // index of the first texel (rows top to bottom, linear RGBA f32)
    pub width: u32,
    pub height: u32,
    pub pad0: u32,
}
const _: () = assert!(size_of::<TextureInfo>() == 16);

/// Texture coordinates of a triangle's three vertices. repr(C), Pod, 24 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct TriangleUv {
    pub uv0: [f32; 2],
    pub uv1: [f32; 2],
    pub uv2: [f32; 2],
}
const _: () = assert!(size_of::<TriangleUv>() == 24);

/// `Light::kind` of a point light.
pub const LIGHT_POINT: u32 = 0;
/// `Light::kind` of a directional light.
pub const LIGHT_DIRECTIONAL: u32 = 1;
/// `Light::kind` of a spot light.
pub const LIGHT_SPOT: u32 = 2;

/// A light. repr(C), Pod, 48 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct Light {
    pub position: [f32; 3],  // point, spot
    pub kind: u32,           // LIGHT_*
    pub intensity: [f32; 3], // W/sr (point, spot), W/m^2 (directional)
    pub cos_inner: f32,      // spot: cosine of the full-intensity half-angle
    pub direction: [f32; 3], // unit direction the light travels (directional, spot)
    pub cos_outer: f32,      // spot: cosine of the cut-off half-angle
}
const _: () = assert!(size_of::<Light>() == 48);

/// What a queued ray carries besides the ray: its weight in the pixel and the pixel.
/// repr(C), Pod, 16 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PathState {
    pub weight: [f32; 3], // product of the reflectances and transmittances on the way
    pub pixel: u32,       // index of the image pixel this ray contributes to
}
const _: () = assert!(size_of::<PathState>() == 16);

/// The camera and image, as the generate and accumulate kernels read them. repr(C), Pod,
/// 80 bytes. A render covers the region (region_x, region_y) + region_width x (its
/// pixels / region_width) of the width x height image: a pixel's sample jitter hashes
/// its index in the whole image, so a region's pixels are those of the whole render.
/// A sample at image position (x, y) (pixels, y down) gets the direction
/// `forward + (2 (x / width) - 1) * right - (2 (y / height) - 1) * up`, normalised.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct CameraParams {
    pub eye: [f32; 3],
    pub width: u32,
    pub forward: [f32; 3], // unit view direction
    pub height: u32,
    pub right: [f32; 3], // half the image plane's width at distance 1, along camera x
    pub jitter: u32,     // 1: jitter samples in the pixel, 0: pixel centres
    pub up: [f32; 3],    // half the image plane's height at distance 1, along camera y
    pub region_x: u32,   // the rendered region's first column in the image
    pub region_y: u32,   // its first row
    pub region_width: u32,
    pub accum_stride: u32, // pixels of one ray-tree level's part of the accumulator
    pub pad0: u32,
}
const _: () = assert!(size_of::<CameraParams>() == 80);

/// Push constants of every kernel: the pass being run. repr(C), Pod, 36 bytes.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct PassParams {
    pub count: u32,      // threads that do work: rays, pixels or shadow-ray slots
    pub sample: u32,     // index of the sample pass, 0..spp
    pub seed: u32,       // user seed of the RNG
    pub offset: u32,     // index in the ray queue of this chunk's first ray
    pub depth: u32,      // bounce depth of the rays being shaded (camera rays: 0)
    pub max_depth: u32,  // rays at this depth spawn no mirror or glass rays
    pub min_weight: f32, // secondary rays of a lower weight (max channel) are dropped
    pub tile_first: u32, // index of the tile's first pixel
    pub query: u32,      // intersect stage: QUERY_CLOSEST or QUERY_ANY, | QUERY_ORDERED
}
const _: () = assert!(size_of::<PassParams>() == 36);

/// `PassParams::query` of the intersect kernel: the closest hit of each ray into `hits`.
pub const QUERY_CLOSEST: u32 = 0;
/// `PassParams::query` of the intersect kernel: whether anything blocks each ray, into
/// `occluded` (shadow rays).
pub const QUERY_ANY: u32 = 1;
/// A flag of `PassParams::query` (batch queries composed with `Features::query_order`):
/// thread k takes the ray and result slot `ray_order[k]`.
pub const QUERY_ORDERED: u32 = 2;

/// A shared struct's WGSL name, Rust size, and (member, offset) list.
pub type StructLayout = (&'static str, usize, Vec<(&'static str, usize)>);

/// Every shared struct, by its WGSL name, with its Rust size and member offsets.
pub fn shared_structs() -> Vec<StructLayout> {
    use std::mem::offset_of;
    macro_rules! layout {
        ($t:ident { $($f:ident),* }) => {
            (stringify!($t), size_of::<$t>(), vec![$((stringify!($f), offset_of!($t, $f))),*])
        };
        // A WGSL struct of vec4s over a Rust struct's bytes: each member named after the
        // field it starts at (`member: field` where the names differ).
        ($name:literal over $t:ident { $($m:ident $(: $f:ident)?),* }) => {
            ($name, size_of::<$t>(), vec![$((stringify!($m), offset!($t, $($f)? $m))),*])
        };
    }
    macro_rules! offset {
        ($t:ident, $f:ident $m:ident) => {
            offset_of!($t, $f)
        };
        ($t:ident, $m:ident) => {
            offset_of!($t, $m)
        };
    }
    vec![
        layout!(Ray { origin, tmin, dir, tmax }),
        // The queues' and trees' elements as WGSL reads them: vec4s over the same bytes.
        layout!("RayWords" over Ray { origin, dir }),
        layout!(Hit { t, prim, object, material, point, u, normal, v, error, pad0 }),
        layout!("HitWords" over Hit { t, point, normal, error }),
        layout!("BvhNode" over BvhNode { left_min, left_max, right_min, right_max }),
        layout!("CwNode" over CwNode { p, child_base, lo_x, lo_y, lo_z }),
        layout!(Triangle { v0, prim, v1, object, v2, material }),
        layout!(Sphere { center, radius, object, material, pad0, pad1 }),
        layout!(Plane { point, object, normal, material }),
        layout!(Material {
            albedo,
            flags,
            specular,
            exponent,
            ambient,
            ior,
            mirror,
            checker_scale,
            absorption,
            texture,
            checker_color,
            pad1
        }),
        layout!(TextureInfo { offset, width, height, pad0 }),
        layout!(TriangleUv { uv0, uv1, uv2 }),
        layout!(Light { position, kind, intensity, cos_inner, direction, cos_outer }),
        layout!(PathState { weight, pixel }),
        layout!("PathWords" over PathState { weight_pixel: weight }),
        layout!(Shape {
            to_object0,
            to_object1,
            to_object2,
            kind,
            object,
            material,
            param,
            to_world0,
            to_world1,
            to_world2
        }),
        layout!(Instance {
            to_object0,
            to_object1,
            to_object2,
            root,
            object,
            material,
            det_sign,
            to_world0,
            to_world1,
            to_world2
        }),
        layout!(CameraParams {
            eye,
            width,
            forward,
            height,
            right,
            jitter,
            up,
            region_x,
            region_y,
            region_width,
            accum_stride,
            pad0
        }),
        layout!(PassParams { count, sample, seed, offset, depth, max_depth, min_weight, tile_first, query }),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Parse `shaders/lib/layout.wgsl` with naga and compare each shared struct's member
    /// names, offsets and span with Rust's.
    #[test]
    fn wgsl_layout_matches_rust() {
        let src = crate::shaders::source("lib/layout.wgsl").expect("layout.wgsl is embedded");
        let module = naga::front::wgsl::parse_str(src).expect("layout.wgsl parses");
        let mut checked = 0;
        for (name, size, fields) in shared_structs() {
            let ty = module
                .types
                .iter()
                .find(|(_, t)| t.name.as_deref() == Some(name))
                .unwrap_or_else(|| panic!("struct {name} is missing from layout.wgsl"));
            let naga::TypeInner::Struct { members, span } = &ty.1.inner else {
                panic!("{name} is not a struct in WGSL");
            };
            assert_eq!(*span as usize, size, "size of {name}");
            assert_eq!(members.len(), fields.len(), "member count of {name}");
            for (m, (field, offset)) in members.iter().zip(&fields) {
                assert_eq!(m.name.as_deref(), Some(*field), "member order of {name}");
                assert_eq!(m.offset as usize, *offset, "offset of {name}.{field}");
            }
            checked += 1;
        }
        assert_eq!(checked, 19);
    }
}
