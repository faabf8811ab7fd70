//! The "everything enabled" variant of a scene: the same scene arrays, padded so that the
//! composed shaders hold every shape, material and texture module, as one general
//! pipeline for all scenes would. It measures what composing only the modules a scene
//! needs saves (`raywave bench composition`, docs/benchmarks.md).
//!
//! Each absent primitive kind gets one primitive that no ray can hit, behind a BVH node
//! whose two boxes are the single point `FAR` (a ray passes such a box only when aimed
//! within about 4e-7 rad of it, and even then meets a zero-area triangle, a zero-radius
//! sphere or a unit sphere 1e30 away); an absent plane list gets a plane of zero normal
//! (t = 0 / 0 is NaN, which no comparison accepts). So the image is the scene's own, while
//! every traversal runs and every module is compiled. The scene's light count, background,
//! environment, shadow mode, ray-origin strategy and precision stay: they are the scene's
//! data and settings, not modules; so do its implicit surfaces (code generated from the
//! scene's own expressions).

use super::prepare::{InstanceData, SceneData};
use crate::bvh::FlatBvh;
use crate::layout::{self, BvhNode, LEAF_BIT};

/// Where the unreachable primitives are.
const FAR: [f32; 3] = [1e30, 1e30, 1e30];

/// A BVH of one interior node whose two child boxes are the point `FAR`, both children
/// the leaf holding primitive 0.
fn unreachable_bvh() -> FlatBvh {
    let leaf = LEAF_BIT; // first 0, count 1
    FlatBvh {
        nodes: vec![BvhNode {
            left_min: FAR,
            left: leaf,
            left_max: FAR,
            right: leaf,
            right_min: FAR,
            right_max: FAR,
            ..Default::default()
        }],
        root: 0,
        depth: 1,
        primitive_order: vec![0],
        build_time: Default::default(),
    }
}

/// The row form of "translate by -FAR" (world to object: the linear part, and 0 as the low
/// part of the translation, which FAR's f32 holds exactly) and of its inverse (object to
/// world): a shape or instance sitting at FAR.
fn at_far() -> [[f32; 4]; 3] {
    [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]
}

fn from_far() -> [[f32; 4]; 3] {
    [[1.0, 0.0, 0.0, FAR[0]], [0.0, 1.0, 0.0, FAR[1]], [0.0, 0.0, 1.0, FAR[2]]]
}

/// `data` with every shape kind, material module and texture path enabled.
pub fn everything_enabled(data: &SceneData) -> SceneData {
    let mut d = data.clone();
    let degenerate = |p: [f32; 3]| layout::Triangle { v0: p, v1: p, v2: p, ..Default::default() };
    if d.triangles.is_none() && d.tri_cwbvh.is_none() {
        d.triangles = Some((unreachable_bvh(), vec![degenerate(FAR)]));
    }
    if d.spheres.is_none() {
        d.spheres = Some((unreachable_bvh(), vec![layout::Sphere { center: FAR, radius: 0.0, ..Default::default() }]));
    }
    if d.planes.is_empty() {
        d.planes.push(layout::Plane::default()); // normal 0: never hit
    }
    if d.shapes.is_none() {
        let [to_object0, to_object1, to_object2] = at_far();
        let [to_world0, to_world1, to_world2] = from_far();
        let sphere = layout::Shape {
            to_object0,
            to_object1,
            to_object2,
            to_world0,
            to_world1,
            to_world2,
            kind: layout::SHAPE_SPHERE,
            object: 0,
            material: 0,
            param: 0.0,
        };
        d.shapes = Some((unreachable_bvh(), vec![sphere]));
    }
    // Every analytic kind, blobs and CSG.
    d.shape_kinds |= (1 << layout::SHAPE_SPHERE)
        | (1 << layout::SHAPE_DISK)
        | (1 << layout::SHAPE_BOX)
        | (1 << layout::SHAPE_CYLINDER)
        | (1 << layout::SHAPE_CONE)
        | (1 << layout::SHAPE_TORUS)
        | (1 << layout::SHAPE_BLOB)
        | (1 << layout::SHAPE_CSG);
    d.csg_stack = d.csg_stack.max(2);
    if d.instances.is_none() {
        let [to_object0, to_object1, to_object2] = at_far();
        let [to_world0, to_world1, to_world2] = from_far();
        d.instances = Some(InstanceData {
            tlas: unreachable_bvh(),
            records: vec![layout::Instance {
                to_object0,
                to_object1,
                to_object2,
                to_world0,
                to_world1,
                to_world2,
                root: LEAF_BIT, // the BLAS is a single leaf: the degenerate triangle
                object: 0,
                material: 0,
                det_sign: 1.0,
            }],
            blas_nodes: Vec::new(),
            blas_prims: vec![degenerate([0.0; 3])],
            blas_roots: vec![LEAF_BIT],
            blas_ranges: vec![(0, 1)],
            record_mesh: vec![0],
            blas_depth: 0,
            build_time: Default::default(),
            bounds: ([0.0; 3], [0.0; 3]), // never hit: no part of the box rays are sorted by
        });
    }
    let sh = &mut d.shading;
    (sh.lit, sh.phong, sh.checker, sh.mirror, sh.glass, sh.textures, sh.uvs) =
        (true, true, true, true, true, true, true);
    if d.texels.is_empty() {
        d.texels.push([0.0; 4]);
        d.texture_infos.push(layout::TextureInfo { offset: 0, width: 1, height: 1, pad0: 0 });
    }
    if d.tri_uvs.is_empty() {
        // object_uv_base already says NO_TEXTURE for every object: this entry is never read.
        d.tri_uvs.push(layout::TriangleUv::default());
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shaders::{compose, Stage};

    #[test]
    fn every_module_is_composed_for_a_spheres_only_scene() {
        let mut scene = crate::scene::default_scene();
        scene.meshes.clear();
        scene.planes.clear();
        let data = SceneData::new(&scene, Default::default());
        let everything = everything_enabled(&data);
        let modules = |d: &SceneData, stage| compose(stage, &d.features()).unwrap().modules;
        let few = modules(&data, Stage::Intersect);
        let all = modules(&everything, Stage::Intersect);
        assert!(!few.iter().any(|m| m.contains("triangle") || m.contains("torus") || m.contains("instance")));
        for m in [
            "lib/triangle.wgsl",
            "lib/plane.wgsl",
            "lib/torus.wgsl",
            "lib/csg.wgsl",
            "lib/blob.wgsl",
            "lib/instance.wgsl",
        ] {
            assert!(all.iter().any(|n| n == m), "{m} missing from {all:?}");
        }
        let shade = modules(&everything, Stage::Shade);
        for m in ["lib/phong.wgsl", "lib/checker.wgsl", "lib/glass.wgsl", "lib/texture.wgsl", "lib/surface_uv.wgsl"] {
            assert!(shade.iter().any(|n| n == m), "{m} missing from {shade:?}");
        }
        // The scene's own arrays are untouched.
        assert_eq!(everything.spheres.as_ref().unwrap().1, data.spheres.as_ref().unwrap().1);
        assert_eq!(everything.lights.len(), data.lights.len());
    }
}
