//! glTF 2.0 scenes (`.gltf` with its buffers and images, or `.glb`), read through the
//! `gltf` crate and mapped to the Whitted model (format and mapping tables:
//! `docs/scene-format.md`, "glTF scenes").
//!
//! A glTF file is either the whole scene (`raywave render model.glb`: [`load`], which
//! also picks a camera and, without lights, adds a default rig) or a part of a TOML scene
//! (`[[gltf]]`: [`import`] adds its meshes, materials, textures and lights). Every mesh
//! primitive becomes a triangle mesh; a mesh placed by one node is baked into world space,
//! a mesh placed by several nodes is kept once in object space and drawn through
//! instances (the two-level BVH). Bad files are [`Error::Model`] errors that name the
//! file and the glTF object (mesh, primitive, accessor, buffer, image, node, camera).

use super::geometry::{point_in_range, transform_problem};
use super::shading::srgb_to_linear;
use super::{Camera, Glass, Instance, Light, LightKind, Material, Mesh, RenderSettings, Scene, Texture};
use crate::error::{Error, Result};
use glam::{DAffine3, DMat4, DVec3, Vec3};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Extensions whose meaning the loader maps; any other extension a file requires is an
/// error, any other it uses is named in a warning.
pub const MAPPED_EXTENSIONS: [&str; 3] = ["KHR_lights_punctual", "KHR_materials_transmission", "KHR_materials_ior"];

/// glTF photometric units to the scene's: 1 cd (point, spot) is 1 W/sr and 1 lux
/// (directional) is 1 W/m^2, the convention of glTF viewers that show lights at face
/// value (no 683 lm/W luminous efficacy, no exposure).
pub const CANDELA_TO_W_PER_SR: f32 = 1.0;
pub const LUX_TO_W_PER_M2: f32 = 1.0;

/// A material is a tinted mirror when metallic >= this and roughness <= `MIRROR_ROUGHNESS`.
pub const MIRROR_METALLIC: f32 = 0.9;
pub const MIRROR_ROUGHNESS: f32 = 0.25;

/// The image size of a glTF camera: this width, the height from its aspect ratio (4:3
/// when it has none), as a TOML `[camera]`'s default.
pub const DEFAULT_WIDTH: u32 = 640;

/// What reading a scene said besides the scene: warnings (each ignored property or
/// extension once) and the summary lines the renderer prints (camera and lights chosen).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Notes {
    pub warnings: Vec<String>,
    pub summary: Vec<String>,
}

impl Notes {
    pub(super) fn warn(&mut self, msg: impl Into<String>) {
        let msg = msg.into();
        if !self.warnings.contains(&msg) {
            self.warnings.push(msg);
        }
    }
}

/// How a glTF file read as the whole scene is viewed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GltfOptions {
    pub camera: Option<usize>, // index into the file's cameras (default: the first perspective one)
}

/// Reads a glTF file as a whole scene: its meshes, materials and lights, the chosen
/// camera (or a framing of the scene's bounds), and the default light rig when the file
/// has no lights.
pub fn load(path: &Path, options: &GltfOptions, notes: &mut Notes) -> Result<Scene> {
    let mut scene = Scene {
        camera: Camera {
            eye: Vec3::Z,
            look_at: Vec3::ZERO,
            up: Vec3::Y,
            vfov_degrees: 45.0,
            width: DEFAULT_WIDTH,
            height: DEFAULT_WIDTH * 3 / 4,
            jitter: true,
        },
        lights: Vec::new(),
        materials: Vec::new(),
        spheres: Vec::new(),
        planes: Vec::new(),
        meshes: Vec::new(),
        textures: Vec::new(),
        shapes: Vec::new(),
        csgs: Vec::new(),
        blobs: Vec::new(),
        instance_meshes: Vec::new(),
        instances: Vec::new(),
        implicits: Vec::new(),
        settings: RenderSettings::default(),
        camera_keys: Vec::new(),
    };
    let placed = import(&mut scene, path, &DAffine3::IDENTITY, None, notes)?;
    let fail = |msg: String| Error::Model { path: path.to_path_buf(), msg };
    let name = |i: usize, n: Option<&str>| match n {
        Some(n) => format!("camera {i} \"{n}\""),
        None => format!("camera {i}"),
    };
    let chosen = match options.camera {
        Some(i) => {
            if i >= placed.camera_count {
                let msg = format!("--camera {i}: the file has {} camera(s) (numbered from 0)", placed.camera_count);
                return Err(fail(msg));
            }
            match placed.cameras.iter().find(|c| c.index == i) {
                Some(c) if c.vfov_degrees.is_none() => {
                    let msg = format!(
                        "{} is orthographic: raywave's camera is a pinhole (perspective) camera; choose a \
                         perspective camera with --camera",
                        name(i, c.name.as_deref())
                    );
                    return Err(fail(msg));
                }
                Some(c) => Some(c),
                None => return Err(fail(format!("{}: no node of the scene places it", name(i, None)))),
            }
        }
        None => {
            if placed.cameras.iter().any(|c| c.vfov_degrees.is_none()) {
                notes.warn("orthographic cameras are not supported (raywave's camera is a pinhole camera): skipped");
            }
            placed.cameras.iter().filter(|c| c.vfov_degrees.is_some()).min_by_key(|c| c.index)
        }
    };
    let (lo, hi) = scene_bounds(&scene);
    match chosen {
        Some(c) => {
            let (width, height) = match c.aspect_ratio {
                Some(a) if a > 0.0 => (DEFAULT_WIDTH, ((DEFAULT_WIDTH as f32 / a).round() as u32).max(1)),
                _ => (DEFAULT_WIDTH, DEFAULT_WIDTH * 3 / 4),
            };
            let vfov = c.vfov_degrees.expect("perspective");
            if !(vfov > 0.0 && vfov < 180.0) {
                let msg = format!("{}: yfov must be in (0, 180) degrees, got {vfov}", name(c.index, c.name.as_deref()));
                return Err(fail(msg));
            }
            let placed_well = c.eye.is_finite()
                && (c.eye + c.forward).is_finite()
                && c.eye + c.forward != c.eye
                && c.forward.cross(c.up).length() > 1e-5;
            if !placed_well {
                let msg =
                    format!("{}: its node's transform leaves no view direction", name(c.index, c.name.as_deref()));
                return Err(fail(msg));
            }
            scene.camera = Camera {
                eye: c.eye,
                look_at: c.eye + c.forward,
                up: c.up,
                vfov_degrees: vfov,
                width,
                height,
                jitter: true,
            };
            notes.summary.push(format!("camera: glTF {}", name(c.index, c.name.as_deref())));
        }
        None => {
            scene.camera = framing(lo, hi);
            let centre = (lo + hi) * 0.5;
            notes.summary.push(format!(
                "camera: none in the file, a default framing of the scene's bounds (looking along -z at \
                 [{:.3}, {:.3}, {:.3}], 45 degrees)",
                centre.x, centre.y, centre.z
            ));
        }
    }
    if scene.lights.is_empty() {
        scene.lights = default_rig(&scene.camera);
        notes.summary.push(
            "lights: none in the file, the default rig (a directional key light from the camera's upper left, \
             a weaker fill from its right)"
                .into(),
        );
    } else {
        notes.summary.push(format!("lights: {} KHR_lights_punctual light(s)", scene.lights.len()));
    }
    Ok(scene)
}

/// The world bounds of the scene's meshes and instances (the unit cube when it has none).
fn scene_bounds(scene: &Scene) -> (Vec3, Vec3) {
    let mut lo = Vec3::INFINITY;
    let mut hi = Vec3::NEG_INFINITY;
    for mesh in &scene.meshes {
        for p in &mesh.positions {
            lo = lo.min(*p);
            hi = hi.max(*p);
        }
    }
    for instance in &scene.instances {
        let mesh = &scene.instance_meshes[instance.mesh as usize];
        for p in &mesh.positions {
            let w = instance.transform.transform_point3(p.as_dvec3()).as_vec3();
            lo = lo.min(w);
            hi = hi.max(w);
        }
    }
    if lo.cmple(hi).all() {
        (lo, hi)
    } else {
        (Vec3::splat(-1.0), Vec3::ONE)
    }
}

/// The default view: from +z, looking along -z at the bounds' centre, far enough that
/// the bounding sphere fits the 45-degree vertical field of view.
pub fn framing(lo: Vec3, hi: Vec3) -> Camera {
    let centre = (lo + hi) * 0.5;
    let radius = ((hi - lo).length() * 0.5).max(1e-3);
    let distance = radius / (22.5f32.to_radians()).sin() * 1.05;
    Camera {
        eye: centre + Vec3::Z * distance,
        look_at: centre,
        up: Vec3::Y,
        vfov_degrees: 45.0,
        width: DEFAULT_WIDTH,
        height: DEFAULT_WIDTH * 3 / 4,
        jitter: true,
    }
}

/// The lights of a glTF scene that has none: a directional key light from the camera's
/// upper left (irradiance 2.5 W/m^2) and a fill from its right (0.8 W/m^2), both from the
/// camera's side, so whatever the camera sees is lit.
pub fn default_rig(camera: &Camera) -> Vec<Light> {
    let forward = (camera.look_at - camera.eye).normalize();
    let right = forward.cross(camera.up).normalize();
    let up = right.cross(forward);
    let key_from = (-right + up - forward).normalize();
    let fill_from = (right + 0.3 * up - forward).normalize();
    vec![
        Light { kind: LightKind::Directional { direction: -key_from }, intensity: Vec3::splat(2.5) },
        Light { kind: LightKind::Directional { direction: -fill_from }, intensity: Vec3::splat(0.8) },
    ]
}

/// A camera placed by a node, in world space.
#[derive(Clone, Debug)]
pub(super) struct PlacedCamera {
    index: usize,
    name: Option<String>,
    eye: Vec3,
    forward: Vec3,
    up: Vec3,
    vfov_degrees: Option<f32>, // None: orthographic
    aspect_ratio: Option<f32>,
}

/// What [`import`] found besides what it added to the scene.
pub(super) struct Placed {
    pub cameras: Vec<PlacedCamera>,
    pub camera_count: usize,
}

/// The file's buffers, loaded.
struct Buffers(Vec<Vec<u8>>);

/// Adds the default scene of the glTF file at `path` to `scene`, placed by `transform`:
/// meshes (baked, or instanced when a mesh is placed by several nodes), materials
/// (`material` overrides them all), textures and lights.
pub(super) fn import(
    scene: &mut Scene,
    path: &Path,
    transform: &DAffine3,
    material: Option<u32>,
    notes: &mut Notes,
) -> Result<Placed> {
    let fail = |msg: String| Error::Model { path: path.to_path_buf(), msg };
    let bytes = crate::files::read_input(path, "glTF file")?;
    let raw = gltf::Gltf::from_slice_without_validation(&bytes).map_err(|e| fail(format!("cannot read glTF: {e}")))?;
    for ext in raw.extensions_required() {
        if !MAPPED_EXTENSIONS.contains(&ext) {
            let what = match ext {
                "KHR_draco_mesh_compression" => " (Draco-compressed meshes)",
                "EXT_meshopt_compression" | "KHR_meshopt_compression" => " (meshopt-compressed buffers)",
                "KHR_mesh_quantization" => " (quantized vertex attributes)",
                "KHR_texture_basisu" => " (Basis Universal textures)",
                _ => "",
            };
            return Err(fail(format!(
                "the file requires extension {ext}{what}, which raywave does not support (it maps {})",
                MAPPED_EXTENSIONS.join(", ")
            )));
        }
    }
    for ext in raw.extensions_used() {
        if !MAPPED_EXTENSIONS.contains(&ext) {
            notes.warn(format!("{}: extension {ext} ignored", path.display()));
        }
    }
    let blob = raw.blob;
    let mut json = raw.document.into_json();
    // glTF 2.0 requires POSITION accessors to carry min and max, which the loader does not
    // use (it bounds the data it reads): files from exporters that omit them are read, with
    // a warning, rather than refused by the crate's validation.
    let positions = gltf::json::validation::Checked::Valid(gltf::json::mesh::Semantic::Positions);
    let unbounded: Vec<usize> = json
        .meshes
        .iter()
        .flat_map(|m| &m.primitives)
        .filter_map(|p| p.attributes.get(&positions).map(|a| a.value()))
        .filter(|&a| json.accessors.get(a).is_some_and(|a| a.min.is_none() || a.max.is_none()))
        .collect();
    for &a in &unbounded {
        let accessor = &mut json.accessors[a];
        let zero = || gltf::json::Value::from(vec![0.0; 3]);
        accessor.min = accessor.min.take().or_else(|| Some(zero()));
        accessor.max = accessor.max.take().or_else(|| Some(zero()));
    }
    if !unbounded.is_empty() {
        notes.warn(format!("{}: POSITION accessors without min/max (required by glTF 2.0) accepted", path.display()));
    }
    let document = gltf::Document::from_json(json).map_err(|e| fail(format!("cannot read glTF: {e}")))?;
    let buffers = load_buffers(&document, blob, path)?;
    // Accessors are read through the gltf crate, which can overflow on lengths no valid
    // file has; that is a bad file, reported like any other.
    let imported = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        Importer {
            path,
            document: &document,
            buffers: &buffers,
            scene: &mut *scene,
            notes: &mut *notes,
            material_override: material,
            materials: HashMap::new(),
            textures: HashMap::new(),
            instance_meshes: HashMap::new(),
        }
        .run(transform)
    }));
    match imported {
        Ok(result) => result,
        Err(_) => Err(fail("cannot read glTF: a malformed accessor or buffer view".into())),
    }
}

/// Percent-decoding of a relative URI (glTF writes file names URI-encoded).
fn uri_path(uri: &str) -> String {
    let bytes = uri.as_bytes();
    let hex = |b: u8| (b as char).to_digit(16);
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            if let (Some(h), Some(l)) = (hex(bytes[i + 1]), hex(bytes[i + 2])) {
                out.push((h * 16 + l) as u8);
                i += 3;
                continue;
            }
        }
        out.push(bytes[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// The bytes a URI names: a `data:` URI (base64) or a file relative to the glTF file.
fn read_uri(uri: &str, path: &Path, what: &str) -> std::result::Result<Vec<u8>, String> {
    use base64::Engine as _;
    if let Some(rest) = uri.strip_prefix("data:") {
        let Some((_, payload)) = rest.split_once(";base64,") else {
            return Err("a data: URI that is not base64 is not supported".into());
        };
        return base64::engine::general_purpose::STANDARD
            .decode(payload)
            .map_err(|e| format!("bad base64 in its data: URI: {e}"));
    }
    if uri.contains("://") {
        return Err(format!(
            "URI \"{uri}\" is not a relative file (only files beside the glTF and data: URIs are read)"
        ));
    }
    let file = path.parent().unwrap_or(Path::new("")).join(uri_path(uri));
    crate::files::read_input(&file, what).map_err(|e| match e {
        Error::Io { error, .. } => format!("cannot read {}: {error}", file.display()),
        other => other.to_string(),
    })
}

fn load_buffers(document: &gltf::Document, blob: Option<Vec<u8>>, path: &Path) -> Result<Buffers> {
    let mut blob = blob;
    let mut out = Vec::new();
    for buffer in document.buffers() {
        let name = object_name("buffer", buffer.index(), buffer.name());
        let fail = |msg: String| Error::Model { path: path.to_path_buf(), msg: format!("{name}: {msg}") };
        let data = match buffer.source() {
            gltf::buffer::Source::Bin => match blob.take() {
                Some(b) => b,
                None => return Err(fail("refers to the binary chunk of a .glb, and there is none".into())),
            },
            gltf::buffer::Source::Uri(uri) => read_uri(uri, path, "glTF buffer").map_err(fail)?,
        };
        if data.len() < buffer.length() {
            return Err(fail(format!("has {} bytes, its byteLength says {}", data.len(), buffer.length())));
        }
        out.push(data);
    }
    Ok(Buffers(out))
}

/// "mesh 2 \"Cube\"", or "mesh 2" for an object without a name.
fn object_name(kind: &str, index: usize, name: Option<&str>) -> String {
    match name {
        Some(n) => format!("{kind} {index} \"{n}\""),
        None => format!("{kind} {index}"),
    }
}

struct Importer<'a> {
    path: &'a Path,
    document: &'a gltf::Document,
    buffers: &'a Buffers,
    scene: &'a mut Scene,
    notes: &'a mut Notes,
    material_override: Option<u32>,
    materials: HashMap<Option<usize>, u32>, // glTF material (None: the default) -> Scene::materials
    textures: HashMap<usize, u32>,          // glTF texture -> Scene::textures
    instance_meshes: HashMap<(usize, usize), u32>, // (mesh, primitive) -> Scene::instance_meshes
}

/// One primitive's triangles, read and checked, in the mesh's object space.
struct Triangles {
    positions: Vec<Vec3>,
    indices: Vec<[u32; 3]>,
    uvs: Vec<[f32; 2]>,
    material: u32,
}

impl Importer<'_> {
    fn fail(&self, msg: String) -> Error {
        Error::Model { path: self.path.to_path_buf(), msg }
    }

    fn warn(&mut self, msg: String) {
        let msg = format!("{}: {msg}", self.path.display());
        self.notes.warn(msg);
    }

    fn run(mut self, transform: &DAffine3) -> Result<Placed> {
        let document = self.document;
        if document.animations().next().is_some() {
            self.warn("animations ignored (the scene is rendered at rest)".into());
        }
        if document.skins().next().is_some() {
            self.warn("skins ignored (skinned meshes are rendered in their bind pose)".into());
        }
        let Some(gltf_scene) = document.default_scene().or_else(|| document.scenes().next()) else {
            return Err(self.fail("the file has no scene to render".into()));
        };
        // Every node of the scene with its world transform, in depth-first order.
        let mut placed = Vec::new();
        let mut stack: Vec<(gltf::Node, DAffine3, usize)> =
            gltf_scene.nodes().map(|n| (n, *transform, 0)).collect::<Vec<_>>();
        stack.reverse();
        let node_count = document.nodes().count();
        while let Some((node, parent, depth)) = stack.pop() {
            let name = object_name("node", node.index(), node.name());
            if depth > node_count {
                return Err(self.fail(format!("{name} is its own ancestor (the node hierarchy has a cycle)")));
            }
            let local = DMat4::from_cols_array_2d(&node.transform().matrix().map(|c| c.map(f64::from)));
            if local.row(3) != glam::DVec4::new(0.0, 0.0, 0.0, 1.0) || !local.is_finite() {
                return Err(self.fail(format!("{name}: its matrix is not an affine transform")));
            }
            let world = parent * DAffine3::from_mat4(local);
            placed.push((node.clone(), world));
            let children: Vec<_> = node.children().collect();
            for child in children.into_iter().rev() {
                stack.push((child, world, depth + 1));
            }
        }
        // How many nodes place each mesh: once is baked into world space, more are instances.
        let mut uses = HashMap::new();
        for (node, _) in &placed {
            if let Some(mesh) = node.mesh() {
                *uses.entry(mesh.index()).or_insert(0usize) += 1;
            }
        }
        let mut cameras = Vec::new();
        for (node, world) in &placed {
            let name = object_name("node", node.index(), node.name());
            if node.skin().is_some() || node.weights().is_some() {
                self.warn(format!("{name}: skin and morph weights ignored"));
            }
            if let Some(mesh) = node.mesh() {
                if let Some(problem) = transform_problem(world) {
                    self.warn(format!("{name}: {problem}: its mesh is not drawn"));
                } else {
                    self.mesh(&mesh, world, uses[&mesh.index()] > 1)?;
                }
            }
            if let Some(camera) = node.camera() {
                cameras.push(self.camera(&camera, world));
            }
            if let Some(light) = node.light() {
                let light = self.light(&light, world)?;
                self.scene.lights.push(light);
            }
        }
        Ok(Placed { cameras, camera_count: document.cameras().count() })
    }

    fn camera(&mut self, camera: &gltf::Camera, world: &DAffine3) -> PlacedCamera {
        let eye = world.transform_point3(DVec3::ZERO).as_vec3();
        let forward = world.transform_vector3(-DVec3::Z).normalize_or_zero().as_vec3();
        let up = world.transform_vector3(DVec3::Y).normalize_or_zero().as_vec3();
        let (vfov_degrees, aspect_ratio) = match camera.projection() {
            gltf::camera::Projection::Perspective(p) => {
                if p.zfar().is_some() || p.znear() > 0.0 {
                    self.warn("camera clipping planes (znear, zfar) ignored".into());
                }
                (Some(p.yfov().to_degrees()), p.aspect_ratio())
            }
            gltf::camera::Projection::Orthographic(_) => (None, None),
        };
        PlacedCamera {
            index: camera.index(),
            name: camera.name().map(String::from),
            eye,
            forward,
            up,
            vfov_degrees,
            aspect_ratio,
        }
    }

    fn light(&mut self, light: &gltf::khr_lights_punctual::Light, world: &DAffine3) -> Result<Light> {
        use gltf::khr_lights_punctual::Kind;
        let name = object_name("light", light.index(), light.name());
        let colour = Vec3::from(light.color());
        let intensity = light.intensity();
        if !(colour.is_finite() && colour.min_element() >= 0.0 && intensity.is_finite() && intensity >= 0.0) {
            return Err(self.fail(format!("{name}: colour and intensity must be finite and >= 0")));
        }
        if light.range().is_some() {
            self.warn(format!("{name}: range ignored (lights fall off with the inverse square, without cut-off)"));
        }
        let position = world.transform_point3(DVec3::ZERO).as_vec3();
        let direction = world.transform_vector3(-DVec3::Z).normalize_or_zero().as_vec3();
        if !position.is_finite() || direction == Vec3::ZERO || !direction.is_finite() {
            return Err(self.fail(format!("{name}: its node's transform leaves no position or direction")));
        }
        Ok(match light.kind() {
            Kind::Point => {
                Light { kind: LightKind::Point { position }, intensity: colour * intensity * CANDELA_TO_W_PER_SR }
            }
            Kind::Directional => {
                Light { kind: LightKind::Directional { direction }, intensity: colour * intensity * LUX_TO_W_PER_M2 }
            }
            Kind::Spot { inner_cone_angle, outer_cone_angle } => {
                let (inner, outer) = (inner_cone_angle.to_degrees(), outer_cone_angle.to_degrees());
                if !((0.0..=90.0).contains(&inner) && outer > 0.0 && outer <= 90.0 && inner <= outer) {
                    let msg = format!(
                        "{name}: cone angles must satisfy 0 <= inner <= outer <= pi/2, outer > 0 (got inner {}, outer {})",
                        inner_cone_angle, outer_cone_angle
                    );
                    return Err(self.fail(msg));
                }
                Light {
                    kind: LightKind::Spot { position, direction, inner_degrees: inner, outer_degrees: outer },
                    intensity: colour * intensity * CANDELA_TO_W_PER_SR,
                }
            }
        })
    }

    /// Adds each primitive of `mesh` placed by `world`: baked, or (shared) an instance.
    fn mesh(&mut self, mesh: &gltf::Mesh, world: &DAffine3, shared: bool) -> Result<()> {
        let mesh_name = object_name("mesh", mesh.index(), mesh.name());
        let file_name =
            self.path.file_name().map_or_else(|| self.path.display().to_string(), |n| n.to_string_lossy().into_owned());
        for primitive in mesh.primitives() {
            let what = format!("{mesh_name} primitive {}", primitive.index());
            if shared {
                let key = (mesh.index(), primitive.index());
                let (k, material) = match self.instance_meshes.get(&key) {
                    Some(&k) => (k, self.scene.instance_meshes[k as usize].material),
                    None => {
                        let Some(t) = self.triangles(&primitive, &what)? else { continue };
                        let k = self.scene.instance_meshes.len() as u32;
                        let mut m = Mesh::new(&format!("{file_name}: {what}"), t.positions, t.indices, t.material);
                        m.uvs = t.uvs;
                        self.scene.instance_meshes.push(m);
                        self.instance_meshes.insert(key, k);
                        (k, t.material)
                    }
                };
                let mesh = &self.scene.instance_meshes[k as usize];
                let out_of_range = mesh.positions.iter().any(|p| point_in_range(world, *p).is_none());
                if out_of_range {
                    return Err(self.fail(format!("{what}: placed outside the range of 32-bit floats")));
                }
                self.scene.instances.push(Instance { mesh: k, transform: *world, material });
            } else {
                let Some(t) = self.triangles(&primitive, &what)? else { continue };
                let mut positions = Vec::with_capacity(t.positions.len());
                for p in &t.positions {
                    match point_in_range(world, *p) {
                        Some(w) => positions.push(w),
                        None => return Err(self.fail(format!("{what}: placed outside the range of 32-bit floats"))),
                    }
                }
                let mut indices = t.indices;
                if world.matrix3.determinant() < 0.0 {
                    for tri in &mut indices {
                        tri.swap(1, 2); // a mirroring node keeps the front side in front
                    }
                }
                let mut m = Mesh::new(&format!("{file_name}: {what}"), positions, indices, t.material);
                m.uvs = t.uvs;
                self.scene.meshes.push(m);
            }
        }
        Ok(())
    }

    /// Checks that an accessor can be read as `expected` data: elements of that shape,
    /// at least one, lying inside its buffer view and buffer.
    fn check_accessor(
        &self,
        accessor: &gltf::Accessor,
        role: &str,
        what: &str,
        types: &[gltf::accessor::DataType],
        dims: gltf::accessor::Dimensions,
    ) -> Result<()> {
        let name = format!("{what}: accessor {} ({role})", accessor.index());
        if !types.contains(&accessor.data_type()) || accessor.dimensions() != dims {
            let msg = format!(
                "{name} holds {:?} {:?}, expected {:?} of {:?}",
                accessor.dimensions(),
                accessor.data_type(),
                dims,
                types
            );
            return Err(self.fail(msg));
        }
        if accessor.count() == 0 {
            return Err(self.fail(format!("{name} is empty")));
        }
        if accessor.sparse().is_some() {
            return Ok(()); // the reader checks its parts' ranges
        }
        let Some(view) = accessor.view() else { return Err(self.fail(format!("{name} has no buffer view"))) };
        let element = accessor.size();
        let stride = view.stride().unwrap_or(element);
        let end = accessor.offset() as u64 + stride as u64 * (accessor.count() as u64 - 1) + element as u64;
        if stride < element || end > view.length() as u64 {
            let msg =
                format!("{name} ends at byte {end} of buffer view {}, which has {} bytes", view.index(), view.length());
            return Err(self.fail(msg));
        }
        let buffer = &self.buffers.0[view.buffer().index()];
        if view.offset() as u64 + view.length() as u64 > buffer.len() as u64 {
            let msg = format!("{name}: buffer view {} lies outside buffer {}", view.index(), view.buffer().index());
            return Err(self.fail(msg));
        }
        Ok(())
    }

    /// The primitive's triangles, or None (with a warning) for points and lines.
    fn triangles(&mut self, primitive: &gltf::Primitive, what: &str) -> Result<Option<Triangles>> {
        use gltf::accessor::{DataType, Dimensions};
        use gltf::mesh::Mode;
        let mode = primitive.mode();
        if matches!(mode, Mode::Points | Mode::Lines | Mode::LineLoop | Mode::LineStrip) {
            self.warn(format!("{what}: {mode:?} primitives ignored (only triangles are drawn)"));
            return Ok(None);
        }
        let buffers = self.buffers;
        let reader = primitive.reader(|b| buffers.0.get(b.index()).map(|v| v.as_slice()));
        let Some(accessor) = primitive.get(&gltf::Semantic::Positions) else {
            return Err(self.fail(format!("{what} has no POSITION attribute")));
        };
        self.check_accessor(&accessor, "POSITION", what, &[DataType::F32], Dimensions::Vec3)?;
        let positions: Vec<Vec3> = match reader.read_positions() {
            Some(p) => p.map(Vec3::from).collect(),
            None => return Err(self.fail(format!("{what}: accessor {} (POSITION) cannot be read", accessor.index()))),
        };
        if let Some(bad) = positions.iter().position(|p| !p.is_finite()) {
            let msg =
                format!("{what}: accessor {} (POSITION) has a non-finite value at vertex {bad}", accessor.index());
            return Err(self.fail(msg));
        }
        if primitive.get(&gltf::Semantic::Normals).is_some() {
            self.warn("vertex normals (NORMAL) ignored: triangles are shaded with their geometric normal".into());
        }
        if primitive.get(&gltf::Semantic::Colors(0)).is_some() {
            self.warn("vertex colours (COLOR_0) ignored".into());
        }
        if primitive.morph_targets().next().is_some() {
            self.warn(format!("{what}: morph targets ignored"));
        }
        let count = positions.len();
        let flat: Vec<u32> = match primitive.indices() {
            Some(accessor) => {
                let types = [DataType::U8, DataType::U16, DataType::U32];
                self.check_accessor(&accessor, "indices", what, &types, Dimensions::Scalar)?;
                let Some(read) = reader.read_indices() else {
                    return Err(self.fail(format!("{what}: accessor {} (indices) cannot be read", accessor.index())));
                };
                let flat: Vec<u32> = read.into_u32().collect();
                if let Some(&bad) = flat.iter().find(|&&i| i as usize >= count) {
                    let msg = format!(
                        "{what}: accessor {} (indices) has index {bad}, out of range: there are {count} vertices",
                        accessor.index()
                    );
                    return Err(self.fail(msg));
                }
                flat
            }
            None => (0..count as u32).collect(),
        };
        let indices: Vec<[u32; 3]> =
            match mode {
                Mode::TriangleStrip => (2..flat.len())
                    .map(|i| {
                        if i % 2 == 0 {
                            [flat[i - 2], flat[i - 1], flat[i]]
                        } else {
                            [flat[i - 1], flat[i - 2], flat[i]]
                        }
                    })
                    .collect(),
                Mode::TriangleFan => (2..flat.len()).map(|i| [flat[0], flat[i - 1], flat[i]]).collect(),
                _ => {
                    if !flat.len().is_multiple_of(3) {
                        let msg = format!("{what}: {} indices is not a whole number of triangles", flat.len());
                        return Err(self.fail(msg));
                    }
                    flat.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect()
                }
            };
        if indices.is_empty() {
            return Err(self.fail(format!("{what} has no triangles")));
        }
        let (material, uv_set) = match self.material_override {
            Some(m) => (m, self.scene.materials[m as usize].texture.map(|_| 0)),
            None => self.material(&primitive.material())?,
        };
        let uvs = match uv_set {
            None => Vec::new(),
            Some(set) => {
                let Some(accessor) = primitive.get(&gltf::Semantic::TexCoords(set)) else {
                    return Err(
                        self.fail(format!("{what}: its material's texture uses TEXCOORD_{set}, which it lacks"))
                    );
                };
                let types = [DataType::F32, DataType::U8, DataType::U16];
                let role = format!("TEXCOORD_{set}");
                self.check_accessor(&accessor, &role, what, &types, Dimensions::Vec2)?;
                let Some(read) = reader.read_tex_coords(set) else {
                    return Err(self.fail(format!("{what}: accessor {} ({role}) cannot be read", accessor.index())));
                };
                // glTF's (0, 0) is the image's top left, the scene format's its bottom left.
                let uvs: Vec<[f32; 2]> = read.into_f32().map(|[u, v]| [u, 1.0 - v]).collect();
                if uvs.len() != count {
                    let msg = format!(
                        "{what}: accessor {} ({role}) has {} elements for {count} vertices",
                        accessor.index(),
                        uvs.len()
                    );
                    return Err(self.fail(msg));
                }
                if let Some(bad) = uvs.iter().position(|c| !c.iter().all(|x| x.is_finite())) {
                    let msg = format!(
                        "{what}: accessor {} ({role}) has a non-finite value at vertex {bad}",
                        accessor.index()
                    );
                    return Err(self.fail(msg));
                }
                uvs
            }
        };
        Ok(Some(Triangles { positions, indices, uvs, material }))
    }

    /// The scene material of a glTF material (made once), and the UV set its texture reads.
    fn material(&mut self, material: &gltf::Material) -> Result<(u32, Option<u32>)> {
        let key = material.index();
        let name = match key {
            Some(i) => object_name("material", i, material.name()),
            None => "the default material".into(),
        };
        let pbr = material.pbr_metallic_roughness();
        let uv_set = pbr.base_color_texture().map(|t| t.tex_coord());
        if let Some(&m) = self.materials.get(&key) {
            let textured = self.scene.materials[m as usize].texture.is_some();
            return Ok((m, uv_set.filter(|_| textured)));
        }
        let [r, g, b, a] = pbr.base_color_factor();
        let base = Vec3::new(r, g, b).clamp(Vec3::ZERO, Vec3::ONE);
        let (metallic, roughness) = (pbr.metallic_factor().clamp(0.0, 1.0), pbr.roughness_factor().clamp(0.0, 1.0));
        let file_name = self.path.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        let mut m = Material::diffuse(&format!("{file_name}: {name}"), Vec3::ZERO);
        let transmission = material.transmission().map_or(0.0, |t| t.transmission_factor());
        let mut ignored = Vec::new();
        let mut texture_used = false;
        if transmission > 0.0 {
            m.glass = Some(Glass { ior: material.ior().unwrap_or(1.5).max(1e-3), absorption: Vec3::ZERO });
            if transmission < 1.0 {
                ignored.push(format!("transmission factor {transmission} (rendered as clear glass)"));
            }
            if base != Vec3::ONE || pbr.base_color_texture().is_some() {
                ignored.push("the base colour of a transmissive material".into());
            }
        } else if metallic >= MIRROR_METALLIC && roughness <= MIRROR_ROUGHNESS {
            m.mirror = base;
            if pbr.base_color_texture().is_some() {
                ignored.push("baseColorTexture on a mirror (it is tinted by baseColorFactor only)".into());
            }
        } else {
            m.albedo = base;
            if roughness < 1.0 {
                // Phong: the Fresnel reflectance at normal incidence (4% for a dielectric,
                // the base colour for a metal) as ks, the exponent of Beckmann's alpha =
                // roughness^2 (n = 2 / alpha^2 - 2, Walter et al. 2007), at most 10^4.
                m.specular = Vec3::splat(0.04).lerp(base, metallic);
                let alpha = (roughness * roughness).max(1e-2);
                m.exponent = (2.0 / (alpha * alpha) - 2.0).clamp(1.0, 1e4);
            }
            texture_used = pbr.base_color_texture().is_some();
        }
        if material.ior().is_some() && m.glass.is_none() {
            ignored.push("KHR_materials_ior without transmission".into());
        }
        if a < 1.0 || material.alpha_mode() != gltf::material::AlphaMode::Opaque {
            ignored.push(format!("alpha (alphaMode {:?}, base alpha {a}; surfaces are opaque)", material.alpha_mode()));
        }
        if pbr.metallic_roughness_texture().is_some() {
            ignored.push("metallicRoughnessTexture".into());
        }
        if material.normal_texture().is_some() {
            ignored.push("normalTexture".into());
        }
        if material.occlusion_texture().is_some() {
            ignored.push("occlusionTexture".into());
        }
        if material.emissive_texture().is_some() || material.emissive_factor() != [0.0; 3] {
            ignored.push("emission (emissiveFactor, emissiveTexture)".into());
        }
        if material.transmission().is_some_and(|t| t.transmission_texture().is_some()) {
            ignored.push("transmissionTexture".into());
        }
        for what in ignored {
            self.warn(format!("{name}: {what} ignored"));
        }
        if texture_used {
            let info = pbr.base_color_texture().expect("checked");
            m.texture = Some(self.texture(&info.texture())?);
        }
        let index = self.scene.materials.len() as u32;
        let textured = m.texture.is_some();
        self.scene.materials.push(m);
        self.materials.insert(key, index);
        Ok((index, uv_set.filter(|_| textured)))
    }

    /// The scene texture of a glTF texture (its image decoded once, sRGB to linear).
    fn texture(&mut self, texture: &gltf::Texture) -> Result<u32> {
        if let Some(&t) = self.textures.get(&texture.index()) {
            return Ok(t);
        }
        let sampler = texture.sampler();
        let sampler_name = match sampler.index() {
            Some(i) => object_name("sampler", i, sampler.name()),
            None => "the default sampler".into(),
        };
        use gltf::texture::{MagFilter, WrappingMode};
        if sampler.wrap_s() != WrappingMode::Repeat || sampler.wrap_t() != WrappingMode::Repeat {
            let (s, t) = (sampler.wrap_s(), sampler.wrap_t());
            self.warn(format!("{sampler_name}: wrap modes {s:?}/{t:?} ignored (textures repeat)"));
        }
        if sampler.mag_filter() == Some(MagFilter::Nearest) {
            self.warn(format!("{sampler_name}: nearest filtering ignored (textures are filtered bilinearly)"));
        }
        let image = texture.source();
        let name = object_name("image", image.index(), image.name());
        let bytes = match image.source() {
            gltf::image::Source::View { view, .. } => {
                let buffer = &self.buffers.0[view.buffer().index()];
                match buffer.get(view.offset()..view.offset() + view.length()) {
                    Some(b) => b.to_vec(),
                    None => {
                        return Err(self.fail(format!("{name}: buffer view {} lies outside its buffer", view.index())))
                    }
                }
            }
            gltf::image::Source::Uri { uri, .. } => {
                read_uri(uri, self.path, "glTF image").map_err(|e| self.fail(format!("{name}: {e}")))?
            }
        };
        let decoded = image::load_from_memory(&bytes)
            .map_err(|e| self.fail(format!("{name}: cannot decode: {e} (PNG and JPEG are supported)")))?;
        let (width, height) = (decoded.width(), decoded.height());
        let texels: Vec<[f32; 4]> = decoded
            .to_rgba32f()
            .pixels()
            .map(|p| [srgb_to_linear(p[0]), srgb_to_linear(p[1]), srgb_to_linear(p[2]), p[3]])
            .collect();
        let index = self.scene.textures.len() as u32;
        let path = PathBuf::from(format!("{}#{name}", self.path.display()));
        self.scene.textures.push(Texture { path, width, height, texels });
        self.textures.insert(texture.index(), index);
        Ok(index)
    }
}
