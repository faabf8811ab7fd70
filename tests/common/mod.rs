//! Shared helpers of the GPU tests: a device context, the validation check, golden images.
#![allow(dead_code)]

use glam::{DQuat, DVec3, Vec3};
use raywave::gpu::{validation_error_count, Context, ContextOptions};
use raywave::output::Image;
use raywave::render::camera_params;
use raywave::scene::Scene;
use raywave::{Hit, Ray};
use std::path::{Path, PathBuf};

/// A context on the default device. Validation follows RAYWAVE_VALIDATION (on in CI).
pub fn context() -> Context {
    let ctx = Context::new(&ContextOptions::default()).expect("a Vulkan device (run ci/setup.sh)");
    if std::env::var("RAYWAVE_VALIDATION").is_ok_and(|v| v == "1") {
        assert!(ctx.validation_enabled(), "RAYWAVE_VALIDATION=1 but the layer is not on");
    }
    ctx
}

/// Fails the calling test if the validation layer reported any error in this process.
pub fn assert_no_validation_errors() {
    assert_eq!(validation_error_count(), 0, "the Vulkan validation layer reported errors (see stderr)");
}

/// The built `raywave` binary, to run as a user would.
pub fn raywave() -> std::process::Command {
    std::process::Command::new(env!("CARGO_BIN_EXE_raywave"))
}

/// A fresh temporary directory for one test of this test binary.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("raywave-{}-{name}-{}", env!("CARGO_CRATE_NAME"), std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The backends to test on this device: compute, and ray-query where the device has
/// VK_KHR_ray_query (else it says it skips it).
pub fn backends(ctx: &Context) -> Vec<raywave::scene::Backend> {
    use raywave::scene::Backend;
    if ctx.info().ray_query {
        vec![Backend::Compute, Backend::RayQuery]
    } else {
        eprintln!("ray-query backend skipped: device \"{}\" has no VK_KHR_ray_query", ctx.info().name);
        vec![Backend::Compute]
    }
}

/// Run `check` on `scene` under each of `backends`, then the validation check.
pub fn on_each_backend(ctx: &Context, scene: &mut Scene, check: impl Fn(&Context, &Scene)) {
    for backend in backends(ctx) {
        scene.settings.backend = backend;
        check(ctx, scene);
    }
    assert_no_validation_errors();
}

/// The example scenes under `scenes/` that the every-scene tests (backends, ray order)
/// trace, each a different mix of kinds.
pub const EXAMPLE_SCENES: &[&str] = &[
    "default.toml",
    "spheres.toml",
    "mesh.toml",
    "shapes.toml",
    "csg.toml",
    "blobs.toml",
    "implicit.toml",
    "instances.toml",
    "textured.toml",
    "whitted.toml",
    "analytic_plane.toml",
    "glass_spheres.toml",
];

pub fn scene(name: &str) -> raywave::scene::Scene {
    raywave::scene::load_scene(&root().join("scenes").join(name)).expect("example scene loads")
}

/// Compare an image with `tests/golden/NAME.png` by NVIDIA FLIP (mean error at most
/// `threshold`). RAYWAVE_BLESS=1 rewrites the reference instead. On failure writes
/// `NAME-actual.png` and `NAME-difference.png` (FLIP error map) beside the reference.
pub fn assert_golden(name: &str, image: &Image, threshold: f32) {
    let dir = root().join("tests").join("golden");
    let reference = dir.join(format!("{name}.png"));
    let actual = raywave::output::to_srgb8(image);
    if std::env::var("RAYWAVE_BLESS").is_ok_and(|v| v == "1") {
        raywave::output::save(image, &reference).unwrap();
        eprintln!("blessed {}", reference.display());
        return;
    }
    let expected = image::open(&reference)
        .unwrap_or_else(|e| panic!("{}: {e} (RAYWAVE_BLESS=1 creates it)", reference.display()))
        .to_rgb8();
    assert_eq!((expected.width(), expected.height()), (image.width, image.height), "{name}: size differs");
    let ref_flip = nv_flip::FlipImageRgb8::with_data(image.width, image.height, expected.as_raw());
    let test_flip = nv_flip::FlipImageRgb8::with_data(image.width, image.height, &actual);
    let error = nv_flip::flip(ref_flip, test_flip, nv_flip::DEFAULT_PIXELS_PER_DEGREE);
    let mean = nv_flip::FlipPool::from_image(&error).mean();
    eprintln!("{name}: FLIP mean {mean:.5} (threshold {threshold})");
    if mean > threshold {
        raywave::output::save(image, &with_suffix(&reference, "actual")).unwrap();
        let map = error.apply_color_lut(&nv_flip::magma_lut());
        image::RgbImage::from_raw(image.width, image.height, map.to_vec())
            .unwrap()
            .save(with_suffix(&reference, "difference"))
            .unwrap();
        panic!("{name}: FLIP mean {mean:.5} exceeds {threshold}; see {name}-actual.png and {name}-difference.png");
    }
}

fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let stem = path.file_stem().unwrap().to_string_lossy();
    path.with_file_name(format!("{stem}-{suffix}.png"))
}

/// splitmix64 (Steele, Lea, Flood 2014): a small seeded generator for test rays and shapes.
pub struct Rng(pub u64);

impl Rng {
    /// A uniform number in [0, 1).
    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9e3779b97f4a7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58476d1ce4e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d049bb133111eb);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.next()
    }

    /// A uniform point in the ball of radius r.
    pub fn in_ball(&mut self, r: f64) -> DVec3 {
        loop {
            let p = DVec3::new(self.next(), self.next(), self.next()) * 2.0 - 1.0;
            if p.length_squared() <= 1.0 {
                return p * r;
            }
        }
    }

    /// A uniform unit vector.
    pub fn unit(&mut self) -> DVec3 {
        loop {
            let p = DVec3::new(self.range(-1.0, 1.0), self.range(-1.0, 1.0), self.range(-1.0, 1.0));
            let l = p.length_squared();
            if l > 1e-6 && l <= 1.0 {
                return p / l.sqrt();
            }
        }
    }

    /// A uniformly random rotation (Shoemake's method).
    pub fn rotation(&mut self) -> DQuat {
        let (u1, u2, u3) =
            (self.next(), self.range(0.0, std::f64::consts::TAU), self.range(0.0, std::f64::consts::TAU));
        let (a, b) = ((1.0 - u1).sqrt(), u1.sqrt());
        DQuat::from_xyzw(a * u2.sin(), a * u2.cos(), b * u3.sin(), b * u3.cos()).normalize()
    }
}

/// A scene with one grey material, a 4x4 camera and nothing else: tests add objects.
pub fn empty_scene() -> Scene {
    Scene::empty()
}

/// The pixel-centre camera ray of pixel (x, y), in f64, as generate.wgsl builds it.
pub fn pixel_ray(scene: &Scene, x: u32, y: u32) -> (DVec3, DVec3) {
    let c = camera_params(scene, scene.camera.width, scene.camera.height);
    let v = |a: [f32; 3]| DVec3::new(a[0] as f64, a[1] as f64, a[2] as f64);
    let sx = 2.0 * (x as f64 + 0.5) / c.width as f64 - 1.0;
    let sy = 2.0 * (y as f64 + 0.5) / c.height as f64 - 1.0;
    (v(c.eye), (v(c.forward) + sx * v(c.right) - sy * v(c.up)).normalize())
}

/// A ray from o along d (not normalised), over (0, inf).
pub fn to_ray(o: DVec3, d: DVec3) -> Ray {
    Ray { origin: o.as_vec3().to_array(), tmin: 0.0, dir: d.as_vec3().to_array(), tmax: f32::INFINITY }
}

/// scenes/meshes/torus_knot.obj (576 triangles) alone, in BVH layout `layout` ("bvh2",
/// "cwbvh"), for the query API.
pub fn torus_knot_scene(layout: &str) -> Scene {
    let src = format!(
        "[camera]\neye = [0, 0, 5]\nlook_at = [0, 0, 0]\nfov = 40\n\n[render]\nbvh_layout = \"{layout}\"\n\n\
         [[material]]\nname = \"m\"\nalbedo = [1, 1, 1]\n\n[[mesh]]\nfile = \"meshes/torus_knot.obj\"\nmaterial = \"m\"\n"
    );
    raywave::scene::parse_scene(&src, &root().join("scenes/torus_knot.toml")).unwrap()
}

/// Two tracers of one scene (`torus_knot_scene`) give the same closest and any hits, bit for
/// bit, to 20 000 random rays from a shell of radius 5-7 at the unit ball (seed `seed`).
pub fn assert_traces_alike(a: &raywave::Tracer, b: &raywave::Tracer, seed: u64, what: &str) {
    let mut rng = Rng(seed);
    let rays: Vec<_> = (0..20_000)
        .map(|_| {
            let o = rng.in_ball(1.0) + rng.unit() * 6.0;
            to_ray(o, rng.in_ball(1.5) - o)
        })
        .collect();
    let (x, y) = (a.trace(&rays).unwrap(), b.trace(&rays).unwrap());
    assert!(x.iter().filter(|h| h.is_hit()).count() > 1000, "the rays find the mesh");
    assert!(x == y, "{what}: closest hits differ");
    assert_eq!(a.occluded(&rays).unwrap(), b.occluded(&rays).unwrap(), "{what}: any hits differ");
    assert_no_validation_errors();
}

/// Whether no field of a hit is NaN.
pub fn no_nan(hit: &Hit) -> bool {
    let h = *hit;
    [h.t, h.u, h.v].iter().chain(&h.point).chain(&h.normal).all(|x| !x.is_nan())
}

/// Where the line o + t d meets the torus of radii (big, small) about the y axis: its
/// t values in increasing order (in entry and exit pairs), from the quartic in the
/// distance s along the unit direction from the closest approach to the centre, solved
/// in f64 by `poly_roots`.
pub fn torus_line_roots(o: DVec3, d: DVec3, big: f64, small: f64) -> Vec<f64> {
    let line = raywave::measure::extremes::torus_line(o, d, big, small);
    line.roots.iter().map(|s| line.t0 + s / line.dl).collect()
}

/// Real roots in [lo, hi] of a polynomial (the extremes suite's reference serves here too).
#[allow(unused_imports)] // not every test binary uses it
pub use raywave::measure::extremes::poly_roots;

/// Whether the ray (o, d) passes within `delta` of a silhouette or of an edge between parts:
/// some sideways shift of its origin by delta (8 directions about d) changes the reference's
/// answer (hit or miss, the part hit, t by more than 50 delta along d, the normal by 0.05).
/// `reference(origin)` is the exact (t, normal, part) of the ray from `origin` along d.
pub fn near_silhouette<P: PartialEq>(
    o: DVec3,
    d: DVec3,
    delta: f64,
    reference: impl Fn(DVec3) -> Option<(f64, DVec3, P)>,
) -> bool {
    let expected = reference(o);
    let side = d.normalize().any_orthonormal_pair(); // (glam wants a unit vector)
    (0..8).any(|k| {
        let angle = k as f64 * std::f64::consts::FRAC_PI_4;
        let shift = (side.0 * angle.cos() + side.1 * angle.sin()) * delta;
        match (reference(o + shift), &expected) {
            (None, None) => false,
            (Some(a), Some(b)) => {
                a.2 != b.2 || (a.0 - b.0).abs() * d.length() > 50.0 * delta || (a.1 - b.1).length() > 0.05
            }
            _ => true,
        }
    })
}

/// Render an example scene of scenes/ at a reduced size (the golden references' size) with
/// `spp` samples, checking that the validation layer saw nothing.
pub fn render_example(name: &str, width: u32, height: u32, spp: u32) -> Image {
    use raywave::render::{RenderOptions, Renderer};
    let ctx = context();
    let scene = scene(name);
    let mut renderer = Renderer::new(&ctx, &scene, Default::default()).unwrap();
    let options = RenderOptions { width, height, spp, ..RenderOptions::from_scene(&scene) };
    let (image, _) = renderer.render(&options).unwrap();
    assert_no_validation_errors();
    image
}

/// What `compare_with_reference` counted: rays traced, rays compared (not near a
/// silhouette), and hits among those.
#[derive(Default, Debug)]
pub struct Compared {
    pub rays: usize,
    pub compared: usize,
    pub hits: usize,
}

/// The exact (t, normal, part) of a ray (origin, dir), or None for a miss.
pub type Exact<P> = Option<(f64, DVec3, P)>;

/// Traces `rays` at `scene` (one object: id 0, material 0), closest and any hit, and
/// compares each ray with `reference` unless it passes within `delta` of a silhouette
/// (`near_silhouette`) or `skip(o, d, &expected)` says so: no NaN; closest and any hit
/// agree; hit or miss as the reference says; on a hit t within 1e-4 relative and the point
/// on the ray within 1e-4 t |d|, then `check_hit(ray, hit, o, t, normal, part)` for the
/// suite's own checks (normals, parts).
#[allow(clippy::too_many_arguments)]
pub fn compare_with_reference<P: PartialEq + std::fmt::Debug>(
    ctx: &Context,
    scene: &Scene,
    rays: &[Ray],
    delta: f64,
    counts: &mut Compared,
    reference: impl Fn(DVec3, DVec3) -> Exact<P>,
    skip: impl Fn(DVec3, DVec3, &Exact<P>) -> bool,
    mut check_hit: impl FnMut(&Ray, &Hit, DVec3, f64, DVec3, &P),
) {
    let tracer = raywave::Tracer::new(ctx, scene, raywave::bvh::BvhPreset::default()).unwrap();
    let hits = tracer.trace(rays).unwrap();
    let occluded = tracer.occluded(rays).unwrap();
    for ((ray, hit), &blocked) in rays.iter().zip(&hits).zip(&occluded) {
        counts.rays += 1;
        assert!(no_nan(hit), "NaN in {hit:?} for {ray:?}");
        let o = Vec3::from(ray.origin).as_dvec3();
        let d = Vec3::from(ray.dir).as_dvec3();
        let expected = reference(o, d);
        if skip(o, d, &expected) || near_silhouette(o, d, delta, |o| reference(o, d)) {
            continue;
        }
        counts.compared += 1;
        assert_eq!(hit.is_hit(), blocked, "closest and any hit disagree for {ray:?}");
        match expected {
            Some((t, normal, part)) => {
                assert!(hit.is_hit(), "ray {ray:?} should hit (part {part:?}) at t = {t}");
                assert!(((hit.t as f64) - t).abs() <= 1e-4 * t, "t = {} vs {t} (part {part:?}), {ray:?}", hit.t);
                let p = Vec3::from(hit.point).as_dvec3();
                assert!((p - (o + t * d)).length() <= 1e-4 * t * d.length(), "hit point {p} vs {}", o + t * d);
                assert_eq!((hit.object, hit.material), (0, 0));
                check_hit(ray, hit, o, t, normal, &part);
                counts.hits += 1;
            }
            None => assert!(!hit.is_hit(), "ray {ray:?} should miss, got t = {}", hit.t),
        }
    }
}

/// Whether RAYWAVE_HEAVY=1 asks for the full counts of the robustness suites.
pub fn heavy() -> bool {
    std::env::var("RAYWAVE_HEAVY").is_ok_and(|v| v == "1")
}

static REPORT_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Print a section of a report; with RAYWAVE_REPORT=FILE, also replace that section of
/// FILE (between `<!-- name -->` and `<!-- /name -->`, which must be there) by `markdown`
/// and a line naming the counts it was measured with (`heavy`).
pub fn report(name: &str, markdown: &str) {
    let _guard = REPORT_LOCK.lock().unwrap_or_else(|e| e.into_inner());
    eprintln!("== {name}\n{markdown}");
    let Ok(path) = std::env::var("RAYWAVE_REPORT") else { return };
    let path = root().join(path);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let (open, close) = (format!("<!-- {name} -->\n"), format!("<!-- /{name} -->"));
    let start = text.find(&open).unwrap_or_else(|| panic!("{} has no {open}", path.display())) + open.len();
    let end = text[start..].find(&close).unwrap_or_else(|| panic!("{} has no {close}", path.display())) + start;
    let counts = if heavy() { "RAYWAVE_HEAVY=1 counts" } else { "default (CI) counts" };
    let body = format!("{markdown}\n_Measured with the {counts}._\n");
    std::fs::write(&path, format!("{}{body}{}", &text[..start], &text[end..])).unwrap();
}
