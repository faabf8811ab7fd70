//! From a validated `Scene` to the plain arrays the kernels read: BVHs built, primitives
//! laid out in leaf order, and the feature set that decides which shader code is composed.

use crate::bvh::{self, cwbvh::FlatCwbvh, BvhPreset, FlatBvh};
use crate::layout;
use crate::scene::{transformed_bounds, Blob, CsgNode, CsgOp, ObjectRef, Scene, Shape, ShapeKind};
use crate::scene::{Background, BvhLayout, GlassShadows, LightKind, TextureSpace};
use crate::shaders::{Features, ImplicitSurface, InstanceShape, ShadingFeatures};
use glam::{DAffine3, DVec3, Vec3};
use std::time::Duration;

/// Everything of a scene that goes to the GPU, as host arrays. Absent kinds are `None`.
#[derive(Clone, Debug, Default)]
pub struct SceneData {
    pub triangles: Option<(FlatBvh, Vec<layout::Triangle>)>,
    /// The triangles in a compressed 8-wide BVH instead (`bvh_layout = "cwbvh"`): at most
    /// one of `triangles` and `tri_cwbvh` is set.
    pub tri_cwbvh: Option<(FlatCwbvh, Vec<layout::Triangle>)>,
    pub spheres: Option<(FlatBvh, Vec<layout::Sphere>)>,
    /// The spheres' and shapes' boxes in the order of their records (the ray-query
    /// backend's box geometry, and the scene's bounds for reordering query rays).
    pub sphere_bounds: Vec<([f32; 3], [f32; 3])>,
    pub shape_bounds: Vec<([f32; 3], [f32; 3])>,
    pub backend: crate::scene::Backend,
    pub planes: Vec<layout::Plane>,
    /// Analytic shapes (scene::Shape) in leaf order, and a bit set of the kinds present
    /// (1 << layout::SHAPE_*).
    pub shapes: Option<(FlatBvh, Vec<layout::Shape>)>,
    pub shape_kinds: u32,
    pub csg_stack: u32, // span lists a CSG evaluation holds at once (0: no CSG)
    /// Implicit surfaces as the shaders are compiled for them, in the order of their
    /// records' `param` (layout::SHAPE_IMPLICIT).
    pub implicits: Vec<ImplicitSurface>,
    /// Instanced meshes: a two-level BVH (None without instances).
    pub instances: Option<InstanceData>,
    pub materials: Vec<layout::Material>,
    pub lights: Vec<layout::Light>,
    pub shading: ShadingFeatures,
    pub moller_trumbore: bool,               // the scene asks for Moller-Trumbore triangles
    pub ray_origin: crate::scene::RayOrigin, // the scene's strategy for spawned rays
    pub precision: crate::scene::Precision,  // arithmetic of the ray-primitive tests
    pub workgroup_size: u32,                 // threads per workgroup of every kernel
    pub texels: Vec<[f32; 4]>,               // every texture's texels, one after another
    pub texture_infos: Vec<layout::TextureInfo>,
    pub tri_uvs: Vec<layout::TriangleUv>, // (u, v) of the triangles of meshes that have them
    pub object_uv_base: Vec<u32>,         // per object id: its first entry in tri_uvs, or NO_TEXTURE
}

/// Instanced meshes as the intersect kernel traverses them: a top-level BVH (TLAS) over
/// the instances' world-space bounds, and each distinct mesh once, in object space, with
/// its own bottom-level BVH (BLAS). All BLAS nodes share one buffer and all their
/// triangles another; each BLAS's child words are rebased by its offsets there, so an
/// instance needs only its root word.
#[derive(Clone, Debug, Default)]
pub struct InstanceData {
    pub tlas: FlatBvh,
    pub records: Vec<layout::Instance>, // in TLAS leaf order
    pub blas_nodes: Vec<layout::BvhNode>,
    pub blas_prims: Vec<layout::Triangle>, // object space; `object` and `material` unused
    pub blas_roots: Vec<u32>,              // per instance mesh: its rebased root word
    pub blas_ranges: Vec<(u32, u32)>,      // per instance mesh: (first, count) of its triangles in blas_prims
    pub record_mesh: Vec<u32>,             // per record: its instance mesh
    pub blas_depth: u32,                   // the deepest BLAS
    pub build_time: Duration,              // every BLAS and the TLAS
    pub bounds: ([f32; 3], [f32; 3]),      // of every instance, in world space
}

/// A child word of a BVH moved `nodes` nodes and `prims` primitives along.
fn rebase(word: u32, nodes: u32, prims: u32) -> u32 {
    if word & layout::LEAF_BIT == 0 {
        return word + nodes;
    }
    let first = (word & (layout::MAX_LEAF_FIRST - 1)) + prims;
    assert!(first < layout::MAX_LEAF_FIRST, "instanced triangles exceed the GPU leaf encoding");
    (word & !(layout::MAX_LEAF_FIRST - 1)) | first
}

/// A shape record placed by m (object to world): the rows of M^-1 and of M.
fn placed_shape(m: &DAffine3, kind: u32, object: u32, material: u32, param: f32) -> layout::Shape {
    let [to_object0, to_object1, to_object2] = to_object_rows(m);
    let [to_world0, to_world1, to_world2] = to_world_rows(m);
    layout::Shape { to_object0, to_object1, to_object2, to_world0, to_world1, to_world2, kind, object, material, param }
}

/// The largest f32 at most x (x finite and within f32's range).
fn f32_below(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) > x {
        f.next_down()
    } else {
        f
    }
}

/// The smallest f32 at least x (x finite and within f32's range).
fn f32_above(x: f64) -> f32 {
    let f = x as f32;
    if (f as f64) < x {
        f.next_up()
    } else {
        f
    }
}

/// v scaled by the power of two that puts its largest component in [1, 2): exact, so the
/// direction is the one given, and no product of its components overflows or underflows.
fn power_of_two_scaled(v: Vec3) -> Vec3 {
    let m = v.abs().max_element();
    if m == 0.0 || !m.is_normal() {
        return v;
    }
    let e = ((m.to_bits() >> 23) & 0xff) as i32 - 127;
    (v.as_dvec3() * 2f64.powi(-e)).as_vec3()
}

/// The rows of M^-1 for the GPU: xyz its linear part L^-1, w the low part T - f32(T) of
/// M's translation T (whose f32 part is M's rows' w): a world point p goes to object space
/// as L^-1 ((p - T_hi) - T_lo), relative to the shape's origin first (lib/ray.wgsl's
/// affine_point_to_object), so the translation is kept to about 48 bits.
fn to_object_rows(m: &DAffine3) -> [[f32; 4]; 3] {
    let inverse = m.matrix3.inverse();
    let row = |r: usize| {
        let t = m.translation[r];
        [inverse.x_axis[r] as f32, inverse.y_axis[r] as f32, inverse.z_axis[r] as f32, (t - t as f32 as f64) as f32]
    };
    [row(0), row(1), row(2)]
}

/// The rows (xyz the linear part, w the translation) of the affine map m, for the GPU.
fn to_world_rows(m: &DAffine3) -> [[f32; 4]; 3] {
    let row =
        |r: usize| [m.matrix3.x_axis[r], m.matrix3.y_axis[r], m.matrix3.z_axis[r], m.translation[r]].map(|x| x as f32);
    [row(0), row(1), row(2)]
}

/// The world-space box of the object-space box (lo, hi) moved by M (its eight corners,
/// in f64), padded outwards by 1e-4 of its size so that neither rounding to f32 nor the
/// rounding of the ray's move into object space can cut into the geometry.
fn world_bounds(m: &DAffine3, lo: DVec3, hi: DVec3) -> ([f32; 3], [f32; 3]) {
    let (wlo, whi) = transformed_bounds(m, lo, hi);
    let pad = (whi - wlo).max_element() * 1e-4 + whi.abs().max(wlo.abs()).max_element() * 1e-6;
    (((wlo - pad).as_vec3()).to_array(), ((whi + pad).as_vec3()).to_array())
}

fn instance_data(scene: &Scene, preset: BvhPreset) -> Option<InstanceData> {
    let backend = scene.settings.backend;
    // Instances of a mesh without triangles (possible in scenes built in code; the scene
    // file rejects empty meshes) can never be hit: leave them out.
    let visible = |inst: &&crate::scene::Instance| !scene.instance_meshes[inst.mesh as usize].indices.is_empty();
    if !scene.instances.iter().any(|i| visible(&i)) {
        return None;
    }
    let start = std::time::Instant::now();
    let mut data = InstanceData::default();
    let mut mesh_bounds = Vec::with_capacity(scene.instance_meshes.len());
    for mesh in &scene.instance_meshes {
        let tris: Vec<layout::Triangle> = mesh
            .indices
            .iter()
            .enumerate()
            .map(|(prim, idx)| {
                let [v0, v1, v2] = idx.map(|i| arr(mesh.positions[i as usize]));
                layout::Triangle { v0, prim: prim as u32, v1, v2, ..Default::default() }
            })
            .collect();
        let boxes: Vec<_> = tris
            .iter()
            .map(|t| {
                let (a, b, c) = (Vec3::from(t.v0), Vec3::from(t.v1), Vec3::from(t.v2));
                (arr(a.min(b).min(c)), arr(a.max(b).max(c)))
            })
            .collect();
        let (lo, hi) = boxes.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), (a, b)| {
            (lo.min(Vec3::from(*a)), hi.max(Vec3::from(*b)))
        });
        mesh_bounds.push((lo.as_dvec3(), hi.as_dvec3()));
        let (nodes, prims) = (data.blas_nodes.len() as u32, data.blas_prims.len() as u32);
        data.blas_ranges.push((prims, tris.len() as u32));
        if boxes.is_empty() {
            data.blas_roots.push(0); // never referenced: its instances are left out
            continue;
        }
        let flat = tree(&boxes, preset, backend);
        data.blas_nodes.extend(flat.nodes.iter().map(|n| layout::BvhNode {
            left: rebase(n.left, nodes, prims),
            right: rebase(n.right, nodes, prims),
            ..*n
        }));
        data.blas_prims.extend(flat.primitive_order.iter().map(|&i| tris[i as usize]));
        data.blas_roots.push(rebase(flat.root, nodes, prims));
        data.blas_depth = data.blas_depth.max(flat.depth);
    }
    let (records, boxes): (Vec<_>, Vec<_>) = scene
        .instances
        .iter()
        .enumerate()
        .filter(|(_, inst)| visible(inst))
        .map(|(n, inst)| {
            let [to_object0, to_object1, to_object2] = to_object_rows(&inst.transform);
            let [to_world0, to_world1, to_world2] = to_world_rows(&inst.transform);
            let record = layout::Instance {
                to_object0,
                to_object1,
                to_object2,
                to_world0,
                to_world1,
                to_world2,
                root: data.blas_roots[inst.mesh as usize],
                object: scene.object_id(ObjectRef::Instance(n)),
                material: inst.material,
                det_sign: if inst.transform.matrix3.determinant() < 0.0 { -1.0 } else { 1.0 },
            };
            let (lo, hi) = mesh_bounds[inst.mesh as usize];
            ((record, inst.mesh), world_bounds(&inst.transform, lo, hi))
        })
        .unzip();
    data.bounds = union_of(boxes.iter().copied()).expect("a visible instance");
    data.tlas = tree(&boxes, preset, backend);
    let ordered = in_leaf_order(&data.tlas, &records);
    data.records = ordered.iter().map(|(r, _)| *r).collect();
    data.record_mesh = ordered.iter().map(|(_, m)| *m).collect();
    data.build_time = start.elapsed();
    Some(data)
}

/// The BVH over `boxes` that the compute backend traverses; under the ray-query backend
/// the driver builds its own, so none is built: the records stay in scene order.
fn tree(boxes: &[([f32; 3], [f32; 3])], preset: BvhPreset, backend: crate::scene::Backend) -> FlatBvh {
    match backend {
        crate::scene::Backend::Compute => bvh::build(boxes, preset),
        crate::scene::Backend::RayQuery => FlatBvh {
            nodes: Vec::new(),
            root: layout::LEAF_BIT,
            depth: 0,
            primitive_order: (0..boxes.len() as u32).collect(),
            build_time: Duration::ZERO,
        },
    }
}

/// `items` in the order of `flat`'s leaves.
fn in_leaf_order<T: Copy>(flat: &FlatBvh, items: &[T]) -> Vec<T> {
    flat.primitive_order.iter().map(|&i| items[i as usize]).collect()
}

/// The box around `boxes` (None for none).
fn union_of(boxes: impl Iterator<Item = ([f32; 3], [f32; 3])>) -> Option<([f32; 3], [f32; 3])> {
    boxes.reduce(|(alo, ahi), (blo, bhi)| {
        (std::array::from_fn(|a| alo[a].min(blo[a])), std::array::from_fn(|a| ahi[a].max(bhi[a])))
    })
}

fn arr(v: Vec3) -> [f32; 3] {
    v.to_array()
}

impl SceneData {
    pub fn new(scene: &Scene, preset: BvhPreset) -> SceneData {
        let mut tris = Vec::with_capacity(scene.triangle_count());
        for (k, mesh) in scene.meshes.iter().enumerate() {
            let object = scene.object_id(ObjectRef::Mesh(k));
            for (prim, idx) in mesh.indices.iter().enumerate() {
                let [a, b, c] = idx.map(|i| arr(mesh.positions[i as usize]));
                tris.push(layout::Triangle { v0: a, prim: prim as u32, v1: b, object, v2: c, material: mesh.material });
            }
        }
        let tri_boxes = || -> Vec<_> {
            tris.iter()
                .map(|t| {
                    let (a, b, c) = (Vec3::from(t.v0), Vec3::from(t.v1), Vec3::from(t.v2));
                    (arr(a.min(b).min(c)), arr(a.max(b).max(c)))
                })
                .collect()
        };
        let backend = scene.settings.backend;
        // The ray-query backend has the driver's structures: no layout of ours applies.
        let cw =
            scene.settings.bvh_layout == crate::scene::BvhLayout::Cwbvh && backend == crate::scene::Backend::Compute;
        let triangles = (!tris.is_empty() && !cw).then(|| {
            let flat = tree(&tri_boxes(), preset, backend);
            let ordered = in_leaf_order(&flat, &tris);
            (flat, ordered)
        });
        let tri_cwbvh = (!tris.is_empty() && cw).then(|| {
            let flat = bvh::cwbvh::build(&tri_boxes(), preset);
            let ordered = flat.primitive_order.iter().map(|&i| tris[i as usize]).collect();
            (flat, ordered)
        });
        let spheres: Vec<layout::Sphere> = scene
            .spheres
            .iter()
            .enumerate()
            .map(|(i, s)| layout::Sphere {
                center: arr(s.center),
                radius: s.radius,
                object: scene.object_id(ObjectRef::Sphere(i)),
                material: s.material,
                ..Default::default()
            })
            .collect();
        let mut sphere_bounds = Vec::new();
        let spheres = (!spheres.is_empty()).then(|| {
            let boxes: Vec<_> = spheres
                .iter()
                .map(|s| {
                    // c -+ r rounded outwards: to nearest, a sphere below the f32 spacing
                    // at its centre (r 1e-7 at 1) could be cut off by its own box.
                    let (c, r) = (Vec3::from(s.center).as_dvec3(), s.radius as f64);
                    ((c - r).to_array().map(f32_below), (c + r).to_array().map(f32_above))
                })
                .collect();
            let flat = tree(&boxes, preset, backend);
            sphere_bounds = in_leaf_order(&flat, &boxes);
            let ordered = in_leaf_order(&flat, &spheres);
            (flat, ordered)
        });
        let planes = scene
            .planes
            .iter()
            .enumerate()
            .map(|(i, p)| layout::Plane {
                point: arr(p.point),
                object: scene.object_id(ObjectRef::Plane(i)),
                normal: arr(power_of_two_scaled(p.normal)),
                material: p.material,
            })
            .collect();
        let (shapes, shape_kinds, shape_bounds) = shape_data(scene, preset);
        SceneData {
            sphere_bounds,
            shape_bounds,
            backend,
            instances: instance_data(scene, preset),
            triangles,
            tri_cwbvh,
            spheres,
            planes,
            shapes,
            shape_kinds,
            csg_stack: scene.csgs.iter().map(|c| c.root.stack_depth()).max().unwrap_or(0),
            implicits: scene.implicits.iter().map(ImplicitSurface::from).collect(),
            materials: scene.materials.iter().map(gpu_material).collect(),
            lights: scene.lights.iter().map(gpu_light).collect(),
            shading: shading_features(scene),
            moller_trumbore: scene.settings.triangle_test == crate::scene::TriangleTest::MollerTrumbore,
            ray_origin: scene.settings.ray_origin,
            precision: scene.settings.precision,
            workgroup_size: scene.settings.workgroup_size,
            texels: scene.textures.iter().flat_map(|t| t.texels.iter().copied()).collect(),
            texture_infos: scene
                .textures
                .iter()
                .scan(0u32, |offset, t| {
                    let info = layout::TextureInfo { offset: *offset, width: t.width, height: t.height, pad0: 0 };
                    *offset += t.width * t.height;
                    Some(info)
                })
                .collect(),
            tri_uvs: scene
                .meshes
                .iter()
                .chain(&scene.instance_meshes)
                .filter(|m| !m.uvs.is_empty())
                .flat_map(|m| {
                    m.indices.iter().map(|i| {
                        let [a, b, c] = i.map(|v| m.uvs[v as usize]);
                        layout::TriangleUv { uv0: a, uv1: b, uv2: c }
                    })
                })
                .collect(),
            object_uv_base: object_uv_base(scene),
        }
    }

    pub fn features(&self) -> Features {
        Features {
            triangles: (self.triangles.as_ref().map(|(b, _)| b.shape()))
                .or(self.tri_cwbvh.as_ref().map(|(b, _)| b.shape())),
            tri_layout: if self.tri_cwbvh.is_some() { BvhLayout::Cwbvh } else { BvhLayout::Bvh2 },
            moller_trumbore: self.moller_trumbore,
            spheres: self.spheres.as_ref().map(|(b, _)| b.shape()),
            planes: self.planes.len() as u32,
            shapes: self.shapes.as_ref().map(|(b, _)| b.shape()),
            shape_kinds: self.shape_kinds,
            csg_stack: self.csg_stack,
            implicits: self.implicits.clone(),
            instances: self
                .instances
                .as_ref()
                .map(|i| InstanceShape { tlas: i.tlas.shape(), blas_depth: i.blas_depth }),
            lights: self.lights.len() as u32,
            ray_origin: self.ray_origin,
            f64: self.precision == crate::scene::Precision::F64,
            device_f64: false,    // a property of the device: GpuScene::upload sets it
            splits: Vec::new(),   // a property of the device too
            uniforms: Vec::new(), // and so is this
            while_while: [
                ("tri", self.triangles.as_ref().map(|(b, _)| b.nodes.len())),
                ("sphere", self.spheres.as_ref().map(|(b, _)| b.nodes.len())),
                ("shape", self.shapes.as_ref().map(|(b, _)| b.nodes.len())),
            ]
            .into_iter()
            .filter(|(_, nodes)| nodes.is_some_and(|n| n >= crate::shaders::WHILE_WHILE_NODES))
            .map(|(kind, _)| kind)
            .collect(),
            workgroup_size: self.workgroup_size,
            shading: self.shading.clone(),
            ray_query: self.backend == crate::scene::Backend::RayQuery,
            query_order: false, // the batch query sets it (host/query.rs)
        }
    }

    /// The box of every primitive but the planes (None when there is none): what rays
    /// are reordered by (`crate::reorder`).
    pub fn finite_bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let tris = self.triangles.iter().map(|(_, t)| t).chain(self.tri_cwbvh.iter().map(|(_, t)| t)).flatten();
        let tri_boxes = tris.map(|t| {
            let (a, b, c) = (Vec3::from(t.v0), Vec3::from(t.v1), Vec3::from(t.v2));
            (arr(a.min(b).min(c)), arr(a.max(b).max(c)))
        });
        union_of(
            tri_boxes
                .chain(self.sphere_bounds.iter().copied())
                .chain(self.shape_bounds.iter().copied())
                .chain(self.instances.iter().map(|i| i.bounds)),
        )
    }

    /// Time spent building BVHs.
    pub fn bvh_build_time(&self) -> Duration {
        self.triangles
            .iter()
            .map(|(b, _)| b.build_time)
            .chain(self.tri_cwbvh.iter().map(|(b, _)| b.build_time))
            .chain(self.spheres.iter().map(|(b, _)| b.build_time))
            .sum::<Duration>()
            + self.shapes.iter().map(|(b, _)| b.build_time).sum::<Duration>()
            + self.instances.as_ref().map_or(Duration::ZERO, |i| i.build_time)
    }
}

/// The GPU record of a scene shape, and its world-space bounding box: the eight corners
/// of its object-space box moved by M (in f64), padded outwards by 1e-5 of the box's
/// size so that rounding to f32 cannot cut into the shape.
pub fn shape_record(shape: &Shape, object: u32) -> (layout::Shape, ([f32; 3], [f32; 3])) {
    let (kind, m, param) = match shape.kind {
        ShapeKind::Sphere => (layout::SHAPE_SPHERE, shape.transform, 0.0),
        ShapeKind::Disk => (layout::SHAPE_DISK, shape.transform, 0.0),
        ShapeKind::Box => (layout::SHAPE_BOX, shape.transform, 0.0),
        ShapeKind::Cylinder => (layout::SHAPE_CYLINDER, shape.transform, 0.0),
        ShapeKind::Cone => (layout::SHAPE_CONE, shape.transform, 0.0),
        // The GPU's torus has major radius 1: the major radius becomes a uniform scale.
        ShapeKind::Torus { major_radius, minor_radius } => {
            let scale = DAffine3::from_scale(DVec3::splat(major_radius as f64));
            (layout::SHAPE_TORUS, shape.transform * scale, (minor_radius as f64 / major_radius as f64) as f32)
        }
    };
    let (lo, hi) = match shape.kind {
        ShapeKind::Torus { .. } => {
            let (big, small) = (1.0 + param as f64, param as f64);
            (DVec3::new(-big, -small, -big), DVec3::new(big, small, big))
        }
        kind => {
            let (lo, hi) = kind.bounds();
            (DVec3::from(lo), DVec3::from(hi))
        }
    };
    let (wlo, whi) = transformed_bounds(&m, lo, hi);
    let pad = (whi - wlo).max_element() * 1e-5 + wlo.abs().max(whi.abs()) * 1e-6;
    let bounds = ((wlo - pad).as_vec3().to_array(), (whi + pad).as_vec3().to_array());
    (placed_shape(&m, kind, object, shape.material, param), bounds)
}

/// The shapes' BVH and records (leaf records in leaf order, then CSG and blob trees), the
/// bit set of their kinds, and the leaf records' boxes.
type ShapeData = (Option<(FlatBvh, Vec<layout::Shape>)>, u32, Vec<([f32; 3], [f32; 3])>);

fn shape_data(scene: &Scene, preset: BvhPreset) -> ShapeData {
    if scene.shapes.is_empty() && scene.csgs.is_empty() && scene.blobs.is_empty() && scene.implicits.is_empty() {
        return (None, 0, Vec::new());
    }
    let (mut records, mut boxes): (Vec<_>, Vec<_>) =
        scene.shapes.iter().enumerate().map(|(i, s)| shape_record(s, scene.object_id(ObjectRef::Shape(i)))).unzip();
    // CSG objects: one leaf each; their trees go after the BVH's records (see layout::SHAPE_CSG).
    let mut trees = Vec::new();
    for (i, csg) in scene.csgs.iter().enumerate() {
        let object = scene.object_id(ObjectRef::Csg(i));
        let header = trees.len();
        trees.push(layout::Shape::default());
        let bounds = csg_nodes(&csg.root, &mut trees);
        trees[header].object = (trees.len() - header - 1) as u32; // node count
                                                                  // param: the tree's first record, made absolute below.
        let leaf =
            placed_shape(&DAffine3::IDENTITY, layout::SHAPE_CSG, object, csg.material, f32::from_bits(header as u32));
        records.push(leaf);
        boxes.push(bounds);
    }
    for (i, blob) in scene.blobs.iter().enumerate() {
        let (leaf, bounds) = blob_records(blob, scene.object_id(ObjectRef::Blob(i)), &mut trees);
        records.push(leaf);
        boxes.push(bounds);
    }
    // Implicit surfaces: one leaf each, param = the surface's index (its compiled functions).
    for (i, imp) in scene.implicits.iter().enumerate() {
        let object = scene.object_id(ObjectRef::Implicit(i));
        records.push(placed_shape(
            &imp.transform,
            layout::SHAPE_IMPLICIT,
            object,
            imp.material,
            f32::from_bits(i as u32),
        ));
        boxes.push(world_bounds(&imp.transform, imp.bounds.0.as_dvec3(), imp.bounds.1.as_dvec3()));
    }
    let kinds = records.iter().chain(&trees).filter(|r| r.kind < 16).fold(0, |k, r| k | (1 << r.kind));
    let backend = scene.settings.backend;
    let flat = tree(&boxes, preset, backend);
    let mut ordered = in_leaf_order(&flat, &records);
    let bounds = in_leaf_order(&flat, &boxes);
    let base = ordered.len() as u32;
    for r in &mut ordered {
        if r.kind == layout::SHAPE_CSG || r.kind == layout::SHAPE_BLOB {
            r.param = f32::from_bits(r.param.to_bits() + base);
        }
    }
    ordered.extend(trees);
    (Some((flat, ordered)), kinds, bounds)
}

/// A blob's BVH leaf (its header index relative to `out`, made absolute by the caller)
/// and world bounds; appends its header and balls to `out` (see layout::SHAPE_BLOB).
fn blob_records(blob: &Blob, object: u32, out: &mut Vec<layout::Shape>) -> (layout::Shape, ([f32; 3], [f32; 3])) {
    let header = out.len() as u32;
    out.push(layout::Shape {
        to_object0: [crate::scene::blob_lipschitz(&blob.balls) as f32, 0.0, 0.0, 0.0],
        object: blob.balls.len() as u32,
        param: blob.threshold,
        ..Default::default()
    });
    let (mut wlo, mut whi) = (DVec3::INFINITY, DVec3::NEG_INFINITY);
    for b in &blob.balls {
        out.push(layout::Shape {
            to_object0: [b.center.x, b.center.y, b.center.z, b.radius],
            to_object1: [b.weight, 0.0, 0.0, 0.0],
            ..Default::default()
        });
        // The ball's sphere of influence as a transformed unit sphere.
        let m = blob.transform
            * DAffine3::from_scale_rotation_translation(
                DVec3::splat(b.radius as f64),
                glam::DQuat::IDENTITY,
                b.center.as_dvec3(),
            );
        let (_, (lo, hi)) = shape_record(&Shape { kind: ShapeKind::Sphere, transform: m, material: 0 }, 0);
        wlo = wlo.min(Vec3::from(lo).as_dvec3());
        whi = whi.max(Vec3::from(hi).as_dvec3());
    }
    let leaf = placed_shape(&blob.transform, layout::SHAPE_BLOB, object, blob.material, f32::from_bits(header));
    (leaf, (wlo.as_vec3().to_array(), whi.as_vec3().to_array()))
}

/// Appends a CSG subtree's records in postfix order; returns its world bounds (a union's:
/// the union of its children's; an intersection's: their intersection; a difference's:
/// its left child's).
fn csg_nodes(node: &CsgNode, out: &mut Vec<layout::Shape>) -> ([f32; 3], [f32; 3]) {
    match node {
        CsgNode::Shape { kind, transform } => {
            let (record, bounds) = shape_record(&Shape { kind: *kind, transform: *transform, material: 0 }, 0);
            out.push(record);
            bounds
        }
        CsgNode::Op { op, left, right } => {
            let (a, b) = (csg_nodes(left, out), csg_nodes(right, out));
            let (lo, hi) = (Vec3::from(a.0), Vec3::from(a.1));
            let (kind, bounds) = match op {
                CsgOp::Union => (layout::CSG_UNION, (lo.min(b.0.into()), hi.max(b.1.into()))),
                CsgOp::Intersection => {
                    let (l, h) = (lo.max(b.0.into()), hi.min(b.1.into()));
                    (layout::CSG_INTERSECTION, (l.min(h), h)) // empty: a point (never hit)
                }
                CsgOp::Difference => (layout::CSG_DIFFERENCE, (lo, hi)),
            };
            out.push(layout::Shape { kind, ..Default::default() });
            (arr(bounds.0), arr(bounds.1))
        }
    }
}

/// The camera as the generate kernel reads it, for an image of `width` x `height`.
pub fn camera_params(scene: &Scene, width: u32, height: u32) -> layout::CameraParams {
    let c = &scene.camera;
    // In f64, where the lengths of any f32 vectors (eye 1e20 away, up 1e-30 long)
    // neither overflow nor underflow; the unit results are then exact enough in f32.
    let forward = (c.look_at.as_dvec3() - c.eye.as_dvec3()).normalize();
    let right = forward.cross(c.up.as_dvec3()).normalize();
    let (forward, right_dir, up_dir) = (forward.as_vec3(), right.as_vec3(), right.cross(forward).as_vec3());
    let half_h = (c.vfov_degrees.to_radians() * 0.5).tan();
    let half_w = half_h * width as f32 / height as f32;
    layout::CameraParams {
        eye: arr(c.eye),
        width,
        forward: arr(forward),
        height,
        right: arr(right_dir * half_w),
        jitter: c.jitter as u32,
        up: arr(up_dir * half_h),
        region_x: 0,
        region_y: 0,
        region_width: width,
        accum_stride: 0,
        pad0: 0,
    }
}

fn gpu_material(m: &crate::scene::Material) -> layout::Material {
    let mut flags = 0;
    if m.is_lit() {
        flags |= layout::MAT_LIT;
    }
    if m.mirror != Vec3::ZERO {
        flags |= layout::MAT_MIRROR;
    }
    if m.glass.is_some() {
        flags |= layout::MAT_GLASS;
    }
    match m.checker.as_ref().map(|c| c.space) {
        Some(TextureSpace::World) => flags |= layout::MAT_CHECKER_WORLD,
        Some(TextureSpace::Uv) => flags |= layout::MAT_CHECKER_UV,
        None => {}
    }
    layout::Material {
        albedo: arr(m.albedo),
        flags,
        specular: arr(m.specular),
        exponent: m.exponent,
        ambient: arr(m.ambient),
        ior: m.glass.as_ref().map_or(1.0, |g| g.ior),
        mirror: arr(m.mirror),
        checker_scale: m.checker.as_ref().map_or(1.0, |c| c.scale),
        absorption: arr(m.glass.as_ref().map_or(Vec3::ZERO, |g| g.absorption)),
        checker_color: arr(m.checker.as_ref().map_or(Vec3::ZERO, |c| c.color)),
        texture: m.texture.unwrap_or(layout::NO_TEXTURE),
        ..Default::default()
    }
}

fn gpu_light(l: &crate::scene::Light) -> layout::Light {
    let base = layout::Light { intensity: arr(l.intensity), cos_inner: 1.0, cos_outer: 1.0, ..Default::default() };
    match l.kind {
        LightKind::Point { position } => layout::Light { position: arr(position), kind: layout::LIGHT_POINT, ..base },
        LightKind::Directional { direction } => {
            layout::Light { direction: arr(direction), kind: layout::LIGHT_DIRECTIONAL, ..base }
        }
        LightKind::Spot { position, direction, inner_degrees, outer_degrees } => layout::Light {
            position: arr(position),
            direction: arr(direction),
            kind: layout::LIGHT_SPOT,
            cos_inner: inner_degrees.to_radians().cos(),
            cos_outer: outer_degrees.to_radians().cos(),
            ..base
        },
    }
}

fn shading_features(scene: &Scene) -> ShadingFeatures {
    let any = |f: fn(&crate::scene::Material) -> bool| scene.materials.iter().any(f);
    let (top, bottom, environment) = match scene.settings.background {
        Background::Constant(c) => (c, c, None),
        Background::Gradient { top, bottom } => (top, bottom, None),
        Background::Environment { texture, scale } => (Vec3::ZERO, Vec3::ZERO, Some((texture, scale))),
    };
    ShadingFeatures {
        lit: any(|m| m.is_lit()),
        phong: any(|m| m.specular != Vec3::ZERO),
        checker: any(|m| m.checker.is_some()),
        mirror: any(|m| m.mirror != Vec3::ZERO),
        glass: any(|m| m.glass.is_some()),
        background_top: arr(top),
        background_bottom: arr(bottom),
        ambient: arr(scene.settings.ambient),
        textures: !scene.textures.is_empty(),
        uvs: scene.meshes.iter().chain(&scene.instance_meshes).any(|m| !m.uvs.is_empty()),
        environment,
        transmit_shadows: scene.settings.glass_shadows == GlassShadows::Transmit
            && !scene.lights.is_empty()
            && scene.materials.iter().any(|m| m.glass.is_some()),
    }
}

/// Per object id, where its triangles' (u, v) start in `SceneData::tri_uvs` (meshes, then
/// the shared meshes of instances, each stored once). An instance that mirrors its mesh
/// (det M < 0) reports the barycentrics of the mesh baked with v1 and v2 swapped, so its
/// entry carries `layout::UV_SWAP_BIT` and the lookup swaps them back.
fn object_uv_base(scene: &Scene) -> Vec<u32> {
    let mut base = vec![layout::NO_TEXTURE; scene.object_count()];
    let mut next = 0u32;
    for (k, mesh) in scene.meshes.iter().enumerate() {
        if !mesh.uvs.is_empty() {
            base[scene.object_id(ObjectRef::Mesh(k)) as usize] = next;
            next += mesh.indices.len() as u32;
        }
    }
    let mut mesh_base = vec![layout::NO_TEXTURE; scene.instance_meshes.len()];
    for (k, mesh) in scene.instance_meshes.iter().enumerate() {
        if !mesh.uvs.is_empty() {
            mesh_base[k] = next;
            next += mesh.indices.len() as u32;
        }
    }
    for (n, inst) in scene.instances.iter().enumerate() {
        let b = mesh_base[inst.mesh as usize];
        if b != layout::NO_TEXTURE {
            let swap = if inst.transform.matrix3.determinant() < 0.0 { layout::UV_SWAP_BIT } else { 0 };
            base[scene.object_id(ObjectRef::Instance(n)) as usize] = b | swap;
        }
    }
    base
}
