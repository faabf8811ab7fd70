//! Benchmarks behind `raywave bench` (see docs/benchmarks.md): closest-hit throughput of
//! the intersect kernel on generated UV spheres, BVH build time, GPU memory per triangle
//! and the cold start of `raywave render`. `bench rays --export DIR` writes the meshes,
//! the rays and raywave's hits as raw little-endian files with a JSON header per ray set,
//! so that `bench/embree_bench.py` traces exactly the same rays with Embree.

use crate::bvh::{self, BvhPreset};
use crate::gpu::Context;
use crate::layout::{Ray, NO_HIT};
use crate::scene::{Backend, BvhLayout, Precision, Scene};
use crate::Tracer;
use anyhow::{bail, ensure, Context as _, Result};
use glam::Vec3;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use super::workloads::*;

/// Arguments of `raywave bench`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    #[command(subcommand)]
    command: BenchCommand,
}

#[derive(clap::Subcommand, Debug)]
enum BenchCommand {
    /// Closest-hit throughput (Mrays/s) on UV spheres, coherent and incoherent rays.
    Rays(RaysArgs),
    /// BVH build time on the CPU (obvhs build and flattening into the GPU layout).
    Build(BuildArgs),
    /// GPU memory of a UV sphere's scene buffers, per triangle.
    Memory(MemoryArgs),
    /// Time from process start to written PNG of `raywave render`, cold and warm caches.
    ColdStart(ColdStartArgs),
    /// The Whitted scene at several spp and depths: time, rays per second, queue memory.
    Whitted(WhittedArgs),
    /// Closest-hit throughput per shape kind (one shape of radius about 1 at the origin),
    /// CSG, blobs and implicit surfaces included.
    Shapes(ShapesArgs),
    /// f32 against f64 ray-primitive tests on the same rays: time, disagreements, and the
    /// distribution of hit-point differences.
    Precision(super::precision::PrecisionArgs),
    /// The extremes suite (far, tiny, grazing and badly scaled rays) in every precision,
    /// ray-origin and triangle-test setting: its wrong answers against its device time,
    /// with the Pareto front (robustness.md, robustness.png).
    Robustness(super::robustness::RobustnessArgs),
    /// 1,000 instances of one UV sphere (a two-level BVH): scene bytes, bytes per
    /// instance, BVH build time and closest-hit throughput.
    Instances(InstancesArgs),
    /// `raywave tradeoff` over every scene of a folder (scenes/ by default), with a summary.
    Tradeoff(super::tradeoff::FolderArgs),
    /// Composed pipelines against everything-enabled ones: SPIR-V size, compile and trace
    /// time; scene bytes per primitive kind.
    Composition(super::specialisation::CompositionArgs),
    /// Adaptive against uniform sampling at equal FLIP on every scene of a folder
    /// (docs/adaptive.md).
    Adaptive(super::adaptive::AdaptiveArgs),
    /// BVH build, GPU memory and time per ray against triangle count (10^3..10^7), and
    /// time per pixel against image size; tables, CSV and a log-log plot.
    Scaling(super::scaling::ScalingArgs),
}

#[derive(clap::Args, Debug)]
struct ShapesArgs {
    /// Rays per set, rounded to a square image as in `bench rays`.
    #[arg(long, default_value_t = 1_000_000)]
    rays: usize,
    /// Timed repetitions of each (shape, ray set).
    #[arg(long, default_value_t = 5)]
    reps: usize,
    /// Arithmetic of the ray-primitive tests, comma-separated (f32, f64): one row each,
    /// their repetitions alternating, with the time against the first.
    #[arg(long, value_name = "P,...", value_delimiter = ',', default_values_t = [Precision::F32])]
    precision: Vec<Precision>,
    #[command(flatten)]
    gpu: DeviceArgs,
}

#[derive(clap::Args, Debug)]
struct InstancesArgs {
    /// Triangles of the instanced UV sphere (about).
    #[arg(long, default_value_t = 100_000)]
    tris: usize,
    /// Instances, on a cubic grid filling the benchmark bounds [-1, 1]^3.
    #[arg(long, default_value_t = 1000)]
    instances: usize,
    #[command(flatten)]
    sets: RaySetArgs,
    #[command(flatten)]
    gpu: DeviceArgs,
}

#[derive(clap::Args, Debug)]
struct WhittedArgs {
    /// Scene to render (the classic Whitted scene by default).
    #[arg(long, default_value = "scenes/whitted.toml")]
    scene: PathBuf,
    /// Samples per pixel, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [1, 4, 16])]
    spp: Vec<u32>,
    /// Recursion depths, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [1, 3, 10])]
    depths: Vec<u32>,
    /// Image size.
    #[arg(long, default_value_t = 640)]
    width: u32,
    #[arg(long, default_value_t = 480)]
    height: u32,
    /// Timed repetitions of each setting (after one untimed warm-up render).
    #[arg(long, default_value_t = 3)]
    reps: usize,
    /// Also report the queue memory of a 1920x1080 render at the deepest depth.
    #[arg(long, default_value_t = true)]
    hd_memory: bool,
    /// Ray-origin strategies to compare, comma-separated (error-bounds, epsilon[=VALUE]);
    /// each setting renders with each in turn.
    #[arg(long, value_delimiter = ',', default_values_t = [crate::scene::RayOrigin::ErrorBounds])]
    ray_origin: Vec<crate::scene::RayOrigin>,
    /// Threads per workgroup of every kernel, comma-separated; each setting renders with
    /// each strategy and size in turn.
    #[arg(long, value_name = "N,...", value_delimiter = ',', value_parser = crate::scene::parse_workgroup_size, default_values_t = [crate::scene::DEFAULT_WORKGROUP_SIZE])]
    workgroup_size: Vec<u32>,
    #[command(flatten)]
    gpu: DeviceArgs,
}

#[derive(clap::Args, Debug)]
struct RaysArgs {
    /// Triangle counts of the UV spheres, comma-separated (each rounded to a UV sphere's count).
    #[arg(long, value_name = "N,...", value_delimiter = ',', default_values_t = [100_000, 1_000_000])]
    tris: Vec<usize>,
    /// A mesh file to trace instead of the UV spheres: OBJ, PLY or glTF (every mesh and
    /// instance of its scene, in world space). It is moved and scaled so that its bounding
    /// sphere is the unit sphere the ray sets aim at, and exported so (for Embree).
    #[arg(long, value_name = "FILE", conflicts_with = "tris")]
    mesh: Option<PathBuf>,
    #[command(flatten)]
    sets: RaySetArgs,
    /// Write meshes, rays, raywave's hits and figures to this folder (for bench/embree_bench.py);
    /// the figures of the first --bvh-layout.
    #[arg(long, value_name = "DIR")]
    export: Option<PathBuf>,
    /// Layouts of the triangles' BVH, comma-separated (bvh2, cwbvh): one row each, their
    /// repetitions alternating.
    #[arg(long, value_name = "LAYOUT,...", value_delimiter = ',', default_values_t = [BvhLayout::Bvh2])]
    bvh_layout: Vec<BvhLayout>,
    /// Threads per workgroup of the intersect kernel, comma-separated: one row per layout
    /// and size, their repetitions alternating.
    #[arg(long, value_name = "N,...", value_delimiter = ',', value_parser = crate::scene::parse_workgroup_size, default_values_t = [crate::scene::DEFAULT_WORKGROUP_SIZE])]
    workgroup_size: Vec<u32>,
    /// Backends, comma-separated (compute, ray-query: the driver's acceleration structures):
    /// one row each (ray-query once, whatever the layouts), their repetitions alternating.
    /// --export writes each backend's figures (ray-query's sets named NAME-ray-query).
    #[arg(long, value_name = "BACKEND,...", value_delimiter = ',', default_values_t = [Backend::Compute])]
    backend: Vec<Backend>,
    /// Orders to trace the rays in, comma-separated (sorted: raywave's reordering, the
    /// default of every query; given: the set's own order): one row each, their
    /// repetitions alternating. --export writes the first order's figures.
    #[arg(long, value_name = "ORDER,...", value_delimiter = ',', default_values_t = [RayOrder::Sorted])]
    ray_order: Vec<RayOrder>,
    #[command(flatten)]
    gpu: DeviceArgs,
}

/// The order a query's rays are traced in (`Tracer::reorder`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum RayOrder {
    /// Sorted by `crate::reorder` (octant, entry and exit cells).
    Sorted,
    /// As given.
    Given,
}

impl std::fmt::Display for RayOrder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if *self == RayOrder::Sorted { "sorted" } else { "given" })
    }
}

#[derive(clap::Args, Debug)]
struct BuildArgs {
    /// Triangle count of the UV sphere.
    #[arg(long, default_value_t = 1_000_000)]
    tris: usize,
    /// Builds to time.
    #[arg(long, default_value_t = 5)]
    reps: usize,
    /// BVH builder preset.
    #[arg(long, value_enum, default_value_t = BvhPreset::MediumBuild)]
    bvh: BvhPreset,
    /// Layout of the BVH built: bvh2 or cwbvh (obvhs's CWBVH and its re-quantization).
    #[arg(long, value_name = "bvh2|cwbvh", default_value_t = BvhLayout::Bvh2)]
    bvh_layout: BvhLayout,
    /// Backends, comma-separated: compute (our BVH, on the host) and ray-query (the
    /// driver's acceleration structures, built on the device): one row each, alternating.
    #[arg(long, value_name = "BACKEND,...", value_delimiter = ',', default_values_t = [Backend::Compute])]
    backend: Vec<Backend>,
    /// Device index or part of its name, for the ray-query backend.
    #[arg(long)]
    device: Option<String>,
}

#[derive(clap::Args, Debug)]
struct MemoryArgs {
    /// Triangle counts of the UV spheres, comma-separated.
    #[arg(long, value_name = "N,...", value_delimiter = ',', default_values_t = [100_000, 1_000_000])]
    tris: Vec<usize>,
    /// Layouts of the triangles' BVH, comma-separated (bvh2, cwbvh): one row each.
    #[arg(long, value_name = "LAYOUT,...", value_delimiter = ',', default_values_t = [BvhLayout::Bvh2])]
    bvh_layout: Vec<BvhLayout>,
    #[command(flatten)]
    gpu: DeviceArgs,
}

#[derive(clap::Args, Debug)]
struct ColdStartArgs {
    /// Timed runs per cache state.
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// Device index or part of its name, passed on to `raywave render`.
    #[arg(long)]
    device: Option<String>,
}

pub fn run(args: &BenchArgs) -> Result<()> {
    match &args.command {
        BenchCommand::Rays(a) => rays(a),
        BenchCommand::Build(a) => build(a),
        BenchCommand::Memory(a) => memory(a),
        BenchCommand::ColdStart(a) => cold_start(a),
        BenchCommand::Whitted(a) => whitted(a),
        BenchCommand::Instances(a) => instances(a),
        BenchCommand::Shapes(a) => shapes(a),
        BenchCommand::Precision(a) => super::precision::precision(a),
        BenchCommand::Robustness(a) => super::robustness::run(a),
        BenchCommand::Tradeoff(a) => super::tradeoff::bench(a),
        BenchCommand::Composition(a) => super::specialisation::run(a),
        BenchCommand::Scaling(a) => super::scaling::run(a),
        BenchCommand::Adaptive(a) => super::adaptive::run(a),
    }
}

/// Closest-hit Mrays/s for a scene of one shape of each kind, coherent and incoherent rays
/// (the `bench rays` sets, aimed at the unit ball around the origin).
fn shapes(args: &ShapesArgs) -> Result<()> {
    use crate::scene::{Shape, ShapeKind, Sphere};
    let ctx = args.gpu.context()?;
    println!("Closest-hit throughput per shape kind, {} timed reps per set, on {}", args.reps, ctx.info().name);
    let side = (args.rays as f64).sqrt().round().max(1.0) as usize;
    let kinds: [(&str, Option<ShapeKind>); 7] = [
        ("sphere (world space)", None),
        ("sphere (transformed)", Some(ShapeKind::Sphere)),
        ("disk", Some(ShapeKind::Disk)),
        ("box", Some(ShapeKind::Box)),
        ("cylinder", Some(ShapeKind::Cylinder)),
        ("cone", Some(ShapeKind::Cone)),
        ("torus", Some(ShapeKind::Torus { major_radius: 0.7, minor_radius: 0.3 })),
    ];
    // A slight rotation, so that no shape is axis-aligned with the rays.
    let turn = glam::DAffine3::from_axis_angle(glam::DVec3::new(1.0, 1.0, 0.0).normalize(), 0.3);
    let empty = no_objects;
    let mut scenes: Vec<(String, Scene)> = kinds
        .into_iter()
        .map(|(name, kind)| {
            let mut scene = empty();
            match kind {
                None => scene.spheres.push(Sphere { center: Vec3::ZERO, radius: 1.0, material: 0 }),
                Some(kind) => scene.shapes.push(Shape { kind, transform: turn, material: 0 }),
            }
            (name.to_string(), scene)
        })
        .collect();
    scenes.extend(composite_shapes(turn));
    let mut rows = Vec::new();
    for (name, scene) in scenes {
        let tracers = args
            .precision
            .iter()
            .map(|&precision| {
                let mut scene = scene.clone();
                scene.settings.precision = precision;
                Tracer::new(&ctx, &scene, args.gpu.bvh)
            })
            .collect::<std::result::Result<Vec<_>, _>>()?;
        let tracers: Vec<&Tracer> = tracers.iter().collect();
        for set in [RaySet::Coherent, RaySet::Incoherent] {
            let rays = make_rays(set, side, 1);
            let runs = measure_alternating(&tracers, &rays, args.reps)?;
            // The trace as a query pays it: the host's reordering and the device time.
            let base = median(&runs[0].traced());
            for (precision, t) in args.precision.iter().zip(&runs) {
                let traced = t.traced();
                rows.push(vec![
                    name.to_string(),
                    set.name().to_string(),
                    precision.to_string(),
                    format!("{:.3}", t.hit_count() as f64 / t.rays as f64),
                    format!("{:.2}", t.mrays(median(&traced))),
                    format!("{:.2}", t.mrays(min(&traced))),
                    format!("{:.2}", median(&traced) / base),
                    format!("{:.1}", t.first_dispatch * 1e3),
                ]);
            }
        }
    }
    print_table(
        &[
            "shape",
            "rays",
            "precision",
            "hit fraction",
            "Mrays/s median", // rays / (host reorder + device time)
            "at the fastest rep",
            "time / first precision's",
            "first dispatch ms",
        ],
        &rows,
    );
    Ok(())
}

/// The benchmark's lights, camera and material, no objects.
fn no_objects() -> Scene {
    let mut scene = mesh_scene(Vec::new(), Vec::new());
    scene.meshes.clear();
    scene
}

/// The composite kinds for `bench shapes`, each about the unit ball in size: a CSG die
/// (box and sphere intersected, minus a sphere), a five-ball blob, and implicit surfaces
/// (the tanglecube by interval subdivision, a gyroid cut to a cube, a torus distance
/// function by Lipschitz steps).
fn composite_shapes(turn: glam::DAffine3) -> Vec<(String, Scene)> {
    use crate::scene::{implicit, Ball, Blob, Csg, CsgNode, CsgOp, Implicit, ShapeKind};
    use glam::{DAffine3, DVec3};
    let empty = no_objects;
    let sphere = |r: f64, c: DVec3| CsgNode::Shape {
        kind: ShapeKind::Sphere,
        transform: turn * DAffine3::from_scale_rotation_translation(DVec3::splat(r), glam::DQuat::IDENTITY, c),
    };
    let op = |op, left, right| CsgNode::Op { op, left: Box::new(left), right: Box::new(right) };
    let rounded = op(
        CsgOp::Intersection,
        CsgNode::Shape { kind: ShapeKind::Box, transform: turn * DAffine3::from_scale(DVec3::splat(0.7)) },
        sphere(0.95, DVec3::ZERO),
    );
    let die = op(CsgOp::Difference, rounded, sphere(0.3, DVec3::new(0.0, 0.0, 0.75)));
    let mut csg = empty();
    csg.csgs.push(Csg { root: die, material: 0 });
    let ball = |x: f32, y: f32, z: f32, radius: f32| Ball { center: Vec3::new(x, y, z), radius, weight: 1.0 };
    let mut blob = empty();
    blob.blobs.push(Blob {
        balls: vec![
            ball(-0.5, 0.0, 0.0, 0.7),
            ball(0.4, 0.2, 0.0, 0.6),
            ball(0.0, -0.4, 0.3, 0.5),
            ball(0.2, 0.5, -0.2, 0.5),
            ball(-0.2, 0.1, 0.5, 0.4),
        ],
        threshold: 0.3,
        transform: turn,
        material: 0,
    });
    let surface = |text: &str, bound: f32, scale: f64, lipschitz: Option<f32>| {
        let mut scene = empty();
        scene.implicits.push(Implicit {
            expr: implicit::parse(text).expect("a valid expression"),
            text: text.to_string(),
            bounds: (Vec3::splat(-bound), Vec3::splat(bound)),
            lipschitz,
            transform: turn * DAffine3::from_scale(DVec3::splat(scale)),
            material: 0,
        });
        scene
    };
    vec![
        ("CSG die".to_string(), csg),
        ("blob (5 balls)".to_string(), blob),
        (
            "implicit: tanglecube (intervals)".to_string(),
            surface("x^4 + y^4 + z^4 - 5*(x^2 + y^2 + z^2) + 11.8", 3.0, 0.4, None),
        ),
        (
            "implicit: gyroid in a cube (intervals)".to_string(),
            surface(
                "max(sin(x)*cos(y) + sin(y)*cos(z) + sin(z)*cos(x), max(abs(x), abs(y), abs(z)) - 3)",
                3.1,
                0.25,
                None,
            ),
        ),
        (
            "implicit: torus distance (Lipschitz)".to_string(),
            surface("sqrt((sqrt(x^2 + z^2) - 0.7)^2 + y^2) - 0.3", 1.1, 1.0, Some(1.0)),
        ),
    ]
}

/// Median render time of the Whitted scene per (spp, depth), with rays per second from
/// the render's own count (camera, secondary and shadow-ray slots) and device time.
fn whitted(args: &WhittedArgs) -> Result<()> {
    let scene = crate::scene::load_scene(&args.scene)?;
    let ctx = args.gpu.context_for(&scene)?;
    let mut renderers = Vec::new();
    for &origin in &args.ray_origin {
        for &threads in &args.workgroup_size {
            let mut scene = scene.clone();
            scene.settings.ray_origin = origin;
            scene.settings.workgroup_size = threads;
            renderers.push(((origin, threads), crate::render::Renderer::new(&ctx, &scene, args.gpu.bvh)?));
        }
    }
    println!("{} at {}x{} on {}", args.scene.display(), args.width, args.height, ctx.info().name);
    println!("| spp | depth | ray origin | workgroup | median s | min s | rays | secondary | Mrays/s | queues MiB |");
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for &spp in &args.spp {
        for &depth in &args.depths {
            let mut options = crate::render::RenderOptions::from_scene(&scene);
            (options.width, options.height, options.spp, options.max_depth) = (args.width, args.height, spp, depth);
            for (_, renderer) in &mut renderers {
                renderer.render(&options)?; // warm-up: the driver compiles at the first dispatch
            }
            // Strategies alternate within each repetition, so load changes hit them alike.
            let mut times = vec![Vec::new(); renderers.len()];
            let mut last = vec![None; renderers.len()];
            for _ in 0..args.reps.max(1) {
                for (k, (_, renderer)) in renderers.iter_mut().enumerate() {
                    let (_, stats) = renderer.render(&options)?;
                    times[k].push(stats.trace.as_secs_f64());
                    last[k] = Some(stats);
                }
            }
            for (k, ((origin, threads), _)) in renderers.iter().enumerate() {
                let stats = last[k].expect("at least one rep");
                let med = median(&times[k]);
                println!(
                    "| {spp} | {depth} | {origin} | {threads} | {med:.3} | {:.3} | {} | {} | {:.2} | {:.1} |",
                    times[k].iter().cloned().fold(f64::INFINITY, f64::min),
                    stats.rays,
                    stats.secondary_rays,
                    stats.rays as f64 / med / 1e6,
                    stats.working_bytes as f64 / 1048576.0
                );
            }
        }
    }
    if args.hd_memory {
        let depth = args.depths.iter().copied().max().unwrap_or(10);
        let mut options = crate::render::RenderOptions::from_scene(&scene);
        (options.width, options.height, options.spp, options.max_depth) = (1920, 1080, 1, depth);
        let (_, stats) = renderers[0].1.render(&options)?;
        println!(
            "1920x1080, depth {depth}, 1 spp: queues {:.1} MiB (deepest level reached {}), trace {:.3} s",
            stats.working_bytes as f64 / 1048576.0,
            stats.deepest,
            stats.trace.as_secs_f64()
        );
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// bench rays: the export's files (a JSON header per ray set, raw little-endian arrays)

/// A JSON string literal.
fn json_str(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// A JSON array of numbers (non-finite values as null).
fn json_nums(values: &[f64]) -> String {
    let items: Vec<String> =
        values.iter().map(|v| if v.is_finite() { format!("{v:e}") } else { "null".into() }).collect();
    format!("[{}]", items.join(", "))
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

fn f32_le(values: impl IntoIterator<Item = f32>) -> Vec<u8> {
    values.into_iter().flat_map(f32::to_le_bytes).collect()
}

fn u32_le(values: impl IntoIterator<Item = u32>) -> Vec<u8> {
    values.into_iter().flat_map(u32::to_le_bytes).collect()
}

/// The triangles and vertices of a mesh as exported.
struct ExportedMesh {
    name: String,  // "sphere-<requested triangles>": the prefix of its files and of its ray sets
    label: String, // "100k tris"
    triangles: usize,
    vertices: usize,
    vertices_file: String,
    indices_file: String,
}

fn export_mesh(dir: &Path, name: &str, label: &str, scene: &Scene) -> Result<ExportedMesh> {
    let mesh = &scene.meshes[0];
    let exported = ExportedMesh {
        label: label.to_string(),
        triangles: mesh.indices.len(),
        vertices: mesh.positions.len(),
        vertices_file: format!("{name}.vertices.f32"),
        indices_file: format!("{name}.indices.u32"),
        name: name.to_string(),
    };
    write_file(&dir.join(&exported.vertices_file), &f32_le(mesh.positions.iter().flat_map(|p| p.to_array())))?;
    write_file(&dir.join(&exported.indices_file), &u32_le(mesh.indices.iter().flatten().copied()))?;
    Ok(exported)
}

/// The name of a mesh file's export: "mesh-" and its file stem, each character other
/// than a letter, digit, '-' or '_' replaced by '_' (ci/bench.sh writes the same).
pub(crate) fn mesh_export_name(path: &Path) -> String {
    let stem = path.file_stem().map_or_else(|| "mesh".into(), |s| s.to_string_lossy().into_owned());
    let clean: String =
        stem.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect();
    format!("mesh-{clean}")
}

/// A mesh file's triangles, moved and scaled so that their bounds' bounding sphere is the
/// sphere of radius SPHERE_RADIUS about the origin (where the ray sets aim).
fn fitted_mesh(path: &Path) -> Result<(Vec<Vec3>, Vec<[u32; 3]>)> {
    let mesh = crate::scene::load_mesh_file(path)?;
    let (lo, hi) =
        mesh.positions.iter().fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
    let (centre, radius) = ((lo.as_dvec3() + hi.as_dvec3()) * 0.5, (hi.as_dvec3() - lo.as_dvec3()).length() * 0.5);
    ensure!(radius > 0.0 && radius.is_finite(), "{}: the mesh has no extent", path.display());
    let scale = SPHERE_RADIUS as f64 / radius;
    let positions = mesh.positions.iter().map(|p| ((p.as_dvec3() - centre) * scale).as_vec3()).collect();
    Ok((positions, mesh.indices))
}

/// Write a ray set, raywave's hits and figures, and the JSON header that names them all.
#[allow(clippy::too_many_arguments)]
fn export_set(
    dir: &Path,
    mesh: &ExportedMesh,
    set: RaySet,
    backend: Backend,
    rays: &[Ray],
    result: &Throughput,
    tracer: &Tracer,
    ctx: &Context,
    preset: BvhPreset,
) -> Result<()> {
    // The compute backend's sets keep their names; the ray-query backend's say so.
    let (set_name, label) = match backend {
        Backend::Compute => (format!("{}-{}", mesh.name, set.name()), format!("{}, {}", mesh.label, set.name())),
        Backend::RayQuery => {
            (format!("{}-{}-ray-query", mesh.name, set.name()), format!("{}, {}, ray-query", mesh.label, set.name()))
        }
    };
    let rays_file = format!("{set_name}.rays.f32");
    let prim_file = format!("{set_name}.raywave-prim.u32");
    let t_file = format!("{set_name}.raywave-t.f32");
    write_file(&dir.join(&rays_file), &f32_le(rays.iter().flat_map(|r| r.origin.into_iter().chain(r.dir))))?;
    write_file(&dir.join(&prim_file), &u32_le(result.hits.iter().map(|h| if h.is_hit() { h.prim } else { NO_HIT })))?;
    write_file(&dir.join(&t_file), &f32_le(result.hits.iter().map(|h| if h.is_hit() { h.t } else { f32::INFINITY })))?;
    let info = ctx.info();
    let (device, wall, traced) = (&result.device, &result.wall, &result.traced());
    let header = format!(
        r#"{{
  "format": "raywave-bench 1",
  "set": {set},
  "label": {label},
  "mesh": {{
    "triangles": {tris},
    "vertices": {verts},
    "vertices_file": {vfile},
    "indices_file": {ifile},
    "layout": "vertices: x y z f32 little-endian per vertex; indices: 3 u32 little-endian per triangle, counter-clockwise seen from outside"
  }},
  "rays": {{
    "count": {count},
    "file": {rfile},
    "layout": "origin x y z, dir x y z: 6 f32 little-endian per ray, dir unit length",
    "tmin": 0.0,
    "tmax": "inf"
  }},
  "raywave": {{
    "device": {dev},
    "driver": {driver},
    "backend": {backend},
    "bvh": {bvh},
    "build_seconds": {build:e},
    "hits": {hits},
    "prim_file": {prim_file},
    "t_file": {t_file},
    "hits_layout": "prim: u32 little-endian per ray, triangle index of the closest hit, 4294967295 on a miss; t: f32 little-endian per ray, inf on a miss",
    "first_dispatch_seconds": {first:e},
    "ray_order": {order},
    "device_seconds": {dev_s},
    "reorder_seconds": {reorder_s},
    "wall_seconds": {wall_s},
    "trace_mrays_median": {dmed:.4},
    "trace_mrays_min": {dmin:.4},
    "trace_mrays_max": {dmax:.4},
    "wall_mrays_median": {wmed:.4}
  }}
}}
"#,
        set = json_str(&set_name),
        label = json_str(&label),
        tris = mesh.triangles,
        verts = mesh.vertices,
        vfile = json_str(&mesh.vertices_file),
        ifile = json_str(&mesh.indices_file),
        count = rays.len(),
        rfile = json_str(&rays_file),
        dev = json_str(&info.name),
        driver = json_str(&info.driver),
        backend = json_str(&backend.to_string()),
        build = tracer.accel_build.unwrap_or(tracer.bvh_build).as_secs_f64(),
        bvh = json_str(&if backend == Backend::RayQuery { "driver".to_string() } else { preset_name(preset) }),
        hits = result.hit_count(),
        prim_file = json_str(&prim_file),
        t_file = json_str(&t_file),
        first = result.first_dispatch,
        order = json_str(if tracer.reorder { "sorted" } else { "given" }),
        dev_s = json_nums(device),
        reorder_s = json_nums(&result.reorder),
        wall_s = json_nums(wall),
        dmed = result.mrays(median(traced)),
        dmin = result.mrays(max(traced)),
        dmax = result.mrays(min(traced)),
        wmed = result.mrays(median(wall)),
    );
    write_file(&dir.join(format!("{set_name}.json")), header.as_bytes())
}

fn rays(args: &RaysArgs) -> Result<()> {
    // (export name, row label, positions, triangles) per mesh: the file, or the UV spheres.
    type Workload = (String, String, Vec<Vec3>, Vec<[u32; 3]>);
    let meshes: Vec<Box<dyn Fn() -> Result<Workload>>> = match &args.mesh {
        Some(path) => vec![Box::new(move || {
            let (positions, indices) = fitted_mesh(path)?;
            let stem = path.file_name().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
            let label = format!("{stem} ({} tris)", count_label(indices.len()));
            Ok((mesh_export_name(path), label, positions, indices))
        })],
        None => {
            ensure!(
                !args.tris.is_empty() && args.tris.iter().all(|&n| n >= 8),
                "--tris: each count must be at least 8"
            );
            args.tris
                .iter()
                .map(|&n| -> Box<dyn Fn() -> Result<Workload>> {
                    Box::new(move || {
                        let (positions, indices) = uv_sphere(n);
                        Ok((format!("sphere-{n}"), format!("{} tris", count_label(n)), positions, indices))
                    })
                })
                .collect()
        }
    };
    let ray_sets = args.sets.make()?;
    if let Some(dir) = &args.export {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let ctx = args.gpu.context()?;
    println!("device: {}", device_line(&ctx));
    ensure!(!args.bvh_layout.is_empty(), "--bvh-layout: name one layout at least");
    ensure!(!args.backend.is_empty(), "--backend: name one backend at least");
    if args.backend.contains(&Backend::RayQuery) && !ctx.info().ray_query {
        bail!(
            "--backend ray-query: device \"{}\" has no VK_KHR_ray_query (lavapipe has it from Mesa 24.1)",
            ctx.info().name
        );
    }
    ensure!(!args.ray_order.is_empty(), "--ray-order: name one order at least");
    // (backend, layout, threads, order): the ray-query backend has no layout of ours.
    let mut variants: Vec<(Backend, BvhLayout, u32, RayOrder)> = Vec::new();
    for &backend in &args.backend {
        for &layout in &args.bvh_layout {
            for &threads in &args.workgroup_size {
                for &order in &args.ray_order {
                    let layout = if backend == Backend::RayQuery { args.bvh_layout[0] } else { layout };
                    let v = (backend, layout, threads, order);
                    if !variants.contains(&v) {
                        variants.push(v);
                    }
                }
            }
        }
    }
    let mut rows = Vec::new();
    for workload in &meshes {
        let (name, mesh_label, positions, indices) = workload()?;
        let mut scene = mesh_scene(positions, indices);
        let mut tracers = Vec::new();
        for &(backend, layout, threads, order) in &variants {
            (scene.settings.backend, scene.settings.bvh_layout, scene.settings.workgroup_size) =
                (backend, layout, threads);
            let mut tracer = Tracer::new(&ctx, &scene, args.gpu.bvh)?;
            tracer.reorder = order == RayOrder::Sorted;
            tracers.push(tracer);
        }
        let exported = args.export.as_deref().map(|dir| export_mesh(dir, &name, &mesh_label, &scene)).transpose()?;
        for (set, rays) in &ray_sets {
            eprintln!("tracing {} rays ({}) at {} triangles", rays.len(), set.name(), scene.triangle_count());
            let results = measure_alternating(&tracers.iter().collect::<Vec<_>>(), rays, args.sets.reps)?;
            let label = format!("{mesh_label}, {}", set.name());
            if let (Some(dir), Some(mesh)) = (&args.export, &exported) {
                // The first variant of each backend.
                for &backend in &args.backend {
                    let i = variants.iter().position(|v| v.0 == backend).expect("a variant per backend");
                    export_set(dir, mesh, *set, backend, rays, &results[i], &tracers[i], &ctx, args.gpu.bvh)?;
                }
            }
            for (((backend, layout, threads, order), tracer), result) in variants.iter().zip(&tracers).zip(&results) {
                let parts = tracer.splits().iter().find(|(n, _)| *n == "tri_prims").map_or(1, |(_, s)| s.parts);
                let layout = if *backend == Backend::RayQuery { "driver".to_string() } else { layout.to_string() };
                let build = tracer.accel_build.unwrap_or(tracer.bvh_build);
                let mut row = vec![
                    label.clone(),
                    backend.to_string(),
                    layout,
                    threads.to_string(),
                    order.to_string(),
                    parts.to_string(),
                    scene.triangle_count().to_string(),
                    tracer.scene_bytes().to_string(),
                    ms(build.as_secs_f64()),
                ];
                row.extend(result.cells());
                rows.push(row);
            }
        }
    }
    println!();
    println!("Closest-hit throughput, {} timed reps per set, BVH {}", args.sets.reps, preset_name(args.gpu.bvh));
    println!();
    print_table(
        &[
            "mesh, rays",
            "backend",           // --backend: compute (our BVH) or ray-query (the driver's)
            "layout",            // of the triangles' BVH (--bvh-layout); driver: the driver's own
            "workgroup",         // threads per workgroup (--workgroup-size)
            "ray order",         // --ray-order: sorted (raywave's reordering) or given
            "triangle bindings", // parts of the triangle array (--split-mib)
            "triangles",
            "scene bytes", // Tracer::scene_bytes(): BVH nodes (or structures) and triangles on the device
            "build ms",    // our BVH on the host (compute), the driver's structures (ray-query)
            "rays",
            "hit fraction",
            "Mrays/s median", // rays / (host reorder + device time of the intersect dispatch)
            "min",
            "max",
            "reorder ms",          // the host's sort keys, sort and order upload (median)
            "wall Mrays/s median", // rays / (ray upload + reorder + dispatch + hit readback)
            "first dispatch ms",   // a 1024-ray trace before timing: lavapipe compiles here
        ],
        &rows,
    );
    Ok(())
}

// ---------------------------------------------------------------------------------------
// bench build

pub(crate) fn triangle_boxes(scene: &Scene) -> Vec<([f32; 3], [f32; 3])> {
    let mesh = &scene.meshes[0];
    mesh.indices
        .iter()
        .map(|idx| {
            let [a, b, c] = idx.map(|i| mesh.positions[i as usize]);
            (a.min(b).min(c).to_array(), a.max(b).max(c).to_array())
        })
        .collect()
}

fn build(args: &BuildArgs) -> Result<()> {
    ensure!(args.reps >= 1, "--reps must be at least 1");
    ensure!(args.tris >= 8, "--tris must be at least 8");
    ensure!(!args.backend.is_empty(), "--backend: name one backend at least");
    let (positions, indices) = uv_sphere(args.tris);
    let scene = mesh_scene(positions, indices);
    let boxes = triangle_boxes(&scene);
    let ctx = if args.backend.contains(&Backend::RayQuery) {
        let device = args.device.as_deref().map_or(crate::gpu::DeviceChoice::Best, |d| d.parse().expect("infallible"));
        let ctx = Context::new(&crate::gpu::ContextOptions { device, ..Default::default() })?;
        ensure!(ctx.info().ray_query, "--backend ray-query: device \"{}\" has no VK_KHR_ray_query", ctx.info().name);
        println!("device: {}", device_line(&ctx));
        Some(ctx)
    } else {
        None
    };
    let mut rq_scene = scene.clone();
    rq_scene.settings.backend = Backend::RayQuery;
    // Per backend: build times, (inner nodes, depth) of our BVH, bytes on the device.
    let mut times = vec![Vec::new(); args.backend.len()];
    let mut shape = None;
    let mut rq_bytes = 0;
    for _ in 0..args.reps {
        for (k, backend) in args.backend.iter().enumerate() {
            match backend {
                // obvhs build + flattening (BVH2) or re-quantization (CWBVH).
                Backend::Compute => {
                    let (time, nodes, depth) = match args.bvh_layout {
                        BvhLayout::Bvh2 => {
                            let flat = bvh::build(&boxes, args.bvh);
                            (flat.build_time, flat.nodes.len(), flat.depth)
                        }
                        BvhLayout::Cwbvh => {
                            let flat = bvh::cwbvh::build(&boxes, args.bvh);
                            (flat.build_time, flat.nodes.len(), flat.depth)
                        }
                    };
                    times[k].push(time.as_secs_f64());
                    shape = Some((nodes, depth));
                }
                // The driver's bottom and top levels, built on the device: input upload,
                // build and wait (GpuScene::acceleration_structure_build_time).
                Backend::RayQuery => {
                    let ctx = ctx.as_ref().expect("made above");
                    let data = crate::render::SceneData::new(&rq_scene, args.bvh);
                    let gpu = crate::render::GpuScene::upload(ctx, &data)?;
                    let time = gpu.acceleration_structure_build_time().expect("the ray-query backend builds");
                    times[k].push(time.as_secs_f64());
                    rq_bytes = gpu.size_bytes();
                }
            }
        }
    }
    let threads = rayon_threads();
    println!(
        "BVH build of {} triangles, {} builds each: compute = obvhs {} {} on {threads} rayon threads; ray-query = the driver's structures, on the device",
        boxes.len(),
        args.reps,
        preset_name(args.bvh),
        args.bvh_layout
    );
    println!();
    let rows: Vec<Vec<String>> = args
        .backend
        .iter()
        .zip(&times)
        .map(|(backend, t)| {
            let (nodes, depth, bytes) = match (backend, shape) {
                (Backend::Compute, Some((n, d))) => (n.to_string(), d.to_string(), "-".to_string()),
                _ => ("-".into(), "-".into(), rq_bytes.to_string()),
            };
            vec![
                backend.to_string(),
                boxes.len().to_string(),
                ms(median(t)),
                ms(min(t)),
                ms(max(t)),
                nodes,
                depth,
                bytes,
                format!("{:.2}", boxes.len() as f64 / median(t) / 1e6),
            ]
        })
        .collect();
    print_table(
        &[
            "backend",
            "triangles",
            "median ms",
            "min ms",
            "max ms",
            "inner nodes",
            "depth",
            "structure bytes",
            "Mtris/s (median)",
        ],
        &rows,
    );
    Ok(())
}

/// Threads obvhs's parallel build runs on (rayon's global pool: RAYON_NUM_THREADS, else
/// the cores).
fn rayon_threads() -> usize {
    std::env::var("RAYON_NUM_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .filter(|&n| n > 0)
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
}

// ---------------------------------------------------------------------------------------
// bench instances

/// `count` instances of the UV sphere on an n x n x n grid filling [-1, 1]^3 (n the
/// cube root, rounded up), each turned at random and scaled to 0.8 of its cell.
fn instance_scene(positions: Vec<Vec3>, indices: Vec<[u32; 3]>, count: usize, seed: u64) -> Scene {
    use glam::{DAffine3, DQuat, DVec3};
    let mut scene = mesh_scene(positions, indices);
    scene.instance_meshes = std::mem::take(&mut scene.meshes);
    let n = (1..).find(|n| n * n * n >= count).expect("a grid size");
    let cell = 2.0 / n as f64;
    let mut rng = SplitMix64(seed);
    for i in 0..count {
        let at = DVec3::new((i % n) as f64, (i / n % n) as f64, (i / (n * n)) as f64) * cell - 1.0 + cell / 2.0;
        let rotation =
            DQuat::from_axis_angle(rng.on_sphere().as_dvec3(), rng.next_f32() as f64 * std::f64::consts::TAU);
        let scale = DVec3::splat(0.4 * cell / SPHERE_RADIUS as f64);
        let transform = DAffine3::from_scale_rotation_translation(scale, rotation, at);
        scene.instances.push(crate::scene::Instance { mesh: 0, transform, material: 0 });
    }
    scene
}

fn instances(args: &InstancesArgs) -> Result<()> {
    ensure!(args.tris >= 8, "--tris must be at least 8");
    ensure!(args.instances >= 1, "--instances must be at least 1");
    let ray_sets = args.sets.make()?;
    let ctx = args.gpu.context()?;
    println!("device: {}", device_line(&ctx));
    let (positions, indices) = uv_sphere(args.tris);
    let one = Tracer::new(&ctx, &mesh_scene(positions.clone(), indices.clone()), args.gpu.bvh)?;
    let one_mesh = one.scene_bytes();
    drop(one);
    let scene = instance_scene(positions, indices, args.instances, args.sets.seed);
    let start = Instant::now();
    let tracer = Tracer::new(&ctx, &scene, args.gpu.bvh)?;
    let setup = start.elapsed().as_secs_f64();
    let bytes = tracer.scene_bytes();
    let per_instance = (bytes as f64 - one_mesh as f64) / args.instances as f64;
    let mib = |b: u64| b as f64 / 1048576.0;
    println!();
    println!(
        "{} instances of a {}-triangle UV sphere, BVH {}",
        args.instances,
        scene.triangle_count(),
        preset_name(args.gpu.bvh)
    );
    println!(
        "  scene bytes:        {bytes} ({:.2} MiB); one plain mesh: {one_mesh} ({:.2} MiB)",
        mib(bytes),
        mib(one_mesh)
    );
    println!("  bytes per instance: {per_instance:.1} (scene bytes minus one plain mesh's, per instance)");
    let baked = one_mesh as f64 * args.instances as f64;
    println!(
        "  baked into world space it would take about {:.0} MiB ({:.0}x)",
        baked / 1048576.0,
        baked / bytes as f64
    );
    println!("  BVH build (every BLAS and the TLAS): {} ms", ms(tracer.bvh_build.as_secs_f64()));
    println!("  tracer setup (build, upload, compile): {} ms", ms(setup));
    let mut rows = Vec::new();
    for (set, rays) in &ray_sets {
        eprintln!("tracing {} rays ({})", rays.len(), set.name());
        let result = measure(&tracer, rays, args.sets.reps)?;
        let mut row = vec![set.name().to_string()];
        row.extend(result.cells());
        rows.push(row);
    }
    println!();
    println!("Closest-hit throughput, {} timed reps per set", args.sets.reps);
    println!();
    print_table(
        &[
            "rays",
            "count",
            "hit fraction",
            "Mrays/s median", // rays / (host reorder + device time of the intersect dispatch)
            "min",
            "max",
            "reorder ms",
            "wall Mrays/s median",
            "first dispatch ms",
        ],
        &rows,
    );
    Ok(())
}

// ---------------------------------------------------------------------------------------
// bench memory

fn memory(args: &MemoryArgs) -> Result<()> {
    ensure!(!args.tris.is_empty() && args.tris.iter().all(|&n| n >= 8), "--tris: each count must be at least 8");
    let ctx = args.gpu.context()?;
    println!("device: {}", device_line(&ctx));
    let mut rows = Vec::new();
    for (&requested, &layout) in args.tris.iter().flat_map(|n| args.bvh_layout.iter().map(move |l| (n, l))) {
        let (positions, indices) = uv_sphere(requested);
        let mut scene = mesh_scene(positions, indices);
        scene.settings.bvh_layout = layout;
        let tris = scene.triangle_count() as f64;
        let before = ctx.allocated_bytes();
        let start = Instant::now();
        let tracer = Tracer::new(&ctx, &scene, args.gpu.bvh)?;
        let setup = start.elapsed().as_secs_f64();
        // The scene's buffers as raywave sizes them, and what the allocator handed out for
        // them (with its alignment), both while only the tracer is alive.
        let scene_bytes = tracer.scene_bytes();
        let allocated = ctx.allocated_bytes().saturating_sub(before);
        rows.push(vec![
            scene.triangle_count().to_string(),
            layout.to_string(),
            format!("{scene_bytes} ({:.2} MiB)", scene_bytes as f64 / 1048576.0),
            format!("{:.2}", scene_bytes as f64 / tris),
            format!("{allocated} ({:.2} MiB)", allocated as f64 / 1048576.0),
            format!("{:.2}", allocated as f64 / tris),
            ms(setup),
            ms(tracer.bvh_build.as_secs_f64()),
            ms(tracer.compile.total().as_secs_f64()),
        ]);
    }
    println!();
    println!(
        "GPU memory of the scene (BVH2 nodes 64 B each, CWBVH nodes 80 B, triangles 48 B), BVH {}",
        preset_name(args.gpu.bvh)
    );
    println!();
    print_table(
        &[
            "triangles",
            "layout",
            "scene_bytes", // Tracer::scene_bytes(): sum of the scene buffers' sizes
            "B/tri",
            "allocator bytes", // growth of ctx.allocated_bytes() across Tracer::new
            "B/tri",
            "Tracer::new ms", // BVH build + upload + kernel compile
            "of which BVH ms",
            "of which compile ms",
        ],
        &rows,
    );
    println!();
    println!("Tracing also holds 80 B per ray in flight (32 B ray + 48 B hit), at most 2^21 rays per submission.");
    Ok(())
}

// ---------------------------------------------------------------------------------------
// bench cold-start

/// A temporary folder removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Result<TempDir> {
        let path = std::env::temp_dir().join(format!("raywave-bench-{tag}-{}", std::process::id()));
        if path.exists() {
            std::fs::remove_dir_all(&path).with_context(|| format!("removing {}", path.display()))?;
        }
        std::fs::create_dir_all(&path).with_context(|| format!("creating {}", path.display()))?;
        Ok(TempDir(path))
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if let Err(e) = std::fs::remove_dir_all(&self.0) {
            eprintln!("warning: could not remove {}: {e}", self.0.display());
        }
    }
}

/// Seconds from spawning `raywave render` (640x480, 1 spp, default scene) to its exit with
/// the PNG written. `cache` becomes XDG_CACHE_HOME (raywave's SPIR-V cache) and holds
/// Mesa's shader cache; `no_cache` sets RAYWAVE_NO_CACHE=1.
fn timed_render(exe: &Path, png: &Path, cache: &Path, no_cache: bool, device: Option<&str>) -> Result<Timed> {
    timed_render_with(exe, png, cache, Caches { no_cache, ..Caches::default() }, device)
}

/// How a timed render's caches and compiles are set up.
#[derive(Clone, Copy, Default)]
struct Caches {
    no_cache: bool, // RAYWAVE_NO_CACHE=1
    mesa_off: bool, // MESA_SHADER_CACHE_DISABLE=true
    serial: bool,   // RAYWAVE_PARALLEL_COMPILE=0: one device compiles every kernel
    // LP_NATIVE_VECTOR_WIDTH=256: lavapipe's 8 lanes instead of the 4 raywave asks for
    // (gpu::lanes); otherwise the variable is passed on as this process has it.
    eight_lanes: bool,
}

/// One spawned render: process spawn to exit, and the first dispatch of each kernel (ms)
/// as its summary printed it.
struct Timed {
    seconds: f64,
    first_dispatch: Vec<(String, f64)>,
}

/// The kernels' first dispatches from a render summary's line "first dispatch of each
/// kernel (...): Stage::entry 12.3 ms, ...".
fn parse_first_dispatches(stdout: &str) -> Vec<(String, f64)> {
    let Some(line) = stdout.lines().find(|l| l.contains("first dispatch of each kernel")) else {
        return Vec::new();
    };
    let list = line.split_once("): ").map_or("", |(_, l)| l);
    list.split(", ")
        .filter_map(|item| {
            let (name, value) = item.strip_suffix(" ms")?.rsplit_once(' ')?;
            Some((name.to_string(), value.parse().ok()?))
        })
        .collect()
}

/// `timed_render`, with Mesa's on-disk shader cache turned off when `mesa_off`
/// (MESA_SHADER_CACHE_DISABLE=true): what raywave's own caches save alone; and without
/// the second device's compile (`gpu::warm_up`) when `serial`.
fn timed_render_with(exe: &Path, png: &Path, cache: &Path, caches: Caches, device: Option<&str>) -> Result<Timed> {
    let Caches { no_cache, mesa_off, serial, eight_lanes } = caches;
    if png.exists() {
        std::fs::remove_file(png).with_context(|| format!("removing {}", png.display()))?;
    }
    let mut cmd = Command::new(exe);
    cmd.arg("render").arg("-o").arg(png);
    cmd.args(["--width", "640", "--height", "480", "--spp", "1"]);
    if let Some(d) = device {
        cmd.args(["--device", d]);
    }
    cmd.env("XDG_CACHE_HOME", cache).env("MESA_SHADER_CACHE_DIR", cache.join("mesa"));
    if no_cache {
        cmd.env("RAYWAVE_NO_CACHE", "1");
    } else {
        cmd.env_remove("RAYWAVE_NO_CACHE");
    }
    if mesa_off {
        cmd.env("MESA_SHADER_CACHE_DISABLE", "true");
    } else {
        cmd.env_remove("MESA_SHADER_CACHE_DISABLE");
    }
    if serial {
        cmd.env("RAYWAVE_PARALLEL_COMPILE", "0");
    } else {
        cmd.env_remove("RAYWAVE_PARALLEL_COMPILE");
    }
    if eight_lanes {
        cmd.env(crate::gpu::lanes::VAR, "256");
    }
    let start = Instant::now();
    let output = cmd.output().with_context(|| format!("running {}", exe.display()))?;
    let seconds = start.elapsed().as_secs_f64();
    if !output.status.success() {
        bail!("`raywave render` failed ({}): {}", output.status, String::from_utf8_lossy(&output.stderr).trim());
    }
    ensure!(png.is_file(), "`raywave render` exited without writing {}", png.display());
    Ok(Timed { seconds, first_dispatch: parse_first_dispatches(&String::from_utf8_lossy(&output.stdout)) })
}

fn cold_start(args: &ColdStartArgs) -> Result<()> {
    ensure!(args.runs >= 1, "--runs must be at least 1");
    let exe = std::env::current_exe().context("finding the raywave executable")?;
    let tmp = TempDir::new("cold-start")?;
    let png = tmp.0.join("cold-start.png");
    let device = args.device.as_deref();
    // Cold: no raywave SPIR-V cache, an empty Mesa shader cache each run; alternated
    // with the same on one device alone (no second device compiling meanwhile), and with
    // lavapipe's 8 lanes (gpu::lanes).
    let mut cold = Vec::new();
    let mut serial = Vec::new();
    let mut cold8 = Vec::new();
    let eight = Caches { eight_lanes: true, ..Caches::default() };
    for i in 0..args.runs {
        let cache = tmp.0.join(format!("cold-{i}"));
        cold.push(timed_render(&exe, &png, &cache, true, device)?);
        let one = Caches { no_cache: true, serial: true, ..Caches::default() };
        serial.push(timed_render_with(&exe, &png, &tmp.0.join(format!("serial-{i}")), one, device)?);
        let cache8 = tmp.0.join(format!("cold8-{i}"));
        cold8.push(timed_render_with(&exe, &png, &cache8, Caches { no_cache: true, ..eight }, device)?);
    }
    // Warm: both caches filled by one untimed run, then reused; alternated with 8 lanes.
    let warm_cache = tmp.0.join("warm");
    let warm8_cache = tmp.0.join("warm8");
    timed_render(&exe, &png, &warm_cache, false, device)?;
    timed_render_with(&exe, &png, &warm8_cache, eight, device)?;
    let mut warm = Vec::new();
    let mut warm8 = Vec::new();
    for _ in 0..args.runs {
        warm.push(timed_render(&exe, &png, &warm_cache, false, device)?);
        warm8.push(timed_render_with(&exe, &png, &warm8_cache, eight, device)?);
    }
    // raywave's caches (SPIR-V and Vulkan pipeline cache) warm, Mesa's shader cache off:
    // what raywave's own caches save; and both off for comparison.
    let own_cache = tmp.0.join("own");
    let mesa_off = Caches { mesa_off: true, ..Caches::default() };
    timed_render_with(&exe, &png, &own_cache, mesa_off, device)?;
    let mut own = Vec::new();
    let mut none = Vec::new();
    for i in 0..args.runs {
        own.push(timed_render_with(&exe, &png, &own_cache, mesa_off, device)?);
        let off = Caches { no_cache: true, mesa_off: true, ..Caches::default() };
        none.push(timed_render_with(&exe, &png, &tmp.0.join(format!("none-{i}")), off, device)?);
    }
    let pipeline_cache_bytes: u64 = std::fs::read_dir(own_cache.join("raywave").join("pipelines"))
        .map(|d| d.filter_map(|e| e.ok()?.metadata().ok()).map(|m| m.len()).sum())
        .unwrap_or(0);
    println!(
        "Cold start: `raywave render -o X.png --width 640 --height 480 --spp 1` (default scene), {} runs each",
        args.runs
    );
    println!();
    let seconds = |runs: &[Timed]| runs.iter().map(|r| r.seconds).collect::<Vec<_>>();
    let (cold_runs, warm_runs, serial_runs, cold8_runs) = (&cold, &warm, &serial, &cold8);
    let (cold, warm, own, none, serial, cold8, warm8) = (
        seconds(&cold),
        seconds(&warm),
        seconds(&own),
        seconds(&none),
        seconds(&serial),
        seconds(&cold8),
        seconds(&warm8),
    );
    let lanes = crate::gpu::lanes::vector_bits().unwrap_or_else(|| crate::gpu::lanes::DEFAULT_BITS.into());
    let row = |name: &str, t: &[f64]| vec![name.to_string(), ms(median(t)), ms(min(t)), ms(max(t))];
    print_table(
        &["caches", "median ms", "min ms", "max ms"], // process spawn to exit, PNG written
        &[
            row(&format!("cold (RAYWAVE_NO_CACHE=1, empty Mesa cache; vector width {lanes} bits)"), &cold),
            row("cold, one device compiling every kernel (RAYWAVE_PARALLEL_COMPILE=0)", &serial),
            row("cold, lavapipe's 8 lanes (LP_NATIVE_VECTOR_WIDTH=256)", &cold8),
            row("warm (SPIR-V and Mesa caches filled)", &warm),
            row("warm, 8 lanes (LP_NATIVE_VECTOR_WIDTH=256)", &warm8),
            row("raywave's caches filled, Mesa's off (MESA_SHADER_CACHE_DISABLE=true)", &own),
            row("no cache at all (RAYWAVE_NO_CACHE=1, Mesa's off)", &none),
        ],
    );
    println!();
    println!("pipeline cache file(s) after the runs: {pipeline_cache_bytes} bytes");
    // Each kernel's first dispatch: with Mesa's cache empty it is lavapipe's compile (plus
    // one dispatch of work); with it warm, the same dispatch without the compile.
    let mut kernels: Vec<&str> = Vec::new();
    for (name, _) in cold_runs.iter().flat_map(|r| &r.first_dispatch) {
        if !kernels.contains(&name.as_str()) {
            kernels.push(name);
        }
    }
    if !kernels.is_empty() {
        let times = |runs: &[Timed], kernel: &str| -> Vec<f64> {
            runs.iter()
                .filter_map(|r| r.first_dispatch.iter().find(|(n, _)| n == kernel).map(|(_, t)| t / 1e3))
                .collect()
        };
        let spread = |t: &[f64]| {
            if t.is_empty() {
                "-".to_string()
            } else {
                format!("{} ({}-{})", ms(median(t)), ms(min(t)), ms(max(t)))
            }
        };
        println!();
        println!("First dispatch of each kernel (submitted alone), median (min-max) ms:");
        println!();
        let rows: Vec<Vec<String>> = kernels
            .iter()
            .map(|k| {
                let (cold, serial, warm) = (times(cold_runs, k), times(serial_runs, k), times(warm_runs, k));
                let cold8 = times(cold8_runs, k);
                vec![k.to_string(), spread(&serial), spread(&cold), spread(&cold8), spread(&warm)]
            })
            .collect();
        print_table(
            &[
                "kernel",
                "cold, one device (compile + dispatch)",
                "cold (a second device compiling meanwhile: the wait and the dispatch)",
                "cold, 8 lanes",
                "warm (dispatch)",
            ],
            &rows,
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_dispatches_from_a_render_summary() {
        let out = "wrote x.png\n  first dispatch of each kernel (on lavapipe, its compile): Generate::generate 24.1 ms, Intersect::intersect 1802.0 ms\n  GPU memory";
        let got = parse_first_dispatches(out);
        assert_eq!(got, vec![("Generate::generate".to_string(), 24.1), ("Intersect::intersect".to_string(), 1802.0)]);
        assert!(parse_first_dispatches("wrote x.png\n").is_empty());
    }

    #[test]
    fn json_literals() {
        assert_eq!(json_str("a\"b\\c\n"), r#""a\"b\\c\u000a""#);
        assert_eq!(json_nums(&[1.5, f64::INFINITY]), "[1.5e0, null]");
    }
}
