//! The TOML scene file (format: `docs/scene-format.md`): parsing, validation and
//! conversion to [`Scene`].
//!
//! The text is first deserialised into `*Table` structs that mirror the file's layout and
//! keep the byte span of every value they may later complain about (`toml::Spanned`);
//! conversion then validates each value and reports problems as [`Error::Scene`] located
//! at the offending value. The building blocks every table shares (numbers, vectors,
//! spans turned into line:col) are in `syntax`; the tables of each part of the file are in
//! `geometry`, `csg`, `implicit` and `shading`; this file assembles them.

use super::geometry;
use super::shading::{light, materials, render_settings, LightTable, MaterialTable, RenderTable, TextureSet};
use super::syntax::{number, vec3, Number, Source, Vector};
use super::{
    Camera, CameraKey, Glass, GltfOptions, Instance, Material, Mesh, Notes, Plane, RenderSettings, Scene, Sphere,
};
use crate::error::Result;
use glam::Vec3;
use serde::Deserialize;
use std::path::{Path, PathBuf};
use toml::Spanned;

/// Reads and parses the scene file at `path` (TOML, or a glTF file `.gltf` / `.glb` read
/// as the whole scene); relative mesh paths are resolved against the file's directory.
/// Warnings are dropped: [`load_scene_with_notes`] returns them.
pub fn load_scene(path: &Path) -> Result<Scene> {
    load_scene_with_notes(path, &GltfOptions::default()).map(|(scene, _)| scene)
}

/// The triangles of a mesh file in world space, as one mesh of material 0: an OBJ or PLY
/// file, or a glTF file's scene (every mesh, and every instance transformed). For
/// `raywave bench rays --mesh`; errors name the file.
pub fn load_mesh_file(path: &Path) -> Result<Mesh> {
    let name = path.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    if is_gltf(path) {
        let scene = super::gltf::load(path, &GltfOptions::default(), &mut Notes::default())?;
        let mut out = Mesh::new(&name, Vec::new(), Vec::new(), 0);
        let placed = scene
            .meshes
            .iter()
            .map(|m| (m, None))
            .chain(scene.instances.iter().map(|i| (&scene.instance_meshes[i.mesh as usize], Some(&i.transform))));
        for (mesh, transform) in placed {
            let base = out.positions.len() as u32;
            let flip = transform.is_some_and(|m| m.matrix3.determinant() < 0.0);
            out.positions.extend(mesh.positions.iter().map(|p| match transform {
                Some(m) => m.transform_point3(p.as_dvec3()).as_vec3(),
                None => *p,
            }));
            out.indices.extend(mesh.indices.iter().map(|t| {
                let [a, b, c] = t.map(|i| i + base);
                if flip {
                    [a, c, b]
                } else {
                    [a, b, c]
                }
            }));
        }
        return Ok(out);
    }
    let source = Source { text: "", path };
    let table = MeshTable { file: Spanned::new(0..0, name), material: None, transform: None };
    match obj_meshes(&table, Some(0), &source, None) {
        Ok(mut meshes) => Ok(meshes.remove(0)),
        Err(crate::error::Error::Scene { msg, .. }) => {
            Err(crate::error::Error::Model { path: path.to_path_buf(), msg })
        }
        Err(other) => Err(other),
    }
}

/// Whether `path` names a glTF file (by its extension).
pub fn is_gltf(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("gltf") || e.eq_ignore_ascii_case("glb"))
}

/// [`load_scene`], with the warnings and summary lines of reading it; `options` choose a
/// glTF file's camera (an error for a TOML scene, whose `[camera]` is the camera).
pub fn load_scene_with_notes(path: &Path, options: &GltfOptions) -> Result<(Scene, Notes)> {
    let mut notes = Notes::default();
    if is_gltf(path) {
        let scene = super::gltf::load(path, options, &mut notes)?;
        return Ok((scene, notes));
    }
    if let Some(n) = options.camera {
        let msg = format!("--camera {n} chooses a glTF file's camera; {} is a TOML scene", path.display());
        return Err(crate::error::Error::Invalid(msg));
    }
    let text = String::from_utf8(crate::files::read_input(path, "scene file")?).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let text = String::from_utf8_lossy(e.as_bytes());
        Source { text: &text, path }.error(at..at, "the scene file is not valid UTF-8 text")
    })?;
    let source = Source { text: &text, path };
    let file: SceneFile = toml::from_str(&text).map_err(|e| source.toml_error(&e))?;
    let scene = file.into_scene(&source, &mut notes)?;
    Ok((scene, notes))
}

/// Parses scene text `src`. `path` names the file in error messages, and its parent
/// directory is the base for relative mesh paths.
pub fn parse_scene(src: &str, path: &Path) -> Result<Scene> {
    let source = Source { text: src, path };
    let file: SceneFile = toml::from_str(src).map_err(|e| source.toml_error(&e))?;
    file.into_scene(&source, &mut Notes::default())
}

/// The whole file. Arrays of tables keep file order within each kind.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    camera: Spanned<CameraTable>,
    render: Option<RenderTable>,
    #[serde(default)]
    material: Vec<MaterialTable>,
    #[serde(default)]
    light: Vec<LightTable>,
    #[serde(default)]
    sphere: Vec<SphereTable>,
    #[serde(default)]
    plane: Vec<PlaneTable>,
    #[serde(default)]
    triangles: Vec<TrianglesTable>,
    #[serde(default)]
    mesh: Vec<MeshTable>,
    #[serde(default)]
    instance: Vec<MeshTable>, // `[[instance]]`: the same keys, the mesh kept in object space
    #[serde(default)]
    disk: Vec<geometry::ShapeTable>,
    #[serde(default, rename = "box")]
    boxes: Vec<geometry::BoxTable>,
    #[serde(default)]
    cylinder: Vec<geometry::ShapeTable>,
    #[serde(default)]
    cone: Vec<geometry::ShapeTable>,
    #[serde(default)]
    torus: Vec<geometry::TorusTable>,
    #[serde(default)]
    csg: Vec<Spanned<super::csg::CsgTable>>,
    #[serde(default)]
    blob: Vec<super::csg::BlobTable>,
    #[serde(default)]
    implicit: Vec<super::implicit::ImplicitTable>,
    #[serde(default)]
    gltf: Vec<GltfTable>,
    #[serde(default)]
    camera_key: Vec<CameraKeyTable>,
}

/// `[[camera_key]]`: a key of the camera path `render --frames` follows.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraKeyTable {
    frame: Spanned<u32>,
    eye: Vector,
    look_at: Vector,
    fov: Option<Number>, // default: [camera]'s
}

/// `[[gltf]]`: a glTF file's scene (meshes, materials, textures, lights; not its cameras).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GltfTable {
    file: Spanned<String>,                      // .gltf or .glb, relative to the scene file's directory
    material: Option<Spanned<String>>,          // replaces every material of the file
    transform: Option<geometry::TransformList>, // applied after the file's node transforms
}

/// `[camera]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraTable {
    eye: Vector,
    look_at: Vector,
    up: Option<Vector>,           // default [0, 1, 0]
    fov: Number,                  // vertical field of view, degrees
    width: Option<Spanned<u32>>,  // pixels, default 640
    height: Option<Spanned<u32>>, // pixels, default 480
    jitter: Option<bool>,         // default true
}

/// `[[sphere]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SphereTable {
    center: Vector,
    radius: Number,
    material: Spanned<String>,
    transform: Option<geometry::TransformList>, // makes it an analytic shape (an ellipsoid in general)
}

/// `[[plane]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlaneTable {
    point: Vector,
    normal: Vector, // any non-zero length
    material: Spanned<String>,
    transform: Option<geometry::TransformList>, // baked into point and normal
}

/// `[[triangles]]`: inline triangle data.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TrianglesTable {
    vertices: Spanned<Vec<Vector>>,
    indices: Option<Spanned<Vec<[Spanned<u32>; 3]>>>, // default: consecutive triples
    material: Spanned<String>,
    transform: Option<geometry::TransformList>, // baked into the vertices
}

/// `[[mesh]]`: an OBJ or PLY file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MeshTable {
    file: Spanned<String>,                      // relative to the scene file's directory
    material: Option<Spanned<String>>,          // [[mesh]] of an OBJ file: absent, its MTL materials
    transform: Option<geometry::TransformList>, // baked into the vertices
}

impl SceneFile {
    fn into_scene(self, source: &Source, notes: &mut Notes) -> Result<Scene> {
        let camera = camera(&self.camera, source)?;
        let camera_keys = camera_keys(&self.camera_key, &camera, source)?;
        let mut textures = TextureSet::default();
        let settings = match &self.render {
            Some(render) => render_settings(render, source, &mut textures)?,
            None => RenderSettings::default(),
        };
        let (mut materials, by_name) = materials(&self.material, source, &mut textures)?;
        let lights = self.light.iter().map(|table| light(table, source)).collect::<Result<_>>()?;
        // A sphere with a transform is an analytic shape (the unit sphere placed by
        // transform * translate(center) * scale(radius)), listed first among the shapes.
        let (mut spheres, mut shapes) = (Vec::new(), Vec::new());
        for sphere in &self.sphere {
            let radius = number(&sphere.radius);
            if radius <= 0.0 {
                let msg = format!("radius must be > 0, got {radius}");
                return Err(source.error(sphere.radius.span(), msg));
            }
            let sphere_value =
                Sphere { center: vec3(&sphere.center), radius, material: by_name.resolve(&sphere.material, source)? };
            match &sphere.transform {
                None => spheres.push(sphere_value),
                Some(list) => shapes.push(geometry::transformed_sphere(&sphere_value, list, source)?),
            }
        }
        let planes = self
            .plane
            .iter()
            .map(|plane| {
                // Normalised in f64, where no f32 vector's length overflows or underflows.
                let Some(normal) = vec3(&plane.normal).as_dvec3().try_normalize() else {
                    return Err(source.error(plane.normal.span(), "normal must be non-zero"));
                };
                let normal = normal.as_vec3();
                let plane_value =
                    Plane { point: vec3(&plane.point), normal, material: by_name.resolve(&plane.material, source)? };
                geometry::transformed_plane(plane_value, &plane.transform, source)
            })
            .collect::<Result<_>>()?;
        // Inline triangles first, then OBJ meshes, each in file order (TOML does not
        // keep the relative order of differently named arrays of tables).
        let mut meshes = Vec::with_capacity(self.triangles.len() + self.mesh.len());
        for triangles in &self.triangles {
            let material = by_name.resolve(&triangles.material, source)?;
            let mesh = inline_mesh(triangles, material, source)?;
            meshes.push(geometry::transformed_mesh(mesh, &triangles.transform, source)?);
        }
        for mesh in &self.mesh {
            let material = mesh.material.as_ref().map(|m| by_name.resolve(m, source)).transpose()?;
            let mut sink = MtlSink { materials: &mut materials, textures: &mut textures, notes: &mut *notes };
            for loaded in obj_meshes(mesh, material, source, Some(&mut sink))? {
                meshes.push(geometry::transformed_mesh(loaded, &mesh.transform, source)?);
            }
        }
        let tables = geometry::ShapeTables {
            disk: &self.disk,
            boxes: &self.boxes,
            cylinder: &self.cylinder,
            cone: &self.cone,
            torus: &self.torus,
        };
        shapes.extend(geometry::shapes(&tables, source, &|name| by_name.resolve(name, source))?);
        let csgs = super::csg::csgs(&self.csg, source, &|name| by_name.resolve(name, source))?;
        let blobs = super::csg::blobs(&self.blob, source, &|name| by_name.resolve(name, source))?;
        let implicits = super::implicit::implicits(&self.implicit, source, &|name| by_name.resolve(name, source))?;
        // Instances: each distinct OBJ file is read once and kept in object space.
        let (mut instance_meshes, mut instances) = (Vec::<Mesh>::new(), Vec::new());
        for table in &self.instance {
            let Some(material) = &table.material else {
                return Err(source
                    .error(table.file.span(), "an [[instance]] needs `material` (MTL materials apply to [[mesh]])"));
            };
            let material = by_name.resolve(material, source)?;
            let path = source.base_dir().join(table.file.get_ref());
            let key = std::fs::canonicalize(&path).unwrap_or(path);
            let mesh = match instance_meshes.iter().position(|m| m.source.as_deref() == Some(key.as_path())) {
                Some(k) => k,
                None => {
                    let mut loaded = obj_mesh(table, material, source)?;
                    loaded.source = Some(key);
                    instance_meshes.push(loaded);
                    instance_meshes.len() - 1
                }
            };
            let transform = geometry::transform(table.transform.as_ref(), source)?;
            let (lo, hi) = instance_meshes[mesh]
                .positions
                .iter()
                .fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
            let corners = (0..8).map(|c| Vec3::select(glam::BVec3::new(c & 1 != 0, c & 2 != 0, c & 4 != 0), hi, lo));
            if corners.into_iter().any(|c| geometry::point_in_range(&transform, c).is_none()) {
                let at = table.transform.as_ref().map_or(table.file.span(), |t| t.span());
                return Err(source.error(at, "the transformed mesh is outside the range of 32-bit floats"));
            }
            instances.push(Instance { mesh: mesh as u32, transform, material });
        }
        let textures = textures.into_vec();
        let mut scene = Scene {
            camera,
            lights,
            materials,
            spheres,
            planes,
            meshes,
            shapes,
            csgs,
            blobs,
            textures,
            instance_meshes,
            instances,
            implicits,
            settings,
            camera_keys,
        };
        for table in &self.gltf {
            let material = table.material.as_ref().map(|m| by_name.resolve(m, source)).transpose()?;
            let transform = geometry::transform(table.transform.as_ref(), source)?;
            let path = source.base_dir().join(table.file.get_ref());
            let placed = super::gltf::import(&mut scene, &path, &transform, material, notes).map_err(|e| {
                let msg = match e {
                    crate::error::Error::Io { path, error } => {
                        format!("cannot read glTF file {}: {error}", path.display())
                    }
                    other => other.to_string(),
                };
                source.error(table.file.span(), msg)
            })?;
            if !placed.cameras.is_empty() {
                notes.warn(format!("{}: its cameras ignored (the scene's [camera] is the camera)", path.display()));
            }
        }
        Ok(scene)
    }
}

/// The camera path's keys, in increasing frame order, each a valid camera.
fn camera_keys(tables: &[CameraKeyTable], camera: &Camera, source: &Source) -> Result<Vec<CameraKey>> {
    let mut keys: Vec<CameraKey> = Vec::with_capacity(tables.len());
    for t in tables {
        let frame = *t.frame.get_ref();
        if let Some(before) = keys.last() {
            if frame <= before.frame {
                let msg = format!(
                    "camera keys must be in increasing frame order: frame {frame} after frame {}",
                    before.frame
                );
                return Err(source.error(t.frame.span(), msg));
            }
        }
        let (eye, look_at) = (vec3(&t.eye), vec3(&t.look_at));
        let Some(view) = (look_at.as_dvec3() - eye.as_dvec3()).try_normalize() else {
            return Err(source.error(t.look_at.span(), "look_at must differ from eye (the view direction is zero)"));
        };
        if view.cross(camera.up.as_dvec3().normalize()).length() < 1e-5 {
            return Err(
                source.error(t.look_at.span(), "the view direction (look_at - eye) is parallel to [camera]'s up")
            );
        }
        let vfov_degrees = match &t.fov {
            Some(f) => {
                let fov = number(f);
                if !(fov > 0.0 && fov < 180.0) {
                    return Err(source.error(f.span(), format!("fov must be in (0, 180) degrees, got {fov}")));
                }
                fov
            }
            None => camera.vfov_degrees,
        };
        keys.push(CameraKey { frame, eye, look_at, vfov_degrees });
    }
    Ok(keys)
}

fn camera(table: &Spanned<CameraTable>, source: &Source) -> Result<Camera> {
    let camera = table.get_ref();
    let eye = vec3(&camera.eye);
    let look_at = vec3(&camera.look_at);
    // Directions in f64, where the difference, length and normalisation of any f32 vectors
    // neither overflow nor underflow (so the tests are relative to their magnitude): eye
    // and look_at differ exactly when their f64 difference is non-zero.
    let Some(view) = (look_at.as_dvec3() - eye.as_dvec3()).try_normalize() else {
        let msg = "look_at must differ from eye (the view direction is zero)";
        return Err(source.error(camera.look_at.span(), msg));
    };
    let (up, up_span) = match &camera.up {
        Some(up) => (vec3(up), up.span()),
        None => (Vec3::Y, table.span()),
    };
    let Some(up_unit) = up.as_dvec3().try_normalize() else {
        return Err(source.error(up_span, "up must be non-zero"));
    };
    // sin of the angle between up and the view direction.
    if view.cross(up_unit).length() < 1e-5 {
        let msg = "up is parallel to the view direction (look_at - eye)";
        return Err(source.error(up_span, msg));
    }
    let fov = number(&camera.fov);
    if !(fov > 0.0 && fov < 180.0) {
        let msg = format!("fov must be in (0, 180) degrees, got {fov}");
        return Err(source.error(camera.fov.span(), msg));
    }
    let size = |value: &Option<Spanned<u32>>, key: &str, default: u32| match value {
        Some(v) if *v.get_ref() == 0 => Err(source.error(v.span(), format!("{key} must be at least 1 pixel"))),
        Some(v) => Ok(*v.get_ref()),
        None => Ok(default),
    };
    Ok(Camera {
        eye,
        look_at,
        up,
        vfov_degrees: fov,
        width: size(&camera.width, "width", 640)?,
        height: size(&camera.height, "height", 480)?,
        jitter: camera.jitter.unwrap_or(true),
    })
}

fn inline_mesh(table: &TrianglesTable, material: u32, source: &Source) -> Result<Mesh> {
    let positions: Vec<Vec3> = table.vertices.get_ref().iter().map(vec3).collect();
    let indices = match &table.indices {
        Some(indices) => {
            let mut triangles = Vec::with_capacity(indices.get_ref().len());
            for triangle in indices.get_ref() {
                let mut resolved = [0; 3];
                for (slot, index) in resolved.iter_mut().zip(triangle) {
                    if *index.get_ref() as usize >= positions.len() {
                        let msg = format!(
                            "index {} is out of range: there are {} vertices",
                            index.get_ref(),
                            positions.len()
                        );
                        return Err(source.error(index.span(), msg));
                    }
                    *slot = *index.get_ref();
                }
                triangles.push(resolved);
            }
            if triangles.is_empty() {
                let msg = "indices must list at least one triangle";
                return Err(source.error(indices.span(), msg));
            }
            triangles
        }
        None => {
            if !positions.len().is_multiple_of(3) {
                let msg = format!(
                    "vertex count {} is not a multiple of 3 (without indices, each three \
                     vertices form a triangle)",
                    positions.len()
                );
                return Err(source.error(table.vertices.span(), msg));
            }
            if positions.is_empty() {
                let msg = "vertices must list at least one triangle";
                return Err(source.error(table.vertices.span(), msg));
            }
            let count =
                u32::try_from(positions.len()).map_err(|_| source.error(table.vertices.span(), "too many vertices"))?;
            (0..count / 3).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect()
        }
    };
    Ok(Mesh::new("triangles", positions, indices, material))
}

fn obj_mesh(table: &MeshTable, material: u32, source: &Source) -> Result<Mesh> {
    let mut meshes = obj_meshes(table, Some(material), source, None)?;
    Ok(meshes.remove(0))
}

/// Where an OBJ file's MTL materials go: the scene's materials and textures, and the
/// warnings for what they say that the Whitted model has no place for.
struct MtlSink<'a> {
    materials: &'a mut Vec<Material>,
    textures: &'a mut TextureSet,
    notes: &'a mut Notes,
}

/// The meshes of an OBJ or PLY file: one with `material`, or (an OBJ without `material`,
/// given `mtl`) one per material of its MTL files, in order of first use.
fn obj_meshes(
    table: &MeshTable,
    material: Option<u32>,
    source: &Source,
    mtl: Option<&mut MtlSink>,
) -> Result<Vec<Mesh>> {
    let at = table.file.span();
    let path: PathBuf = source.base_dir().join(table.file.get_ref());
    let fail = |what: String| source.error(at.clone(), what);
    let bytes = source.read(at.clone(), table.file.get_ref(), "mesh file")?;
    let name =
        path.file_name().map_or_else(|| table.file.get_ref().clone(), |name| name.to_string_lossy().into_owned());
    if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("ply")) {
        let Some(material) = material else {
            return Err(fail(format!("PLY file {} has no materials: give `material`", path.display())));
        };
        let ply = super::ply::read_ply(&bytes).map_err(|e| fail(format!("PLY file {}: {e}", path.display())))?;
        let mesh =
            Mesh { name, positions: ply.positions, indices: ply.indices, material, source: Some(path), uvs: ply.uvs };
        return Ok(vec![mesh]);
    }
    // Triangulated, one index per vertex, points and lines dropped. Materials (mtllib)
    // are read only when the scene gives none. tobj can overflow an index
    // computation on some malformed face lines (e.g. "f 1/-5 2/-5 3/-5" with one texture
    // coordinate), which panics in debug builds; that is a bad file, not a bug of ours,
    // so it is reported like any other parse failure.
    let obj_dir = path.parent().unwrap_or(Path::new("")).to_path_buf();
    let mtl_problem = std::sync::Mutex::new(None::<String>);
    let parsed = std::panic::catch_unwind(|| {
        tobj::load_obj_buf(&mut &bytes[..], &tobj::GPU_LOAD_OPTIONS, |mtl_path| {
            if material.is_some() {
                return Err(tobj::LoadError::OpenFileFailed);
            }
            let file = obj_dir.join(mtl_path);
            match crate::files::read_input(&file, "MTL file") {
                Ok(text) => tobj::load_mtl_buf(&mut &text[..]).inspect_err(|e| {
                    *mtl_problem.lock().expect("no panic holds it") =
                        Some(format!("cannot parse MTL file {}: {e}", file.display()));
                }),
                Err(e) => {
                    let why = match e {
                        crate::error::Error::Io { error, .. } => {
                            format!("cannot read MTL file {}: {error}", file.display())
                        }
                        other => other.to_string(),
                    };
                    *mtl_problem.lock().expect("no panic holds it") = Some(why);
                    Err(tobj::LoadError::OpenFileFailed)
                }
            }
        })
    });
    let (models, obj_materials) = match parsed {
        Ok(Ok((models, materials))) => (models, materials),
        Ok(Err(e)) => return Err(fail(format!("cannot parse OBJ file {}: {e}", path.display()))),
        Err(_) => return Err(fail(format!("cannot parse OBJ file {}", path.display()))),
    };
    if let Some(material) = material {
        let all: Vec<&tobj::Model> = models.iter().collect();
        return Ok(vec![models_mesh(&all, name, &path, material, &fail)?]);
    }
    let mtl = mtl.expect("an OBJ without `material` is read with an MTL sink");
    if let Some(problem) = mtl_problem.into_inner().expect("no panic holds it") {
        return Err(fail(problem));
    }
    let obj_materials = obj_materials.unwrap_or_default();
    if obj_materials.is_empty() {
        let msg = format!("OBJ file {} names no MTL materials (mtllib, usemtl): give `material`", path.display());
        return Err(fail(msg));
    }
    // One mesh per material, in order of first use; faces without one get a grey default.
    let mut order: Vec<Option<usize>> = Vec::new();
    for model in &models {
        if !order.contains(&model.mesh.material_id) {
            order.push(model.mesh.material_id);
        }
    }
    let mut meshes = Vec::new();
    for id in order {
        let group: Vec<&tobj::Model> = models.iter().filter(|m| m.mesh.material_id == id).collect();
        let (label, index) = match id.and_then(|i| obj_materials.get(i)) {
            Some(m) => (m.name.clone(), mtl_material(m, &name, &obj_dir, at.clone(), source, mtl)?),
            None => {
                mtl.notes.warn(format!("{}: faces without a material are grey Lambert", path.display()));
                mtl.materials.push(Material::diffuse(&format!("{name}: (no material)"), Vec3::splat(0.5)));
                ("(no material)".into(), mtl.materials.len() as u32 - 1)
            }
        };
        meshes.push(models_mesh(&group, format!("{name}: {label}"), &path, index, &fail)?);
    }
    Ok(meshes)
}

/// An MTL material in the Whitted model (docs/scene-format.md, "OBJ materials"): Kd the
/// albedo (map_Kd its texture), Ka the ambient, Ks and Ns the Phong terms, and a dissolve
/// d < 1 (or illum 4, 6, 7, 9) glass of index Ni (1.5 without one). Returns its index.
fn mtl_material(
    m: &tobj::Material,
    obj_name: &str,
    dir: &Path,
    at: std::ops::Range<usize>,
    source: &Source,
    sink: &mut MtlSink,
) -> Result<u32> {
    let label = format!("{obj_name}: MTL material \"{}\"", m.name);
    let bad = |key: &str| source.error(at.clone(), format!("{label}: {key} must be finite and >= 0"));
    let colour = |v: Option<[f32; 3]>, key: &str| -> Result<Option<Vec3>> {
        match v.map(Vec3::from) {
            Some(c) if !(c.is_finite() && c.min_element() >= 0.0) => Err(bad(key)),
            other => Ok(other),
        }
    };
    let (kd, ka, ks) = (colour(m.diffuse, "Kd")?, colour(m.ambient, "Ka")?, colour(m.specular, "Ks")?);
    let mut out = Material::diffuse(&format!("{obj_name}: {}", m.name), kd.unwrap_or(Vec3::ZERO).min(Vec3::ONE));
    out.ambient = ka.unwrap_or(Vec3::ZERO);
    let dissolve = m.dissolve.unwrap_or(1.0);
    let refracts = matches!(m.illumination_model, Some(4 | 6 | 7 | 9));
    if dissolve < 1.0 || refracts {
        let ior = match m.optical_density {
            Some(n) if n.is_finite() && n > 0.0 => n,
            Some(_) => return Err(bad("Ni")),
            None => 1.5,
        };
        out.albedo = Vec3::ZERO;
        out.ambient = Vec3::ZERO;
        out.glass = Some(Glass { ior, absorption: Vec3::ZERO });
        if kd.is_some() || ks.is_some() {
            sink.notes.warn(format!("{label}: Kd and Ks of a transparent (glass) material ignored"));
        }
    } else {
        if let Some(ks) = ks {
            out.specular = ks;
            out.exponent = match m.shininess {
                Some(n) if n.is_finite() && n >= 0.0 => n,
                Some(_) => return Err(bad("Ns")),
                None => out.exponent,
            };
        }
        if let Some(map) = &m.diffuse_texture {
            out.texture = Some(sink.textures.load_path(&dir.join(map), at.clone(), source)?);
            if kd.is_none() {
                out.albedo = Vec3::ONE;
            }
        }
    }
    let ignored = [
        ("map_Ka", m.ambient_texture.is_some()),
        ("map_Ks", m.specular_texture.is_some()),
        ("map_Bump / norm", m.normal_texture.is_some()),
        ("map_Ns", m.shininess_texture.is_some()),
        ("map_d", m.dissolve_texture.is_some()),
    ];
    for (key, present) in ignored {
        if present {
            sink.notes.warn(format!("{label}: {key} ignored"));
        }
    }
    let mut unknown: Vec<&String> = m.unknown_param.keys().collect();
    unknown.sort();
    for key in unknown {
        sink.notes.warn(format!("{label}: {key} ignored"));
    }
    sink.materials.push(out);
    Ok(sink.materials.len() as u32 - 1)
}

/// The models' triangles concatenated into one mesh.
fn models_mesh(
    models: &[&tobj::Model],
    name: String,
    path: &Path,
    material: u32,
    fail: &dyn Fn(String) -> crate::error::Error,
) -> Result<Mesh> {
    let mut positions = Vec::new();
    let mut indices = Vec::new();
    // Texture coordinates are kept when every model of the file has them.
    let textured = models.iter().all(|m| m.mesh.texcoords.len() == m.mesh.positions.len() / 3 * 2);
    let mut uvs = Vec::new();
    for model in models {
        let mesh = &model.mesh;
        let base = u32::try_from(positions.len())
            .map_err(|_| fail(format!("OBJ file {} has too many vertices", path.display())))?;
        let count = mesh.positions.len() / 3;
        positions.extend(mesh.positions.chunks_exact(3).map(|p| Vec3::new(p[0], p[1], p[2])));
        if textured {
            uvs.extend(mesh.texcoords.chunks_exact(2).map(|t| [t[0], t[1]]));
        }
        for triangle in mesh.indices.chunks_exact(3) {
            if triangle.iter().any(|&i| i as usize >= count) {
                let msg = format!("OBJ file {} has a face with a missing vertex", path.display());
                return Err(fail(msg));
            }
            indices.push([base + triangle[0], base + triangle[1], base + triangle[2]]);
        }
    }
    if !positions.iter().all(|p| p.is_finite()) {
        let msg = format!("OBJ file {} has a non-finite vertex position", path.display());
        return Err(fail(msg));
    }
    if indices.is_empty() {
        return Err(fail(format!("OBJ file {} contains no triangles", path.display())));
    }
    if !uvs.iter().flatten().all(|c| c.is_finite()) {
        return Err(fail(format!("OBJ file {} has a non-finite texture coordinate", path.display())));
    }
    Ok(Mesh { name, positions, indices, material, source: Some(path.to_path_buf()), uvs })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::Error;

    const CAMERA: &str = "[camera]\neye = [0, 1, 5]\nlook_at = [0, 0, 0]\nfov = 45\n";

    fn scene_path() -> PathBuf {
        PathBuf::from("/scenes/test.toml")
    }

    fn parse(src: &str) -> Result<Scene> {
        parse_scene(src, &scene_path())
    }

    /// The (line, column, message) of the error `src` must produce.
    fn error(src: &str) -> (usize, usize, String) {
        match parse(src) {
            Err(Error::Scene { path, line, col, msg }) => {
                assert_eq!(path, scene_path());
                (line, col, msg)
            }
            other => panic!("expected a scene error, got {other:?}"),
        }
    }

    /// `CAMERA` plus a material "a" (lines 1-7), then `rest` from line 8.
    fn with_material(rest: &str) -> String {
        format!("{CAMERA}[[material]]\nname = \"a\"\nalbedo = [0.5, 0.5, 0.5]\n{rest}")
    }

    /// Asserts that `src` fails with `expected`, written "line:col: message".
    fn assert_error(src: &str, expected: &str) {
        let (line, col, msg) = error(src);
        assert_eq!(format!("{line}:{col}: {msg}"), expected, "source:\n{src}");
    }

    /// A fresh directory for files a test writes.
    fn scratch_dir(test: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("raywave-scene-{}-{test}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    fn scenes_dir() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
    }

    #[test]
    fn parses_a_complete_scene_with_defaults() {
        let src = r#"
[camera]
eye = [0, 1, 5]
look_at = [0, 0, 0]
fov = 45

[[material]]
name = "red"
albedo = [1, 0, 0]

[[material]]
name = "floor"
albedo = [0.5, 0.5, 0.5]

[[light]]
position = [0, 5, 0]
intensity = 50

[[light]]
position = [1, 5, 0]
intensity = [1, 2, 3.5]

[[mesh]]
file = "meshes/house.obj"
material = "floor"

[[sphere]]
center = [0, 1, 0]
radius = 1
material = "red"

[[plane]]
point = [0, 0, 0]
normal = [0, 2, 0]
material = "floor"

[[triangles]]
vertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 1], [2, 1, 1], [1, 2, 1]]
material = "red"

[[triangles]]
vertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]
indices = [[0, 1, 2], [2, 1, 3], [0, 0, 0]]
material = "floor"
"#;
        let scene = parse_scene(src, &scenes_dir().join("inline.toml")).unwrap();
        let camera = &scene.camera;
        assert_eq!((camera.eye, camera.look_at, camera.up), (Vec3::new(0.0, 1.0, 5.0), Vec3::ZERO, Vec3::Y));
        assert_eq!((camera.vfov_degrees, camera.width, camera.height, camera.jitter), (45.0, 640, 480, true));
        assert_eq!(scene.settings, RenderSettings::default());
        let names: Vec<&str> = scene.materials.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(names, ["red", "floor"]);
        assert_eq!(scene.materials[0].albedo, Vec3::X);
        assert_eq!(scene.lights[0].intensity, Vec3::splat(50.0));
        assert_eq!(scene.lights[1].intensity, Vec3::new(1.0, 2.0, 3.5));
        assert_eq!(scene.spheres, [Sphere { center: Vec3::Y, radius: 1.0, material: 0 }]);
        assert_eq!(scene.planes, [Plane { point: Vec3::ZERO, normal: Vec3::Y, material: 1 }]);
        // Inline triangles first, then OBJ meshes, whatever their order in the file.
        let mesh_names: Vec<&str> = scene.meshes.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(mesh_names, ["triangles", "triangles", "house.obj"]);
        assert_eq!(scene.meshes[0].indices, [[0, 1, 2], [3, 4, 5]]);
        assert_eq!(scene.meshes[0].material, 0);
        // Degenerate triangles are kept.
        assert_eq!(scene.meshes[1].indices, [[0, 1, 2], [2, 1, 3], [0, 0, 0]]);
        assert_eq!(scene.meshes[1].source, None);
        assert_eq!(scene.meshes[2].source, Some(scenes_dir().join("meshes/house.obj")));
        assert_eq!(scene.meshes[2].material, 1);
    }

    #[test]
    fn parses_camera_and_render_options() {
        let src = "[camera]\neye = [0, 1, 5]\nlook_at = [0, 0, 0]\nup = [0, 0, -1]\nfov = 30.5\n\
                   width = 320\nheight = 200\njitter = false\n\
                   [render]\nspp = 16\nseed = 7\nbackground = [0.1, 0.2, 0.3]\n";
        let scene = parse(src).unwrap();
        let camera = &scene.camera;
        assert_eq!((camera.up, camera.vfov_degrees), (Vec3::NEG_Z, 30.5));
        assert_eq!((camera.width, camera.height, camera.jitter), (320, 200, false));
        let expected = RenderSettings {
            spp: 16,
            seed: 7,
            background: crate::scene::Background::Constant(Vec3::new(0.1, 0.2, 0.3)),
            ..RenderSettings::default()
        };
        assert_eq!(scene.settings, expected);
        assert!(scene.lights.is_empty() && scene.object_count() == 0);
    }

    #[test]
    fn adaptive_sampling_is_parsed_and_checked() {
        use crate::scene::Sampling;
        let s =
            parse(&format!("{CAMERA}[render]\nspp = 2\nsampling = \"adaptive\"\ntarget_error = 0.02\nmax_spp = 32\n"))
                .unwrap()
                .settings;
        assert_eq!((s.sampling, s.target_error, s.max_spp), (Sampling::Adaptive, 0.02, 32));
        assert_eq!(parse(CAMERA).unwrap().settings.sampling, Sampling::Uniform);
        let r = |body: &str| format!("{CAMERA}[render]\n{body}");
        assert_error(
            &r("sampling = \"adaptive\"\ntarget_error = 0\n"),
            "7:16: target_error must be a finite number > 0, got 0",
        );
        assert_error(
            &r("sampling = \"adaptive\"\ntarget_error = -1\n"),
            "7:16: target_error must be a finite number > 0, got -1",
        );
        assert_error(
            &r("spp = 8\nsampling = \"adaptive\"\nmax_spp = 4\n"),
            "8:11: max_spp must be at least spp (the first pass, 8), got 4",
        );
        assert_error(&r("target_error = 0.1\n"), "6:16: target_error needs sampling = \"adaptive\"");
        assert_error(&r("max_spp = 16\n"), "6:11: max_spp needs sampling = \"adaptive\"");
        assert_error(&r("sampling = \"smart\"\n"), "6:12: sampling: expected uniform or adaptive, got \"smart\"");
    }

    #[test]
    fn bvh_layout_is_parsed_and_checked() {
        let scene = parse(&format!("{CAMERA}[render]\nbvh_layout = \"cwbvh\"\n")).unwrap();
        assert_eq!(scene.settings.bvh_layout, crate::scene::BvhLayout::Cwbvh);
        assert_eq!(parse(CAMERA).unwrap().settings.bvh_layout, crate::scene::BvhLayout::Bvh2);
        assert_error(
            &format!("{CAMERA}[render]\nbvh_layout = \"bvh4\"\n"),
            "6:14: bvh_layout: expected bvh2 or cwbvh, got \"bvh4\"",
        );
    }

    #[test]
    fn workgroup_size_is_parsed_and_checked() {
        let scene = parse(&format!("{CAMERA}[render]\nworkgroup_size = 256\n")).unwrap();
        assert_eq!(scene.settings.workgroup_size, 256);
        assert_eq!(parse(CAMERA).unwrap().settings.workgroup_size, crate::scene::DEFAULT_WORKGROUP_SIZE);
        for bad in ["96", "2048", "0"] {
            assert_error(
                &format!("{CAMERA}[render]\nworkgroup_size = {bad}\n"),
                &format!("6:18: workgroup_size must be a power of two from 1 to 1024, got {bad}"),
            );
        }
    }

    #[test]
    fn syntax_error() {
        assert_error("[camera\neye = [0, 1, 5]\n", "1:8: unclosed table, expected `]`");
        assert_error(&format!("{CAMERA}fov = 30\n"), "5:1: duplicate key");
    }

    #[test]
    fn unknown_key_in_camera() {
        let msg = "unknown field `colour`, expected one of `eye`, `look_at`, `up`, `fov`, \
                   `width`, `height`, `jitter`";
        assert_error(&format!("{CAMERA}colour = 1\n"), &format!("5:1: {msg}"));
    }

    #[test]
    fn unknown_key_in_sphere() {
        let src = with_material("[[sphere]]\ncenter = [0, 0, 0]\nradius = 1\nmaterial = \"a\"\ncolour = 1\n");
        let msg = "unknown field `colour`, expected one of `center`, `radius`, `material`, `transform`";
        assert_error(&src, &format!("12:1: {msg}"));
    }

    #[test]
    fn unknown_top_level_key() {
        let msg = "unknown field `shadows`, expected one of `camera`, `render`, `material`, \
                   `light`, `sphere`, `plane`, `triangles`, `mesh`, `instance`, `disk`, `box`, `cylinder`, `cone`, `torus`, `csg`, `blob`, `implicit`, `gltf`, \
                   `camera_key`";
        assert_error(&format!("shadows = true\n{CAMERA}"), &format!("1:1: {msg}"));
        let msg = "unknown field `spheres`, expected one of `camera`, `render`, `material`, \
                   `light`, `sphere`, `plane`, `triangles`, `mesh`, `instance`, `disk`, `box`, `cylinder`, `cone`, `torus`, `csg`, `blob`, `implicit`, `gltf`, \
                   `camera_key`";
        assert_error(&format!("{CAMERA}[[spheres]]\nradius = 1\n"), &format!("5:3: {msg}"));
    }

    #[test]
    fn wrong_types() {
        assert_error(&format!("{CAMERA}width = \"wide\"\n"), "5:9: invalid type: string \"wide\", expected u32");
        assert_error(&format!("{CAMERA}up = [0, \"y\", 0]\n"), "5:10: invalid type: string \"y\", expected a number");
        assert_error(&format!("{CAMERA}width = -5\n"), "5:9: invalid value: integer `-5`, expected u32");
        assert_error(&format!("{CAMERA}width = 640.0\n"), "5:9: invalid type: floating point `640.0`, expected u32");
        assert_error(&format!("{CAMERA}jitter = 1\n"), "5:10: invalid type: integer `1`, expected a boolean");
        let msg = "invalid type: string \"bright\", expected a number or an array of 3 numbers";
        assert_error(
            &format!("{CAMERA}[[light]]\nposition = [0, 1, 0]\nintensity = \"bright\"\n"),
            &format!("7:13: {msg}"),
        );
        assert_error(&format!("{CAMERA}[material]\nname = \"a\"\n"), "5:1: invalid type: map, expected a sequence");
    }

    #[test]
    fn wrong_vector_lengths() {
        let light = |position: &str, intensity: &str| {
            format!("{CAMERA}[[light]]\nposition = {position}\nintensity = {intensity}\n")
        };
        assert_error(&light("[0, 1]", "1"), "6:12: invalid length 2, expected an array of length 3");
        assert_error(&light("[0, 1, 0]", "[1, 1]"), "7:13: invalid length 2, expected an array of length 3");
        assert_error(&light("[0, 1, 0]", "[1, 1, 1, 1]"), "7:13: expected an array of length 3, found more elements");
    }

    #[test]
    fn missing_keys() {
        assert_error("[render]\nspp = 1\n", "1:1: missing field `camera`");
        assert_error(&format!("{CAMERA}[[light]]\nposition = [0, 1, 0]\n"), "5:1: missing field `intensity`");
    }

    #[test]
    fn non_finite_numbers() {
        assert_error(&format!("{CAMERA}up = [0, nan, 0]\n"), "5:10: expected a finite number, found nan");
        assert_error(
            "[camera]\neye = [0, 1, 5]\nlook_at = [0, 0, 0]\nfov = inf\n",
            "4:7: expected a finite number, found inf",
        );
        let light = |intensity: &str| format!("{CAMERA}[[light]]\nposition = [0, 1, 0]\nintensity = {intensity}\n");
        assert_error(&light("-inf"), "7:13: expected a finite number, found -inf");
        assert_error(&light("[1, +inf, 1]"), "7:17: expected a finite number, found inf");
        assert_error(&light("-nan"), "7:13: expected a finite number, found nan");
        let src = with_material("[[sphere]]\ncenter = [0, 0, 0]\nradius = nan\nmaterial = \"a\"\n");
        assert_error(&src, "10:10: expected a finite number, found nan");
        let src = with_material("[[triangles]]\nvertices = [[0, 0, 0], [1, inf, 0], [0, 1, 0]]\nmaterial = \"a\"\n");
        assert_error(&src, "9:28: expected a finite number, found inf");
        let src = format!("{CAMERA}[render]\nbackground = [nan, 0, 0]\n");
        assert_error(&src, "6:15: expected a finite number, found nan");
        // Finite in TOML but not as f32.
        let src = format!("{CAMERA}[[light]]\nposition = [0, 1e300, 0]\nintensity = 1\n");
        assert_error(&src, "6:16: number 1e300 is outside the range of a 32-bit float");
    }

    #[test]
    fn bad_radius() {
        let sphere = |radius: &str| {
            with_material(&format!("[[sphere]]\ncenter = [0, 0, 0]\nradius = {radius}\nmaterial = \"a\"\n"))
        };
        assert_error(&sphere("0"), "10:10: radius must be > 0, got 0");
        assert_error(&sphere("-1.5"), "10:10: radius must be > 0, got -1.5");
    }

    #[test]
    fn zero_normal() {
        let src = with_material("[[plane]]\npoint = [0, 0, 0]\nnormal = [0, 0.0, 0]\nmaterial = \"a\"\n");
        assert_error(&src, "10:10: normal must be non-zero");
    }

    /// A unit vector within 1e-6 of `expected`, in every component.
    fn assert_unit(v: Vec3, expected: Vec3) {
        assert!(v.is_finite() && (v - expected).abs().max_element() < 1e-6, "{v} vs {expected}");
    }

    /// Vectors are zero, parallel or equal by tests relative to their magnitude, and
    /// normalise to finite unit vectors however large or small (within f32).
    #[test]
    fn huge_and_tiny_vectors_are_not_zero() {
        let camera = |eye: &str, look_at: &str, up: &str| {
            format!("[camera]\neye = {eye}\nlook_at = {look_at}\nfov = 45\nup = {up}\n")
        };
        for (eye, look_at, up, forward) in [
            ("[1e20, 0, 0]", "[0, 0, 0]", "[0, 1, 0]", -Vec3::X),
            ("[3e38, 0, 0]", "[-3e38, 0, 0]", "[0, 1, 0]", -Vec3::X),
            ("[0, 0, 1e-30]", "[0, 0, -1e-30]", "[0, 1, 0]", -Vec3::Z),
            ("[0, 0, 5]", "[0, 0, 0]", "[1e-30, 1e-30, 0]", -Vec3::Z),
            ("[0, 0, 5]", "[0, 0, 0]", "[0, 3e38, 0]", -Vec3::Z),
        ] {
            let scene = parse(&camera(eye, look_at, up)).unwrap_or_else(|e| panic!("{eye} {look_at} {up}: {e}"));
            let c = crate::render::camera_params(&scene, 4, 4);
            assert_unit(Vec3::from(c.forward), forward);
            let half = (22.5f32).to_radians().tan();
            assert_unit(Vec3::from(c.right) / half, Vec3::from(c.forward).cross(Vec3::from(c.up)).normalize());
            assert!((Vec3::from(c.up).length() - half).abs() < 1e-6, "{up}: {:?}", c.up);
        }
        let equal = "look_at must differ from eye (the view direction is zero)";
        assert_error(&camera("[1e20, 0, 0]", "[1e20, 0, 0]", "[0, 1, 0]"), &format!("3:11: {equal}"));
        let parallel = "up is parallel to the view direction (look_at - eye)";
        assert_error(&camera("[0, 0, 5]", "[0, 0, 0]", "[0, 0, 1e-30]"), &format!("5:6: {parallel}"));
        assert_error(
            &camera("[0, 0, 1e39]", "[0, 0, 0]", "[0, 1, 0]"),
            "2:14: number 1e39 is outside the range of a 32-bit float",
        );
        let plane = |normal: &str| {
            with_material(&format!("[[plane]]\npoint = [0, 0, 0]\nnormal = {normal}\nmaterial = \"a\"\n"))
        };
        let diagonal = Vec3::new(1.0, 1.0, 0.0).normalize();
        for (normal, expected) in
            [("[1e-30, 1e-30, 0]", diagonal), ("[3e38, 3e38, 0]", diagonal), ("[0, 1e-45, 0]", Vec3::Y)]
        {
            assert_unit(parse(&plane(normal)).unwrap().planes[0].normal, expected);
        }
        assert_error(&plane("[0, 1e39, 0]"), "10:14: number 1e39 is outside the range of a 32-bit float");
    }

    #[test]
    fn degenerate_camera_vectors() {
        let src = "[camera]\neye = [1, 2, 3]\nlook_at = [1, 2, 3]\nfov = 45\n";
        assert_error(src, "3:11: look_at must differ from eye (the view direction is zero)");
        assert_error(&format!("{CAMERA}up = [0, 0, 0]\n"), "5:6: up must be non-zero");
        let parallel = "up is parallel to the view direction (look_at - eye)";
        assert_error(&format!("{CAMERA}up = [0, 2, 10]\n"), &format!("5:6: {parallel}"));
        // The default up [0, 1, 0] is parallel when looking straight down: the error
        // points at the camera table.
        let src = "# top\n[camera]\neye = [0, 5, 0]\nlook_at = [0, 0, 0]\nfov = 45\n";
        assert_error(src, &format!("2:1: {parallel}"));
    }

    #[test]
    fn fov_out_of_range() {
        let camera = |fov: &str| format!("[camera]\neye = [0, 1, 5]\nlook_at = [0, 0, 0]\nfov = {fov}\n");
        assert_error(&camera("180"), "4:7: fov must be in (0, 180) degrees, got 180");
        assert_error(&camera("0.0"), "4:7: fov must be in (0, 180) degrees, got 0");
        assert_error(&camera("-10"), "4:7: fov must be in (0, 180) degrees, got -10");
        assert!(parse(&camera("179.5")).is_ok());
    }

    #[test]
    fn zero_image_size() {
        assert_error(&format!("{CAMERA}width = 0\n"), "5:9: width must be at least 1 pixel");
        assert_error(&format!("{CAMERA}height = 0\n"), "5:10: height must be at least 1 pixel");
    }

    #[test]
    fn zero_spp() {
        assert_error(&format!("{CAMERA}[render]\nspp = 0\n"), "6:7: spp must be at least 1");
    }

    #[test]
    fn negative_background() {
        let src = format!("{CAMERA}[render]\nbackground = [0, -0.5, 0]\n");
        assert_error(&src, "6:18: background components must be >= 0, got -0.5");
    }

    #[test]
    fn albedo_out_of_range() {
        let material = |albedo: &str| format!("{CAMERA}[[material]]\nname = \"a\"\nalbedo = {albedo}\n");
        assert_error(&material("[0.5, 1.5, 0.5]"), "7:16: albedo components must be in [0, 1], got 1.5");
        assert_error(&material("[-0.1, 0.5, 0.5]"), "7:11: albedo components must be in [0, 1], got -0.1");
    }

    #[test]
    fn negative_intensity() {
        let light = |intensity: &str| format!("{CAMERA}[[light]]\nposition = [0, 1, 0]\nintensity = {intensity}\n");
        assert_error(&light("-2"), "7:13: intensity must be >= 0, got -2");
        assert_error(&light("[1, -2, 1]"), "7:17: intensity components must be >= 0, got -2");
        assert!(parse(&light("0")).is_ok());
    }

    #[test]
    fn triangle_index_out_of_range() {
        let src = with_material(
            "[[triangles]]\nvertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]\n\
             indices = [[0, 1, 2], [0, 1, 3]]\nmaterial = \"a\"\n",
        );
        assert_error(&src, "10:30: index 3 is out of range: there are 3 vertices");
        let src = with_material(
            "[[triangles]]\nvertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]\n\
             indices = [[0, 1, -1]]\nmaterial = \"a\"\n",
        );
        assert_error(&src, "10:19: invalid value: integer `-1`, expected u32");
    }

    #[test]
    fn vertex_count_not_a_multiple_of_three() {
        let src = with_material(
            "[[triangles]]\nvertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]\n\
             material = \"a\"\n",
        );
        let msg = "vertex count 4 is not a multiple of 3 (without indices, each three \
                   vertices form a triangle)";
        assert_error(&src, &format!("9:12: {msg}"));
    }

    #[test]
    fn empty_triangles() {
        let src = with_material("[[triangles]]\nvertices = []\nmaterial = \"a\"\n");
        assert_error(&src, "9:12: vertices must list at least one triangle");
        let src = with_material("[[triangles]]\nvertices = [[0, 0, 0]]\nindices = []\nmaterial = \"a\"\n");
        assert_error(&src, "10:11: indices must list at least one triangle");
    }

    #[test]
    fn missing_mesh_file() {
        let src = with_material("[[mesh]]\nfile = \"meshes/missing.obj\"\nmaterial = \"a\"\n");
        let (line, col, msg) = error(&src);
        assert_eq!((line, col), (9, 8));
        assert!(msg.starts_with("cannot read mesh file /scenes/meshes/missing.obj: "), "{msg}");
    }

    #[test]
    fn a_mesh_or_image_that_is_no_regular_file_is_an_error_at_its_name() {
        // /dev/zero would fill memory and a FIFO block if they were read.
        let src = with_material("[[mesh]]\nfile = \"/dev/zero\"\nmaterial = \"a\"\n");
        let (line, col, msg) = error(&src);
        assert_eq!((line, col), (9, 8));
        assert_eq!(msg, "/dev/zero: the mesh file is a device, not a regular file: give a file");
        let dir = scratch_dir("fifo-mesh");
        let fifo = dir.join("pipe.obj");
        assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
        let src = with_material("[[mesh]]\nfile = \"pipe.obj\"\nmaterial = \"a\"\n");
        let e = parse_scene(&src, &dir.join("scene.toml")).unwrap_err().to_string();
        assert!(
            e.contains("scene.toml:9:8: ")
                && e.ends_with("pipe.obj: the mesh file is a FIFO (named pipe), not a regular file: give a file"),
            "{e}"
        );
        let src = format!("{CAMERA}[[material]]\nname = \"a\"\nalbedo = [1, 1, 1]\ntexture = \"/dev/zero\"\n");
        let (line, col, msg) = error(&src);
        assert_eq!((line, col), (8, 11));
        assert_eq!(msg, "/dev/zero: the image is a device, not a regular file: give a file");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_scene_file_that_is_no_utf8_text_is_an_error_at_the_first_bad_byte() {
        let dir = scratch_dir("utf8");
        let path = dir.join("scene.toml");
        std::fs::write(&path, b"[camera]\neye = [0, 1, 5]\n\xff\n").unwrap();
        match load_scene(&path) {
            Err(Error::Scene { line, col, msg, .. }) => {
                assert_eq!((line, col, msg.as_str()), (3, 1, "the scene file is not valid UTF-8 text"))
            }
            other => panic!("{other:?}"),
        }
        let e = load_scene(Path::new("/dev/zero")).unwrap_err().to_string();
        assert_eq!(e, "/dev/zero: the scene file is a device, not a regular file: give a file");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Parses a scene with one `[[mesh]]` (lines 8-10) reading an OBJ file holding
    /// `obj`, and returns the result and the OBJ file's path.
    fn with_obj(test: &str, obj: &str) -> (Result<Scene>, PathBuf) {
        let dir = scratch_dir(test);
        let obj_path = dir.join("model.obj");
        std::fs::write(&obj_path, obj).unwrap();
        let src = with_material("[[mesh]]\nfile = \"model.obj\"\nmaterial = \"a\"\n");
        let result = parse_scene(&src, &dir.join("scene.toml"));
        std::fs::remove_dir_all(&dir).unwrap();
        (result, obj_path)
    }

    /// Asserts that the OBJ text `obj` fails with `expected`, written "line:col: message"
    /// with `{obj}` standing for the OBJ file's path.
    fn assert_obj_error(test: &str, obj: &str, expected: &str) {
        match with_obj(test, obj) {
            (Err(Error::Scene { line, col, msg, .. }), path) => {
                let expected = expected.replace("{obj}", &path.display().to_string());
                assert_eq!(format!("{line}:{col}: {msg}"), expected);
            }
            (other, _) => panic!("expected a scene error, got {other:?}"),
        }
    }

    #[test]
    fn instances_load_each_file_once() {
        let dir = scratch_dir("instances");
        std::fs::write(dir.join("tri.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
        std::fs::write(dir.join("quad.obj"), "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n").unwrap();
        let src = with_material(
            "[[instance]]\nfile = \"tri.obj\"\nmaterial = \"a\"\n\
             [[instance]]\nfile = \"./tri.obj\"\nmaterial = \"a\"\ntransform = [{ scale = [-2, 1, 1] }]\n\
             [[instance]]\nfile = \"quad.obj\"\nmaterial = \"a\"\n\
             [[mesh]]\nfile = \"tri.obj\"\nmaterial = \"a\"\n",
        );
        let scene = parse_scene(&src, &dir.join("scene.toml")).unwrap();
        assert_eq!(scene.instance_meshes.len(), 2, "tri.obj is read once for its two instances");
        assert_eq!(scene.instance_meshes[1].indices.len(), 2);
        assert_eq!(scene.instances.iter().map(|i| i.mesh).collect::<Vec<_>>(), [0, 0, 1]);
        assert_eq!(scene.instances[1].transform.matrix3.determinant(), -2.0);
        assert_eq!(scene.meshes.len(), 1, "a [[mesh]] stays a plain mesh");
        assert_eq!(scene.object_count(), 4);
        assert_eq!(scene.object_id(crate::scene::ObjectRef::Instance(0)), 1, "instances follow every other object");
        assert_eq!(scene.object(3), Some(crate::scene::ObjectRef::Instance(2)));
        assert_eq!(scene.triangle_count(), 1 + 1 + 2);
        // Errors are located like the rest of the file's.
        let singular = with_material("[[instance]]\nfile = \"tri.obj\"\nmaterial = \"a\"\ntransform = [{ matrix = [[1, 1, 0, 0], [1, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]] }]\n");
        match parse_scene(&singular, &dir.join("scene.toml")) {
            Err(Error::Scene { line: 11, col: 25, msg, .. }) => assert!(msg.contains("singular"), "{msg}"),
            other => panic!("{other:?}"),
        }
        let missing = with_material("[[instance]]\nfile = \"nothing.obj\"\nmaterial = \"a\"\n");
        match parse_scene(&missing, &dir.join("scene.toml")) {
            Err(Error::Scene { line: 9, col: 8, msg, .. }) => {
                assert!(msg.starts_with("cannot read mesh file"), "{msg}")
            }
            other => panic!("{other:?}"),
        }
        let unknown = with_material("[[instance]]\nfile = \"tri.obj\"\nmaterial = \"b\"\n");
        assert!(matches!(parse_scene(&unknown, &dir.join("scene.toml")), Err(Error::Scene { line: 10, col: 12, .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn ply_meshes_load_like_their_obj_twins() {
        let dir = scratch_dir("ply");
        let ply = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n\
                   element face 1\nproperty list uchar int vertex_indices\nend_header\n\
                   0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
        std::fs::write(dir.join("quad.ply"), ply).unwrap();
        std::fs::write(dir.join("quad.obj"), "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n").unwrap();
        let src = with_material(
            "[[mesh]]\nfile = \"quad.ply\"\nmaterial = \"a\"\ntransform = [{ translate = [1, 2, 3] }]\n\
             [[mesh]]\nfile = \"quad.obj\"\nmaterial = \"a\"\ntransform = [{ translate = [1, 2, 3] }]\n\
             [[instance]]\nfile = \"quad.ply\"\nmaterial = \"a\"\n",
        );
        let scene = parse_scene(&src, &dir.join("scene.toml")).unwrap();
        assert_eq!(scene.meshes[0].positions, scene.meshes[1].positions);
        assert_eq!(scene.meshes[0].indices, scene.meshes[1].indices);
        assert_eq!(scene.instance_meshes[0].indices.len(), 2);
        std::fs::write(dir.join("bad.ply"), ply.replace("4 0 1 2 3", "3 0 1 9")).unwrap();
        let src = with_material("[[mesh]]\nfile = \"bad.ply\"\nmaterial = \"a\"\n");
        let e = parse_scene(&src, &dir.join("scene.toml")).unwrap_err().to_string();
        assert!(e.contains("scene.toml:9:8: PLY file") && e.contains("bad.ply: face 0 has vertex index 9"), "{e}");
        let src = format!("{CAMERA}[[mesh]]\nfile = \"quad.ply\"\n");
        let e = parse_scene(&src, &dir.join("scene.toml")).unwrap_err().to_string();
        assert!(e.contains("has no materials: give `material`"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn obj_mtl_materials_map_to_whitted() {
        let dir = scratch_dir("mtl");
        let mtl = "newmtl red\nKd 0.8 0.1 0.1\nKa 0.1 0.1 0.1\nKs 0.5 0.5 0.5\nNs 64\nmap_Bump bump.png\n\
                   newmtl glass\nKd 1 1 1\nNi 1.33\nd 0.2\n\
                   newmtl poster\nmap_Kd tex.png\n";
        std::fs::write(dir.join("m.mtl"), mtl).unwrap();
        image::RgbImage::from_pixel(1, 1, image::Rgb([255, 255, 255])).save(dir.join("tex.png")).unwrap();
        let obj = "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvt 1 1\n\
                   usemtl red\nf 1/1 2/2 3/3\nusemtl glass\nf 2/2 4/4 3/3\nusemtl poster\nf 1/1 2/2 4/4\n";
        std::fs::write(dir.join("m.obj"), obj).unwrap();
        let src = format!("{CAMERA}[[mesh]]\nfile = \"m.obj\"\n");
        let (scene, notes) = {
            let mut notes = Notes::default();
            let source = Source { text: &src, path: &dir.join("scene.toml") };
            let file: SceneFile = toml::from_str(&src).unwrap();
            (file.into_scene(&source, &mut notes).unwrap(), notes)
        };
        assert_eq!(scene.meshes.len(), 3, "one mesh per material");
        assert_eq!(scene.meshes[0].name, "m.obj: red");
        let red = &scene.materials[scene.meshes[0].material as usize];
        assert_eq!(
            (red.albedo, red.ambient, red.specular, red.exponent),
            (Vec3::new(0.8, 0.1, 0.1), Vec3::splat(0.1), Vec3::splat(0.5), 64.0)
        );
        let glass = &scene.materials[scene.meshes[1].material as usize];
        assert_eq!(glass.glass.as_ref().map(|g| g.ior), Some(1.33));
        assert_eq!(glass.albedo, Vec3::ZERO);
        let poster = &scene.materials[scene.meshes[2].material as usize];
        assert_eq!((poster.albedo, poster.texture), (Vec3::ONE, Some(0)));
        assert_eq!(scene.textures.len(), 1);
        assert!(notes.warnings.iter().any(|w| w.contains("map_Bump / norm ignored")), "{:?}", notes.warnings);
        assert!(notes.warnings.iter().any(|w| w.contains("Kd and Ks of a transparent")), "{:?}", notes.warnings);
        // A missing MTL file, a missing texture: errors at the file value.
        std::fs::write(dir.join("n.obj"), obj.replace("m.mtl", "none.mtl")).unwrap();
        let e = parse_scene(&format!("{CAMERA}[[mesh]]\nfile = \"n.obj\"\n"), &dir.join("scene.toml")).unwrap_err();
        assert!(
            e.to_string().contains("scene.toml:6:8: cannot read MTL file") && e.to_string().contains("none.mtl"),
            "{e}"
        );
        std::fs::remove_file(dir.join("tex.png")).unwrap();
        let e = parse_scene(&src, &dir.join("scene.toml")).unwrap_err().to_string();
        assert!(e.contains("cannot read image") && e.contains("tex.png"), "{e}");
        // With `material`, the MTL file is not read at all.
        let src = with_material("[[mesh]]\nfile = \"n.obj\"\nmaterial = \"a\"\n");
        assert_eq!(parse_scene(&src, &dir.join("scene.toml")).unwrap().meshes.len(), 1);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unparsable_obj() {
        let bad_position = "v 0 0 0\nv 1 zero 0\nv 0 1 0\nf 1 2 3\n";
        let msg = "9:8: cannot parse OBJ file {obj}: position parse error";
        assert_obj_error("bad-position", bad_position, msg);
        let bad_face = "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n";
        let msg = "9:8: cannot parse OBJ file {obj}: face vertex index out of bounds";
        assert_obj_error("bad-face", bad_face, msg);
        let no_faces = "# nothing\nv 0 0 0\n";
        assert_obj_error("no-faces", no_faces, "9:8: OBJ file {obj} contains no triangles");
        let nan = "v 0 0 0\nv 1 nan 0\nv 0 1 0\nf 1 2 3\n";
        let msg = "9:8: OBJ file {obj} has a non-finite vertex position";
        assert_obj_error("nan-position", nan, msg);
        // A relative texture coordinate index before the first one makes tobj overflow
        // (a panic in debug builds); still just an error.
        let overflow = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/-5 2/-5 3/-5\n";
        assert!(with_obj("texcoord-overflow", overflow).0.is_err());
    }

    #[test]
    fn obj_models_are_concatenated() {
        let dir = scratch_dir("obj-models");
        let obj = "o first\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 4 3\n\
                   o second\nv 5 0 0\nv 6 0 0\nv 5 1 0\nf 5 6 7\nmtllib missing.mtl\n";
        std::fs::write(dir.join("two.obj"), obj).unwrap();
        let src = with_material("[[mesh]]\nfile = \"two.obj\"\nmaterial = \"a\"\n");
        let scene = parse_scene(&src, &dir.join("scene.toml")).unwrap();
        let mesh = &scene.meshes[0];
        assert_eq!(mesh.name, "two.obj");
        assert_eq!(mesh.source.as_deref(), Some(dir.join("two.obj").as_path()));
        assert_eq!(mesh.positions.len(), 7);
        assert_eq!(mesh.indices.len(), 3); // the quad is triangulated
        assert_eq!(mesh.indices[2], [4, 5, 6]);
        assert_eq!(mesh.positions[4], Vec3::new(5.0, 0.0, 0.0));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unknown_material() {
        let src = with_material("[[sphere]]\ncenter = [0, 0, 0]\nradius = 1\nmaterial = \"b\"\n");
        assert_error(&src, "11:12: unknown material \"b\" (defined: a)");
        let src = format!("{CAMERA}[[plane]]\npoint = [0, 0, 0]\nnormal = [0, 1, 0]\nmaterial = \"b\"\n");
        assert_error(&src, "8:12: unknown material \"b\" (no [[material]] is defined)");
    }

    #[test]
    fn duplicate_material_names() {
        let src = with_material("[[material]]\nname = \"a\"\nalbedo = [0.1, 0.1, 0.1]\n");
        assert_error(&src, "9:8: duplicate material name \"a\" (first defined on line 6)");
    }

    #[test]
    fn columns_count_characters() {
        let sphere = "sphere = [{ material = \"ü\", center = [0, 0, 0], radius = -1 }]";
        let src = format!("{sphere}\n{CAMERA}[[material]]\nname = \"ü\"\nalbedo = [1, 1, 1]\n");
        assert_error(&src, "1:58: radius must be > 0, got -1");
    }

    #[test]
    fn load_scene_reports_missing_file() {
        let path = Path::new("/nonexistent/raywave/scene.toml");
        match load_scene(path) {
            Err(Error::Io { path: reported, .. }) => assert_eq!(reported, path),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn mangled_input_never_panics() {
        let path = scenes_dir().join("mesh.toml");
        let valid = std::fs::read_to_string(&path).unwrap();
        let mut variants: Vec<String> = (0..valid.len()).step_by(7).map(|n| valid[..n].to_string()).collect();
        let lines: Vec<&str> = valid.lines().collect();
        for skip in 0..lines.len() {
            let kept: Vec<&str> = lines.iter().enumerate().filter(|&(i, _)| i != skip).map(|(_, l)| *l).collect();
            variants.push(kept.join("\n"));
        }
        let junk = ["[", "]", "\"", "=", "\n", ",", "x", "-", "nan", "1e99", "0", "\u{e9}", "{"];
        for (k, at) in (0..valid.len()).step_by(11).enumerate() {
            let mut bytes = valid.as_bytes().to_vec();
            bytes.splice(at..at + 1, junk[k % junk.len()].bytes());
            variants.push(String::from_utf8_lossy(&bytes).into_owned());
        }
        for number in ["0", "-1", "nan", "inf", "1e40", "4294967296", "\"s\"", "[]", "true"] {
            variants.push(valid.replace("0.8", number));
            variants.push(valid.replace(", 0]", &format!(", {number}]")));
            variants.push(valid.replacen("[[", &format!("x = {number}\n[["), 1));
        }
        assert!(variants.len() > 50);
        let mut errors = 0;
        for variant in &variants {
            if let Err(e) = parse_scene(variant, &path) {
                assert!(matches!(e, Error::Scene { line, col, .. } if line >= 1 && col >= 1));
                errors += 1;
            }
        }
        assert!(errors > variants.len() / 2, "{errors} of {} variants rejected", variants.len());
    }

    #[test]
    fn example_scenes_load() {
        let mut loaded = Vec::new();
        for entry in std::fs::read_dir(scenes_dir()).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let scene = load_scene(&path).unwrap_or_else(|e| panic!("{e}"));
                loaded.push((path.file_stem().unwrap().to_string_lossy().into_owned(), scene));
            }
        }
        loaded.sort_by(|a, b| a.0.cmp(&b.0));
        let names: Vec<&str> = loaded.iter().map(|(name, _)| name.as_str()).collect();
        for expected in ["analytic_plane", "default", "mesh", "shapes", "spheres", "whitted", "textured"] {
            assert!(names.contains(&expected), "scenes/{expected}.toml is missing: {names:?}");
        }
        let mesh_scene = &loaded.iter().find(|(name, _)| name == "mesh").unwrap().1;
        assert_eq!(mesh_scene.meshes.len(), 3);
        assert_eq!(mesh_scene.meshes[2].name, "house.obj");
        assert_eq!(mesh_scene.meshes[2].indices.len(), 6 * 2 + 2 + 4);
        // The tetrahedron and the house are closed and face outwards.
        for mesh in [&mesh_scene.meshes[0], &mesh_scene.meshes[2]] {
            let volume: f32 = mesh
                .indices
                .iter()
                .map(|t| {
                    let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
                    a.dot(b.cross(c)) / 6.0
                })
                .sum();
            assert!(volume > 0.05, "{}: {volume}", mesh.name);
        }
    }

    #[test]
    fn default_toml_matches_default_scene() {
        use crate::scene::default_scene::{icosphere, ICOSPHERE_CENTER, ICOSPHERE_RADIUS};
        let from_file = load_scene(&scenes_dir().join("default.toml")).unwrap();
        let built_in = crate::scene::default_scene();
        assert_eq!(from_file.camera, built_in.camera);
        assert_eq!(from_file.lights, built_in.lights);
        assert_eq!(from_file.materials, built_in.materials);
        assert_eq!(from_file.spheres, built_in.spheres);
        assert_eq!(from_file.planes, built_in.planes);
        assert_eq!(from_file.settings, built_in.settings);
        assert_eq!(from_file.meshes.len(), 1);
        let mesh = &from_file.meshes[0];
        assert_eq!(mesh.material, built_in.meshes[0].material);
        let (positions, indices) = icosphere(2, ICOSPHERE_CENTER, ICOSPHERE_RADIUS);
        assert_eq!(mesh.indices.len(), indices.len());
        // tobj renumbers vertices in order of first use; compare triangle by triangle.
        for (read, generated) in mesh.indices.iter().zip(&indices) {
            for (&r, &g) in read.iter().zip(generated) {
                let distance = mesh.positions[r as usize].distance(positions[g as usize]);
                assert!(distance < 1e-5, "{distance}");
            }
        }
    }

    #[test]
    fn documented_example_loads() {
        let doc = include_str!("../../docs/scene-format.md");
        let example = doc
            .split("```toml\n")
            .nth(1)
            .and_then(|rest| rest.split("```").next())
            .expect("docs/scene-format.md has a toml example");
        // Placed in scenes/ so that its mesh path resolves.
        let scene = parse_scene(example, &scenes_dir().join("example.toml")).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((scene.spheres.len(), scene.planes.len()), (2, 1));
        assert_eq!(scene.meshes.len(), 2);
        assert_eq!(scene.settings.spp, 16);
    }
}
