//! glTF 2.0 scenes: files the tests write with `gltf-json` (typed documents serialised by
//! the crate), rendered and compared pixel for pixel with the TOML scene that says the
//! same thing by the documented mapping (docs/scene-format.md, "glTF scenes"); a golden
//! image; `[[gltf]]` in a TOML scene; and every bad-input case as an error that names the
//! file and the glTF object. PLY and OBJ+MTL meshes are compared with their OBJ twins.

mod common;

use glam::Vec3;
use raywave::render::{RenderOptions, Renderer};
use raywave::scene::{load_scene, load_scene_with_notes, GltfOptions, Scene};
use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// A gltf-json value from its JSON text (the typed structs checked by serde).
fn typed<T: DeserializeOwned>(json: &str) -> T {
    gltf_json::deserialize::from_str(json).unwrap_or_else(|e| panic!("{e}: {json}"))
}

/// A glTF document under construction: the typed root and its one binary buffer.
struct Doc {
    root: gltf_json::Root,
    bin: Vec<u8>,
}

/// One primitive: positions, optional indices (by type), optional UVs (as TEXCOORD_0, or
/// as TEXCOORD_1 with zeros in TEXCOORD_0), its mode (4 triangles, 5 strip, 6 fan) and
/// material index.
struct Prim<'a> {
    positions: &'a [[f32; 3]],
    indices: Indices<'a>,
    uvs: Option<&'a [[f32; 2]]>,
    uv_set: u32,
    mode: u32,
    material: Option<u32>,
}

enum Indices<'a> {
    None,
    U8(&'a [u8]),
    U16(&'a [u16]),
    U32(&'a [u32]),
}

impl Doc {
    fn new() -> Doc {
        Doc { root: typed(r#"{"asset":{"version":"2.0"},"scenes":[{"nodes":[]}],"scene":0}"#), bin: Vec::new() }
    }

    /// A buffer view over `bytes`, appended to the binary buffer (4-byte aligned).
    fn view(&mut self, bytes: &[u8]) -> u32 {
        while !self.bin.len().is_multiple_of(4) {
            self.bin.push(0);
        }
        let offset = self.bin.len();
        self.bin.extend_from_slice(bytes);
        let json = format!(r#"{{"buffer":0,"byteOffset":{offset},"byteLength":{}}}"#, bytes.len());
        self.root.push(typed::<gltf_json::buffer::View>(&json)).value() as u32
    }

    /// An accessor of `count` elements of `kind` (`"VEC3"`, ...) and component type `ct`.
    fn accessor(&mut self, bytes: &[u8], ct: u32, kind: &str, count: usize) -> u32 {
        let view = self.view(bytes);
        let json = format!(r#"{{"bufferView":{view},"componentType":{ct},"type":"{kind}","count":{count}}}"#);
        self.root.push(typed::<gltf_json::Accessor>(&json)).value() as u32
    }

    fn mesh(&mut self, name: &str, prims: &[Prim]) -> u32 {
        let mut primitives = Vec::new();
        for p in prims {
            let pos = self.accessor(bytemuck::cast_slice(p.positions), 5126, "VEC3", p.positions.len());
            // POSITION must carry its bounds (glTF 2.0, 3.7.2.1).
            let (lo, hi) = p.positions.iter().fold(([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]), |(lo, hi), q| {
                (std::array::from_fn(|k| lo[k].min(q[k])), std::array::from_fn(|k| hi[k].max(q[k])))
            });
            let accessor = &mut self.root.accessors[pos as usize];
            accessor.min = Some(typed(&format!("{lo:?}")));
            accessor.max = Some(typed(&format!("{hi:?}")));
            let indices = match p.indices {
                Indices::None => None,
                Indices::U8(i) => Some(self.accessor(i, 5121, "SCALAR", i.len())),
                Indices::U16(i) => Some(self.accessor(bytemuck::cast_slice(i), 5123, "SCALAR", i.len())),
                Indices::U32(i) => Some(self.accessor(bytemuck::cast_slice(i), 5125, "SCALAR", i.len())),
            };
            let mut attributes = format!(r#""POSITION":{pos}"#);
            if let Some(uv) = p.uvs {
                if p.uv_set == 1 {
                    let zeros = vec![[0.0f32; 2]; uv.len()];
                    let a = self.accessor(bytemuck::cast_slice(&zeros), 5126, "VEC2", uv.len());
                    attributes += &format!(r#","TEXCOORD_0":{a}"#);
                }
                let a = self.accessor(bytemuck::cast_slice(uv), 5126, "VEC2", uv.len());
                attributes += &format!(r#","TEXCOORD_{}":{a}"#, p.uv_set);
            }
            let mut json = format!(r#"{{"attributes":{{{attributes}}},"mode":{}"#, p.mode);
            if let Some(i) = indices {
                json += &format!(r#","indices":{i}"#);
            }
            if let Some(m) = p.material {
                json += &format!(r#","material":{m}"#);
            }
            primitives.push(format!("{json}}}"));
        }
        let json = format!(r#"{{"name":"{name}","primitives":[{}]}}"#, primitives.join(","));
        self.root.push(typed::<gltf_json::Mesh>(&json)).value() as u32
    }

    fn material(&mut self, json: &str) -> u32 {
        self.root.push(typed::<gltf_json::Material>(json)).value() as u32
    }

    /// A node; `root` puts it in the scene's root nodes.
    fn node(&mut self, json: &str, root: bool) -> u32 {
        let index = self.root.push(typed::<gltf_json::Node>(json));
        if root {
            self.root.scenes[0].nodes.push(index);
        }
        index.value() as u32
    }

    /// Lights of KHR_lights_punctual (the JSON array's elements).
    fn lights(&mut self, lights: &str) {
        self.root.extensions = Some(typed(&format!(r#"{{"KHR_lights_punctual":{{"lights":[{lights}]}}}}"#)));
        self.use_extension("KHR_lights_punctual");
    }

    fn use_extension(&mut self, name: &str) {
        if !self.root.extensions_used.iter().any(|e| e == name) {
            self.root.extensions_used.push(name.into());
        }
    }

    /// Writes `name`.gltf with its buffer in `name`.bin beside it.
    fn write_gltf(&self, dir: &Path, name: &str) -> PathBuf {
        let mut root = self.root.clone();
        let bin_name = format!("{name}.bin");
        root.buffers = vec![typed(&format!(r#"{{"byteLength":{},"uri":"{bin_name}"}}"#, self.bin.len()))];
        std::fs::write(dir.join(&bin_name), &self.bin).unwrap();
        let path = dir.join(format!("{name}.gltf"));
        std::fs::write(&path, gltf_json::serialize::to_vec_pretty(&root).unwrap()).unwrap();
        path
    }

    /// Writes `name`.gltf with its buffer inside, as a base64 `data:` URI.
    fn write_gltf_embedded(&self, dir: &Path, name: &str) -> PathBuf {
        use base64::Engine as _;
        let mut root = self.root.clone();
        let data = base64::engine::general_purpose::STANDARD.encode(&self.bin);
        let uri = format!("data:application/octet-stream;base64,{data}");
        root.buffers = vec![typed(&format!(r#"{{"byteLength":{},"uri":"{uri}"}}"#, self.bin.len()))];
        let path = dir.join(format!("{name}.gltf"));
        std::fs::write(&path, gltf_json::serialize::to_vec(&root).unwrap()).unwrap();
        path
    }

    /// Writes `name`.glb: the JSON chunk and the buffer as its BIN chunk.
    fn write_glb(&self, dir: &Path, name: &str) -> PathBuf {
        let mut root = self.root.clone();
        root.buffers = vec![typed(&format!(r#"{{"byteLength":{}}}"#, self.bin.len()))];
        let mut json = gltf_json::serialize::to_vec(&root).unwrap();
        while !json.len().is_multiple_of(4) {
            json.push(b' ');
        }
        let mut bin = self.bin.clone();
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        let glb = gltf::binary::Glb {
            header: gltf::binary::Header {
                magic: *b"glTF",
                version: 2,
                length: (12 + 8 + json.len() + 8 + bin.len()) as u32,
            },
            json: json.into(),
            bin: Some(bin.into()),
        };
        let path = dir.join(format!("{name}.glb"));
        std::fs::write(&path, glb.to_vec().unwrap()).unwrap();
        path
    }
}

/// A 2x2 PNG: red and white squares (sRGB 8-bit).
fn checker_png() -> Vec<u8> {
    let img = image::RgbImage::from_fn(2, 2, |x, y| {
        if (x + y) % 2 == 0 {
            image::Rgb([255, 0, 0])
        } else {
            image::Rgb([255, 255, 255])
        }
    });
    let mut bytes = std::io::Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png).unwrap();
    bytes.into_inner()
}

const QUAD: [[f32; 3]; 4] = [[-1.0, 0.0, -1.0], [-1.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 0.0, -1.0]];
const PYRAMID: [[f32; 3]; 5] =
    [[-0.5, 0.0, -0.5], [0.5, 0.0, -0.5], [0.5, 0.0, 0.5], [-0.5, 0.0, 0.5], [0.0, 1.0, 0.0]];
const PYRAMID_FACES: [u8; 18] = [0, 1, 2, 0, 2, 3, 0, 4, 1, 1, 4, 2, 2, 4, 3, 3, 4, 0];
const OCTAHEDRON: [[f32; 3]; 6] =
    [[0.4, 0.0, 0.0], [-0.4, 0.0, 0.0], [0.0, 0.4, 0.0], [0.0, -0.4, 0.0], [0.0, 0.0, 0.4], [0.0, 0.0, -0.4]];
const OCTAHEDRON_FACES: [u16; 24] = [0, 2, 4, 4, 2, 1, 1, 2, 5, 5, 2, 0, 4, 3, 0, 1, 3, 4, 5, 3, 1, 0, 3, 5];
/// A vertical mirror 3 wide and 2 high at z = -1.5, as six loose vertices (no indices).
const MIRROR: [[f32; 3]; 6] =
    [[-1.5, 0.0, -1.5], [1.5, 0.0, -1.5], [1.5, 2.0, -1.5], [-1.5, 0.0, -1.5], [1.5, 2.0, -1.5], [-1.5, 2.0, -1.5]];
/// A vertical textured square in the xy plane.
const PANEL: [[f32; 3]; 4] = [[-0.4, 0.0, 0.0], [0.4, 0.0, 0.0], [0.4, 0.8, 0.0], [-0.4, 0.8, 0.0]];
const PANEL_UV: [[f32; 2]; 4] = [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]];
/// The panel mesh's second primitive: a square beside it as a triangle strip.
const STRIP: [[f32; 3]; 4] = [[0.5, 0.0, 0.0], [0.9, 0.0, 0.0], [0.5, 0.4, 0.0], [0.9, 0.4, 0.0]];
const BRUSHED: [f32; 3] = [0.9, 0.7, 0.3];

const YFOV: f32 = 0.8; // radians
const SPOT: (f32, f32) = (0.3, 0.6); // inner and outer cone angles, radians
/// A node matrix (column-major) turning local -z to world -y, at `t`.
fn down(t: [f32; 3]) -> String {
    format!("[1,0,0,0, 0,0,-1,0, 0,1,0,0, {},{},{},1]", t[0], t[1], t[2])
}

/// The glTF scene of the equivalence and golden tests: a floor (u16 indices, TRS scale),
/// a pyramid mesh placed by two nodes (u8 indices; a rotated root and the child of a
/// matrix node: instances), a mirror (no indices), a glass octahedron (transmission +
/// ior), a textured panel (an embedded PNG), a camera and a point, a spot and a
/// directional light.
fn feature_doc() -> Doc {
    let mut doc = Doc::new();
    let lambert = doc
        .material(r#"{"name":"floor","pbrMetallicRoughness":{"baseColorFactor":[0.8,0.2,0.2,1],"metallicFactor":0}}"#);
    let phong = doc.material(
        r#"{"name":"plastic","pbrMetallicRoughness":{"baseColorFactor":[0.2,0.6,0.9,1],"metallicFactor":0,"roughnessFactor":0.5}}"#,
    );
    let mirror = doc.material(
        r#"{"name":"mirror","pbrMetallicRoughness":{"baseColorFactor":[0.9,0.9,0.7,1],"metallicFactor":1,"roughnessFactor":0}}"#,
    );
    let glass = doc.material(
        r#"{"name":"glass","extensions":{"KHR_materials_transmission":{"transmissionFactor":1},"KHR_materials_ior":{"ior":1.5}}}"#,
    );
    doc.use_extension("KHR_materials_transmission");
    doc.use_extension("KHR_materials_ior");
    let png = checker_png();
    let view = doc.view(&png);
    doc.root.push(typed::<gltf_json::Image>(&format!(r#"{{"bufferView":{view},"mimeType":"image/png"}}"#)));
    doc.root.push(typed::<gltf_json::texture::Sampler>(r#"{}"#));
    doc.root.push(typed::<gltf_json::Texture>(r#"{"source":0,"sampler":0}"#));
    let textured = doc.material(
        r#"{"name":"poster","pbrMetallicRoughness":{"baseColorTexture":{"index":0,"texCoord":1},"metallicFactor":0}}"#,
    );
    let brushed = doc.material(
        r#"{"name":"brushed","pbrMetallicRoughness":{"baseColorFactor":[0.9,0.7,0.3,1],"metallicFactor":0.5,"roughnessFactor":0.5}}"#,
    );
    let floor = doc.mesh(
        "floor",
        &[Prim {
            positions: &QUAD,
            indices: Indices::U16(&[0, 1, 2, 0, 2, 3]),
            uvs: None,
            uv_set: 0,
            mode: 4,
            material: Some(lambert),
        }],
    );
    let pyramid = doc.mesh(
        "pyramid",
        &[Prim {
            positions: &PYRAMID,
            indices: Indices::U8(&PYRAMID_FACES),
            uvs: None,
            uv_set: 0,
            mode: 4,
            material: Some(phong),
        }],
    );
    let mirror_mesh = doc.mesh(
        "mirror",
        &[Prim { positions: &MIRROR, indices: Indices::None, uvs: None, uv_set: 0, mode: 4, material: Some(mirror) }],
    );
    let gem = doc.mesh(
        "gem",
        &[Prim {
            positions: &OCTAHEDRON,
            indices: Indices::U16(&OCTAHEDRON_FACES),
            uvs: None,
            uv_set: 0,
            mode: 4,
            material: Some(glass),
        }],
    );
    let panel = doc.mesh(
        "panel",
        &[
            Prim {
                positions: &PANEL,
                indices: Indices::U32(&[0, 1, 2, 0, 2, 3]),
                uvs: Some(&PANEL_UV),
                uv_set: 1,
                mode: 4,
                material: Some(textured),
            },
            Prim { positions: &STRIP, indices: Indices::None, uvs: None, uv_set: 0, mode: 5, material: Some(brushed) },
        ],
    );
    doc.node(&format!(r#"{{"name":"floor","mesh":{floor},"scale":[2,1,2]}}"#), true);
    doc.node(
        &format!(r#"{{"name":"left pyramid","mesh":{pyramid},"translation":[-1,0,0],"rotation":[0,1,0,0]}}"#),
        true,
    );
    let child = doc.node(&format!(r#"{{"name":"small pyramid","mesh":{pyramid},"scale":[0.5,0.5,0.5]}}"#), false);
    doc.node(
        &format!(r#"{{"name":"holder","matrix":[1,0,0,0, 0,1,0,0, 0,0,1,0, 1,0,-0.5,1],"children":[{child}]}}"#),
        true,
    );
    doc.node(&format!(r#"{{"mesh":{mirror_mesh}}}"#), true);
    doc.node(&format!(r#"{{"mesh":{gem},"translation":[0.5,0.5,1]}}"#), true);
    doc.node(&format!(r#"{{"mesh":{panel},"translation":[-1.25,0.25,0.5]}}"#), true);
    doc.root.push(typed::<gltf_json::Camera>(&format!(
        r#"{{"name":"view","type":"perspective","perspective":{{"yfov":{YFOV},"aspectRatio":1,"znear":0.1}}}}"#
    )));
    doc.node(r#"{"name":"camera","camera":0,"translation":[0,1,5]}"#, true);
    doc.lights(&format!(
        r#"{{"type":"point","color":[1,0.9,0.8],"intensity":20}},
           {{"type":"spot","intensity":30,"spot":{{"innerConeAngle":{},"outerConeAngle":{}}}}},
           {{"type":"directional","intensity":0.5}}"#,
        SPOT.0, SPOT.1
    ));
    doc.node(r#"{"translation":[2,3,2],"extensions":{"KHR_lights_punctual":{"light":0}}}"#, true);
    doc.node(
        &format!(r#"{{"matrix":{},"extensions":{{"KHR_lights_punctual":{{"light":1}}}}}}"#, down([-2.0, 3.0, 1.0])),
        true,
    );
    doc.node(
        &format!(r#"{{"matrix":{},"extensions":{{"KHR_lights_punctual":{{"light":2}}}}}}"#, down([0.0, 0.0, 0.0])),
        true,
    );
    doc
}

fn obj(positions: &[[f32; 3]], uvs: Option<&[[f32; 2]]>, faces: &[[u32; 3]]) -> String {
    let mut s = String::new();
    for p in positions {
        s += &format!("v {:?} {:?} {:?}\n", p[0], p[1], p[2]);
    }
    for t in uvs.unwrap_or(&[]) {
        s += &format!("vt {:?} {:?}\n", t[0], t[1]);
    }
    for f in faces {
        let [a, b, c] = f.map(|i| i + 1);
        s += &match uvs {
            Some(_) => format!("f {a}/{a} {b}/{b} {c}/{c}\n"),
            None => format!("f {a} {b} {c}\n"),
        };
    }
    s
}

fn triples<T: Copy + Into<u32>>(flat: &[T]) -> Vec<[u32; 3]> {
    flat.chunks(3).map(|t| [t[0].into(), t[1].into(), t[2].into()]).collect()
}

/// The TOML scene that means what `feature_doc` means, by the documented mapping,
/// with its OBJ and PNG files written to `dir`.
fn feature_toml(dir: &Path) -> PathBuf {
    std::fs::write(dir.join("pyramid.obj"), obj(&PYRAMID, None, &triples(&PYRAMID_FACES))).unwrap();
    std::fs::write(dir.join("gem.obj"), obj(&OCTAHEDRON, None, &triples(&OCTAHEDRON_FACES))).unwrap();
    std::fs::write(dir.join("floor.obj"), obj(&QUAD, None, &[[0, 1, 2], [0, 2, 3]])).unwrap();
    std::fs::write(dir.join("mirror.obj"), obj(&MIRROR, None, &[[0, 1, 2], [3, 4, 5]])).unwrap();
    // glTF's v runs down the image, the scene format's up.
    let flipped: Vec<[f32; 2]> = PANEL_UV.iter().map(|[u, v]| [*u, 1.0 - v]).collect();
    std::fs::write(dir.join("panel.obj"), obj(&PANEL, Some(&flipped), &[[0, 1, 2], [0, 2, 3]])).unwrap();
    std::fs::write(dir.join("poster.png"), checker_png()).unwrap();
    // A strip's triangles: (0, 1, 2), then (2, 1, 3), keeping the winding.
    std::fs::write(dir.join("strip.obj"), obj(&STRIP, None, &[[0, 1, 2], [2, 1, 3]])).unwrap();
    // Phong of metallic 0.5: ks = 0.04 mixed halfway to the base colour.
    let ks = Vec3::splat(0.04).lerp(Vec3::from(BRUSHED), 0.5);
    let fov = YFOV.to_degrees();
    let (inner, outer) = (SPOT.0.to_degrees(), SPOT.1.to_degrees());
    let point = Vec3::new(1.0, 0.9, 0.8) * 20.0;
    // Phong from roughness 0.5: alpha = 0.25, n = 2 / alpha^2 - 2 = 30, ks = 0.04.
    let toml = format!(
        r#"[camera]
eye = [0, 1, 5]
look_at = [0, 1, 4]
fov = {fov:?}
width = 640
height = 640

[[material]]
name = "floor"
albedo = [0.8, 0.2, 0.2]
[[material]]
name = "plastic"
albedo = [0.2, 0.6, 0.9]
specular = [0.04, 0.04, 0.04]
exponent = 30
[[material]]
name = "mirror"
mirror = [0.9, 0.9, 0.7]
[[material]]
name = "glass"
ior = 1.5
[[material]]
name = "brushed"
albedo = {BRUSHED:?}
specular = [{:?}, {:?}, {:?}]
exponent = 30
[[material]]
name = "poster"
albedo = [1, 1, 1]
texture = "poster.png"

[[light]]
position = [2, 3, 2]
intensity = [{:?}, {:?}, {:?}]
[[light]]
type = "spot"
position = [-2, 3, 1]
direction = [0, -1, 0]
intensity = 30
inner_angle = {inner:?}
outer_angle = {outer:?}
[[light]]
type = "directional"
direction = [0, -1, 0]
intensity = 0.5

[[mesh]]
file = "floor.obj"
material = "floor"
transform = [{{ scale = [2, 1, 2] }}]
[[mesh]]
file = "mirror.obj"
material = "mirror"
[[mesh]]
file = "gem.obj"
material = "glass"
transform = [{{ translate = [0.5, 0.5, 1] }}]
[[mesh]]
file = "panel.obj"
material = "poster"
transform = [{{ translate = [-1.25, 0.25, 0.5] }}]
[[mesh]]
file = "strip.obj"
material = "brushed"
transform = [{{ translate = [-1.25, 0.25, 0.5] }}]

[[instance]]
file = "pyramid.obj"
material = "plastic"
transform = [{{ matrix = [[-1, 0, 0, -1], [0, 1, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]] }}]
[[instance]]
file = "pyramid.obj"
material = "plastic"
transform = [{{ matrix = [[0.5, 0, 0, 1], [0, 0.5, 0, 0], [0, 0, 0.5, -0.5], [0, 0, 0, 1]] }}]
"#,
        ks.x, ks.y, ks.z, point.x, point.y, point.z
    );
    let path = dir.join("features.toml");
    std::fs::write(&path, toml).unwrap();
    path
}

fn render(scene: &Scene, size: u32, spp: u32) -> raywave::output::Image {
    let ctx = common::context();
    let mut renderer = Renderer::new(&ctx, scene, Default::default()).unwrap();
    let options = RenderOptions { width: size, height: size, spp, ..RenderOptions::from_scene(scene) };
    let (image, _) = renderer.render(&options).unwrap();
    common::assert_no_validation_errors();
    image
}

fn bits(image: &raywave::output::Image) -> Vec<u32> {
    image.pixels.iter().flatten().map(|c| c.to_bits()).collect()
}

#[test]
fn gltf_scene_renders_as_its_toml_twin_pixel_for_pixel() {
    let dir = common::temp_dir("twin");
    let doc = feature_doc();
    let toml = load_scene(&feature_toml(&dir)).unwrap();
    for path in
        [doc.write_gltf(&dir, "features"), doc.write_glb(&dir, "features"), doc.write_gltf_embedded(&dir, "embedded")]
    {
        let (scene, notes) = load_scene_with_notes(&path, &GltfOptions::default()).unwrap();
        assert_eq!(scene.instances.len(), 2, "the pyramid is placed by two nodes: instances of one mesh");
        assert_eq!(scene.instance_meshes.len(), 1);
        assert_eq!(scene.meshes.len(), 5, "the panel mesh has two primitives");
        assert_eq!(scene.lights, toml.lights);
        assert_eq!(scene.camera, toml.camera);
        assert!(notes.summary.iter().any(|l| l.contains("camera 0 \"view\"")), "{:?}", notes.summary);
        assert!(notes.warnings.iter().any(|w| w.contains("clipping planes")), "{:?}", notes.warnings);
        let (a, b) = (render(&scene, 32, 2), render(&toml, 32, 2));
        let differing = bits(&a).iter().zip(bits(&b)).filter(|(x, y)| **x != *y).count();
        assert_eq!(differing, 0, "{}: {differing} channels differ from the TOML twin", path.display());
        let lit = a.pixels.iter().filter(|p| p.iter().any(|&c| c > 0.0)).count();
        assert!(lit > 32 * 32 / 4, "{lit} lit pixels");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn golden_gltf() {
    // Instancing, a texture, a mirror and glass, seen through the file's camera.
    let dir = common::temp_dir("golden");
    let path = feature_doc().write_glb(&dir, "features");
    let scene = load_scene(&path).unwrap();
    common::assert_golden("gltf", &render(&scene, 128, 4), 0.02);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn without_camera_or_lights_a_framing_and_the_default_rig() {
    let dir = common::temp_dir("defaults");
    let mut doc = Doc::new();
    let m = doc.mesh(
        "pyramid",
        &[Prim {
            positions: &PYRAMID,
            indices: Indices::U8(&PYRAMID_FACES),
            uvs: None,
            uv_set: 0,
            mode: 4,
            material: None,
        }],
    );
    doc.node(&format!(r#"{{"mesh":{m}}}"#), true);
    // Without the POSITION bounds glTF requires: accepted with a warning.
    (doc.root.accessors[0].min, doc.root.accessors[0].max) = (None, None);
    let path = doc.write_gltf(&dir, "bare");
    // The same with a JPEG texture in a file whose URI is percent-encoded.
    let mut textured = Doc::new();
    let uv: Vec<[f32; 2]> = PYRAMID.iter().map(|p| [p[0] + 0.5, p[2] + 0.5]).collect();
    let jpeg = textured.material(r#"{"pbrMetallicRoughness":{"baseColorTexture":{"index":0},"metallicFactor":0}}"#);
    let m = textured.mesh(
        "pyramid",
        &[Prim {
            positions: &PYRAMID,
            indices: Indices::U8(&PYRAMID_FACES),
            uvs: Some(&uv),
            uv_set: 0,
            mode: 4,
            material: Some(jpeg),
        }],
    );
    textured.node(&format!(r#"{{"mesh":{m}}}"#), true);
    textured.root.push(typed::<gltf_json::Image>(r#"{"uri":"my%20tex.jpg"}"#));
    textured.root.push(typed::<gltf_json::Texture>(r#"{"source":0}"#));
    image::RgbImage::from_pixel(4, 2, image::Rgb([200, 100, 50])).save(dir.join("my tex.jpg")).unwrap();
    let jpeg_scene = load_scene(&textured.write_glb(&dir, "jpeg")).unwrap();
    assert_eq!((jpeg_scene.textures.len(), jpeg_scene.textures[0].width), (1, 4));
    assert_eq!(jpeg_scene.meshes[0].uvs.len(), PYRAMID.len());
    let (scene, notes) = load_scene_with_notes(&path, &GltfOptions::default()).unwrap();
    assert_eq!(scene.lights.len(), 2);
    assert!(notes.summary.iter().any(|l| l.contains("default framing")), "{:?}", notes.summary);
    assert!(notes.summary.iter().any(|l| l.contains("default rig")), "{:?}", notes.summary);
    assert!(notes.warnings.iter().any(|w| w.contains("without min/max")), "{:?}", notes.warnings);
    assert_eq!(scene.camera.look_at, Vec3::new(0.0, 0.5, 0.0));
    // The default material is white Lambert (glTF's default: base 1, metallic 1, roughness 1).
    assert_eq!(scene.materials[0].albedo, Vec3::ONE);
    let image = render(&scene, 16, 1);
    let centre = image.get(8, 8);
    assert!(centre.iter().all(|&c| c > 0.05), "the framed mesh is lit: {centre:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn gltf_in_a_toml_scene_with_transform_and_material_override() {
    let dir = common::temp_dir("toml");
    feature_doc().write_glb(&dir, "features");
    let toml = "[camera]\neye = [0, 1, 5]\nlook_at = [0, 0, 0]\nfov = 45\n\
                [[material]]\nname = \"grey\"\nalbedo = [0.5, 0.5, 0.5]\n\
                [[gltf]]\nfile = \"features.glb\"\ntransform = [{ translate = [10, 0, 0] }]\n\
                [[gltf]]\nfile = \"features.glb\"\nmaterial = \"grey\"\n";
    let path = dir.join("scene.toml");
    std::fs::write(&path, toml).unwrap();
    let (scene, notes) = load_scene_with_notes(&path, &GltfOptions::default()).unwrap();
    assert_eq!(scene.meshes.len(), 10);
    assert_eq!(scene.instances.len(), 4);
    assert_eq!(scene.lights.len(), 6, "each copy brings its lights");
    // The first copy moved by 10 along x: the floor's corner (-2, 0, -2) is at (8, 0, -2).
    assert_eq!(scene.meshes[0].positions[0], Vec3::new(8.0, 0.0, -2.0));
    assert_eq!(scene.meshes[5].positions[0], Vec3::new(-2.0, 0.0, -2.0));
    // The override replaces every material of the second copy.
    assert!(scene.meshes[5..].iter().all(|m| m.material == 0));
    assert!(scene.instances[2..].iter().all(|i| i.material == 0));
    assert!(scene.meshes[..5].iter().all(|m| m.material != 0));
    assert!(notes.warnings.iter().any(|w| w.contains("cameras ignored")), "{:?}", notes.warnings);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The error loading `path` gives, as text; it must name the file.
fn error_of(path: &Path, options: &GltfOptions) -> String {
    let e = load_scene_with_notes(path, options).expect_err("a bad file is an error").to_string();
    assert!(e.contains(&path.display().to_string()), "the message names the file: {e}");
    e
}

fn assert_contains(text: &str, parts: &[&str]) {
    for part in parts {
        assert!(text.contains(part), "{text:?} lacks {part:?}");
    }
}

/// A one-triangle document whose mesh and accessors can be spoilt by the tests.
fn triangle_doc() -> Doc {
    let mut doc = Doc::new();
    let m = doc.mesh(
        "tri",
        &[Prim {
            positions: &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            indices: Indices::U16(&[0, 1, 2]),
            uvs: None,
            uv_set: 0,
            mode: 4,
            material: None,
        }],
    );
    doc.node(&format!(r#"{{"mesh":{m}}}"#), true);
    doc
}

#[test]
fn bad_gltf_files_are_errors_naming_file_and_object() {
    let dir = common::temp_dir("errors");
    let defaults = GltfOptions::default();
    // A missing .bin
    let path = triangle_doc().write_gltf(&dir, "nobin");
    std::fs::remove_file(dir.join("nobin.bin")).unwrap();
    assert_contains(&error_of(&path, &defaults), &["buffer 0", "nobin.bin", "cannot read"]);
    // Required extensions raywave does not map
    for (ext, what) in [("KHR_draco_mesh_compression", "Draco"), ("EXT_meshopt_compression", "meshopt")] {
        let mut doc = triangle_doc();
        doc.root.extensions_required.push(ext.into());
        doc.use_extension(ext);
        let path = doc.write_gltf(&dir, "required");
        assert_contains(&error_of(&path, &defaults), &[ext, what, "does not support"]);
    }
    // NaN positions
    let mut doc = triangle_doc();
    doc.bin[4..8].copy_from_slice(&f32::NAN.to_le_bytes());
    let path = doc.write_glb(&dir, "nan");
    assert_contains(
        &error_of(&path, &defaults),
        &["mesh 0 \"tri\" primitive 0", "accessor 0 (POSITION)", "non-finite", "vertex 0"],
    );
    // An index out of range
    let mut doc = triangle_doc();
    let at = doc.root.buffer_views[1].byte_offset.unwrap().0 as usize + 2;
    doc.bin[at..at + 2].copy_from_slice(&9u16.to_le_bytes());
    let path = doc.write_glb(&dir, "index");
    assert_contains(
        &error_of(&path, &defaults),
        &["mesh 0 \"tri\" primitive 0", "accessor 1 (indices)", "index 9", "3 vertices"],
    );
    // An accessor longer than its buffer view
    let mut doc = triangle_doc();
    doc.root.accessors[0].count = 30u64.into();
    let path = doc.write_glb(&dir, "overrun");
    assert_contains(
        &error_of(&path, &defaults),
        &["mesh 0 \"tri\" primitive 0", "accessor 0 (POSITION)", "buffer view 0"],
    );
    // A missing image
    let mut doc = triangle_doc();
    doc.root.push(typed::<gltf_json::Image>(r#"{"uri":"missing.png"}"#));
    doc.root.push(typed::<gltf_json::Texture>(r#"{"source":0}"#));
    doc.material(r#"{"pbrMetallicRoughness":{"baseColorTexture":{"index":0},"metallicFactor":0}}"#);
    doc.root.meshes[0].primitives[0].material = Some(gltf_json::Index::new(0));
    let path = doc.write_glb(&dir, "noimage");
    assert_contains(&error_of(&path, &defaults), &["image 0", "missing.png", "cannot read"]);
    // Orthographic cameras, a camera that is not there
    let mut doc = triangle_doc();
    doc.root.push(typed::<gltf_json::Camera>(
        r#"{"type":"orthographic","orthographic":{"xmag":1,"ymag":1,"znear":0.1,"zfar":10}}"#,
    ));
    doc.node(r#"{"camera":0,"translation":[0,0,3]}"#, true);
    let path = doc.write_glb(&dir, "ortho");
    assert_contains(&error_of(&path, &GltfOptions { camera: Some(0) }), &["camera 0", "orthographic", "perspective"]);
    assert_contains(&error_of(&path, &GltfOptions { camera: Some(3) }), &["--camera 3", "1 camera"]);
    let (_, notes) = load_scene_with_notes(&path, &defaults).unwrap();
    assert!(notes.warnings.iter().any(|w| w.contains("orthographic")), "{:?}", notes.warnings);
    // A node that is its own child
    let mut doc = triangle_doc();
    doc.root.nodes[0].children = Some(vec![gltf_json::Index::new(0)]);
    let path = doc.write_glb(&dir, "cycle");
    assert_contains(&error_of(&path, &defaults), &["node 0"]);
    // Not glTF at all, and a .glb without its BIN chunk
    std::fs::write(dir.join("junk.glb"), b"glTF\x02\0\0\0junk").unwrap();
    assert_contains(&error_of(&dir.join("junk.glb"), &defaults), &["cannot read glTF"]);
    // A TOML scene's [[gltf]] error is located at its file value
    let toml = dir.join("scene.toml");
    std::fs::write(&toml, "[camera]\neye = [0, 1, 5]\nlook_at = [0, 0, 0]\nfov = 45\n[[gltf]]\nfile = \"nan.glb\"\n")
        .unwrap();
    let e = load_scene(&toml).unwrap_err().to_string();
    assert_contains(&e, &["scene.toml:6:8: ", "nan.glb", "accessor 0 (POSITION)"]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn command_line_renders_gltf_and_exits_2_on_bad_files() {
    let dir = common::temp_dir("cli");
    let path = feature_doc().write_glb(&dir, "features");
    let out = dir.join("out.png");
    let run = common::raywave()
        .args([
            "render",
            path.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
            "--width",
            "16",
            "--height",
            "16",
            "--no-cache",
        ])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{stdout}{}", String::from_utf8_lossy(&run.stderr));
    assert!(stdout.contains("camera: glTF camera 0 \"view\""), "{stdout}");
    assert!(out.is_file());
    let mut doc = triangle_doc();
    doc.root.extensions_required.push("KHR_draco_mesh_compression".into());
    let bad = doc.write_glb(&dir, "draco");
    let run = common::raywave().args(["render", bad.to_str().unwrap(), "-o", out.to_str().unwrap()]).output().unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("draco.glb") && stderr.contains("KHR_draco_mesh_compression"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    // `bench rays --mesh` races the file's triangles (fitted into the unit sphere) and
    // exports them for Embree.
    let export = dir.join("bench");
    let run = common::raywave()
        .args(["bench", "rays", "--mesh", path.to_str().unwrap(), "--rays", "4096", "--reps", "1"])
        .args(["--sets", "coherent", "--export", export.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let triangles = load_scene(&path).unwrap().triangle_count() + PYRAMID_FACES.len() / 3; // its second instance
    let header = std::fs::read_to_string(export.join("mesh-features-coherent.json")).unwrap();
    assert!(header.contains(&format!("\"triangles\": {triangles},")), "{header}");
    let vertices = std::fs::read(export.join("mesh-features.vertices.f32")).unwrap();
    let radius = vertices
        .chunks(12)
        .map(|v| Vec3::from_slice(&bytemuck::pod_collect_to_vec::<u8, f32>(v)).length())
        .fold(0.0f32, f32::max);
    assert!(radius <= 1.0 + 1e-5 && radius > 0.5, "fitted into the unit sphere: {radius}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn obj_with_mtl_renders_as_its_toml_twin() {
    // One OBJ file with three MTL materials (Phong, glass, a texture) against three OBJ
    // files with the documented [[material]] equivalents.
    let dir = common::temp_dir("mtl");
    let mtl = "newmtl plastic\nKd 0.2 0.6 0.9\nKs 0.3 0.3 0.3\nNs 20\n\
               newmtl water\nNi 1.33\nd 0.5\n\
               newmtl poster\nmap_Kd poster.png\n";
    std::fs::write(dir.join("things.mtl"), mtl).unwrap();
    std::fs::write(dir.join("poster.png"), checker_png()).unwrap();
    let mut obj_text = String::from("mtllib things.mtl\n");
    let mut base = 0;
    let mut twins = String::new();
    // (material, positions, triangles, offset)
    type Part<'a> = (&'a str, &'a [[f32; 3]], &'a [[u32; 3]], [f32; 3]);
    let parts: [Part; 3] = [
        ("plastic", &PYRAMID, &triples(&PYRAMID_FACES), [-1.0, 0.0, 0.0]),
        ("water", &OCTAHEDRON, &triples(&OCTAHEDRON_FACES), [0.5, 0.5, 1.0]),
        ("poster", &PANEL, &[[0, 1, 2], [0, 2, 3]], [-1.0, 0.2, 0.8]),
    ];
    for (name, positions, faces, at) in parts {
        let moved: Vec<[f32; 3]> = positions.iter().map(|p| [p[0] + at[0], p[1] + at[1], p[2] + at[2]]).collect();
        let uvs: Vec<[f32; 2]> = positions.iter().map(|p| [p[0] + 0.5, p[1]]).collect();
        let single = obj(&moved, Some(&uvs), faces);
        std::fs::write(dir.join(format!("{name}.obj")), &single).unwrap();
        twins += &format!("[[mesh]]\nfile = \"{name}.obj\"\nmaterial = \"{name}\"\n");
        // The same lines, renumbered, under usemtl in the one file.
        obj_text += &format!("usemtl {name}\n");
        for line in single.lines() {
            if let Some(face) = line.strip_prefix("f ") {
                let renumbered: Vec<String> = face
                    .split(' ')
                    .map(|v| {
                        let (a, b) = v.split_once('/').unwrap();
                        let (a, b): (u32, u32) = (a.parse().unwrap(), b.parse().unwrap());
                        format!("{}/{}", a + base, b + base)
                    })
                    .collect();
                obj_text += &format!("f {}\n", renumbered.join(" "));
            } else {
                obj_text += &format!("{line}\n");
            }
        }
        base += positions.len() as u32;
    }
    std::fs::write(dir.join("things.obj"), obj_text).unwrap();
    let head = "[camera]\neye = [0, 1, 4]\nlook_at = [0, 0.5, 0]\nfov = 50\n\
                [[light]]\nposition = [2, 3, 2]\nintensity = 20\n\
                [[material]]\nname = \"floor\"\nalbedo = [0.8, 0.8, 0.8]\n\
                [[plane]]\npoint = [0, 0, 0]\nnormal = [0, 1, 0]\nmaterial = \"floor\"\n";
    let with_mtl = dir.join("mtl.toml");
    std::fs::write(&with_mtl, format!("{head}[[mesh]]\nfile = \"things.obj\"\n")).unwrap();
    let twin = dir.join("twin.toml");
    let materials =
        "[[material]]\nname = \"plastic\"\nalbedo = [0.2, 0.6, 0.9]\nspecular = [0.3, 0.3, 0.3]\nexponent = 20\n\
                     [[material]]\nname = \"water\"\nior = 1.33\n\
                     [[material]]\nname = \"poster\"\nalbedo = [1, 1, 1]\ntexture = \"poster.png\"\n";
    std::fs::write(&twin, format!("{head}{materials}{twins}")).unwrap();
    let (a, b) = (load_scene(&with_mtl).unwrap(), load_scene(&twin).unwrap());
    assert_eq!(a.meshes.len(), 3);
    let image = render(&a, 32, 2);
    let differing = bits(&image).iter().zip(bits(&render(&b, 32, 2))).filter(|(x, y)| **x != *y).count();
    assert_eq!(differing, 0, "{differing} channels differ from the TOML twin");
    let lit = image.pixels.iter().filter(|p| p.iter().any(|&c| c > 0.0)).count();
    assert!(lit > 32 * 32 / 2, "{lit} lit pixels");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn ignored_properties_and_extensions_are_named_once_each() {
    let dir = common::temp_dir("warnings");
    let mut doc = triangle_doc();
    let normals = doc.accessor(bytemuck::cast_slice(&[[0.0f32, 0.0, 1.0]; 3]), 5126, "VEC3", 3);
    doc.root.meshes[0].primitives[0].attributes.insert(
        gltf_json::validation::Checked::Valid(gltf_json::mesh::Semantic::Normals),
        gltf_json::Index::new(normals),
    );
    doc.root.push(typed::<gltf_json::Image>(r#"{"uri":"unused.png"}"#));
    doc.root.push(typed::<gltf_json::Texture>(r#"{"source":0}"#));
    doc.material(
        r#"{"alphaMode":"BLEND","emissiveFactor":[1,0,0],"normalTexture":{"index":0},
            "pbrMetallicRoughness":{"baseColorFactor":[1,1,1,0.5],"metallicFactor":0},
            "extensions":{"KHR_materials_ior":{"ior":1.4}}}"#,
    );
    doc.root.meshes[0].primitives[0].material = Some(gltf_json::Index::new(0));
    doc.use_extension("KHR_materials_ior");
    doc.use_extension("KHR_texture_transform");
    // The same mesh twice: its warnings are still said once; a zero scale hides a third.
    doc.node(r#"{"mesh":0,"translation":[2,0,0]}"#, true);
    doc.node(r#"{"name":"hidden","mesh":0,"scale":[0,0,0]}"#, true);
    let path = doc.write_glb(&dir, "ignored");
    let (scene, notes) = load_scene_with_notes(&path, &GltfOptions::default()).unwrap();
    assert_eq!(scene.instances.len(), 2);
    for part in [
        "extension KHR_texture_transform ignored",
        "vertex normals (NORMAL) ignored",
        "material 0: alpha (alphaMode Blend, base alpha 0.5; surfaces are opaque) ignored",
        "material 0: normalTexture ignored",
        "material 0: emission (emissiveFactor, emissiveTexture) ignored",
        "material 0: KHR_materials_ior without transmission ignored",
        "node 2 \"hidden\": transform is singular",
    ] {
        let hits = notes.warnings.iter().filter(|w| w.contains(part)).count();
        assert_eq!(hits, 1, "{part:?} in {:#?}", notes.warnings);
    }
    assert!(notes.warnings.iter().all(|w| w.starts_with(&path.display().to_string())), "{:#?}", notes.warnings);
    std::fs::remove_dir_all(&dir).unwrap();
}
