//! `raywave bench composition`: what modelling only what the scene requires saves. Each
//! scene is rendered by its composed pipeline (the modules its kinds and materials need)
//! and by the everything-enabled one (`render::everything_enabled`: every shape, material
//! and texture module), and the two are compared on SPIR-V size, naga translation,
//! pipeline creation, the driver's compile at first dispatch, and trace time; the images
//! must agree. Also: the scene buffers' bytes per primitive of each kind.

use crate::bvh::BvhPreset;
use crate::gpu::{Context, ContextOptions, DeviceChoice};
use crate::layout;
use crate::render::{everything_enabled, RenderOptions, Renderer, SceneData};
use crate::scene::Scene;
use anyhow::{Context as _, Result};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `raywave bench composition`.
#[derive(clap::Args, Debug)]
pub struct CompositionArgs {
    /// Image size of the timed renders.
    #[arg(long, default_value_t = 320)]
    pub width: u32,
    #[arg(long, default_value_t = 240)]
    pub height: u32,
    /// Samples per pixel of the timed renders.
    #[arg(long, default_value_t = 1)]
    pub spp: u32,
    /// Timed renders per pipeline (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub reps: usize,
    /// Keep the SPIR-V and Mesa shader caches (by default both are off, so that the
    /// translation and the driver's compile are measured cold).
    #[arg(long)]
    pub warm_caches: bool,
    /// The every-feature scene.
    #[arg(long, default_value = "bench/scenes/everything.toml")]
    pub everything: PathBuf,
    /// Folder of the example scenes (spheres.toml and mesh.toml are taken from it).
    #[arg(long, default_value = "scenes")]
    pub scenes: PathBuf,
    /// Device index or part of its name (see `raywave devices`).
    #[arg(long)]
    pub device: Option<DeviceChoice>,
}

/// One pipeline's figures.
struct Figures {
    spirv_bytes: usize,
    translate_ms: f64, // composition and naga (cold unless --warm-caches)
    pipeline_ms: f64,  // vkCreateComputePipelines, every kernel
    jit_ms: f64,       // the first (16x16) render: the driver compiles at first dispatch
    trace_ms: f64,     // median wall time of a render after it
    scene_bytes: u64,
    image: crate::output::Image,
}

fn measure(ctx: &Context, scene: &Scene, data: &SceneData, options: &RenderOptions, reps: usize) -> Result<Figures> {
    let mut renderer = Renderer::from_data(ctx, scene, data)?;
    let mut warm = options.clone();
    (warm.width, warm.height, warm.spp) = (16, 16, 1);
    let start = Instant::now();
    let (_, stats) = renderer.render(&warm)?;
    let jit_ms = start.elapsed().as_secs_f64() * 1e3;
    let mut times = Vec::new();
    let mut image = None;
    for _ in 0..reps.max(1) {
        let start = Instant::now();
        let (img, _) = renderer.render(options)?;
        times.push(start.elapsed().as_secs_f64() * 1e3);
        image = Some(img);
    }
    times.sort_by(f64::total_cmp);
    Ok(Figures {
        spirv_bytes: stats.compile.spirv_bytes,
        translate_ms: stats.compile.compose_and_translate.as_secs_f64() * 1e3,
        pipeline_ms: stats.compile.pipeline_create.as_secs_f64() * 1e3,
        jit_ms,
        trace_ms: times[times.len() / 2],
        scene_bytes: stats.scene_bytes,
        image: image.expect("one render at least"),
    })
}

/// Bytes of the scene arrays per primitive kind: (kind, primitives, bytes of primitives
/// and of their BVH nodes). Absent kinds have no row (and no buffer).
pub fn bytes_per_kind(data: &SceneData) -> Vec<(&'static str, usize, u64)> {
    let node = size_of::<layout::BvhNode>() as u64;
    let mut rows = Vec::new();
    let mut bvh_kind = |name, count: usize, prim: usize, nodes: usize| {
        rows.push((name, count, (count * prim) as u64 + nodes as u64 * node));
    };
    if let Some((b, t)) = &data.triangles {
        bvh_kind("triangles", t.len(), size_of::<layout::Triangle>(), b.nodes.len());
    }
    if let Some((b, s)) = &data.spheres {
        bvh_kind("spheres", s.len(), size_of::<layout::Sphere>(), b.nodes.len());
    }
    if let Some((b, s)) = &data.shapes {
        bvh_kind("analytic shapes, CSG nodes, blobs", s.len(), size_of::<layout::Shape>(), b.nodes.len());
    }
    if !data.planes.is_empty() {
        bvh_kind("planes", data.planes.len(), size_of::<layout::Plane>(), 0);
    }
    if let Some(i) = &data.instances {
        bvh_kind("instances (record + TLAS)", i.records.len(), size_of::<layout::Instance>(), i.tlas.nodes.len());
        bvh_kind("instanced triangles (BLAS)", i.blas_prims.len(), size_of::<layout::Triangle>(), i.blas_nodes.len());
    }
    if let Some((b, t)) = &data.tri_cwbvh {
        let bytes = t.len() * size_of::<layout::Triangle>() + b.nodes.len() * size_of::<layout::CwNode>();
        rows.push(("triangles (CWBVH)", t.len(), bytes as u64));
    }
    let uv = size_of::<layout::TriangleUv>();
    if !data.tri_uvs.is_empty() {
        rows.push((
            "triangle uvs",
            data.tri_uvs.len(),
            (data.tri_uvs.len() * uv + data.object_uv_base.len() * 4) as u64,
        ));
    }
    rows.push(("materials", data.materials.len(), (data.materials.len() * size_of::<layout::Material>()) as u64));
    if !data.lights.is_empty() {
        rows.push(("lights", data.lights.len(), (data.lights.len() * size_of::<layout::Light>()) as u64));
    }
    if !data.texels.is_empty() {
        let bytes = data.texels.len() * 16 + data.texture_infos.len() * size_of::<layout::TextureInfo>();
        rows.push(("texels", data.texels.len(), bytes as u64));
    }
    rows
}

fn mib(bytes: u64) -> String {
    format!("{:.3}", bytes as f64 / 1048576.0)
}

pub fn run(args: &CompositionArgs) -> Result<()> {
    if !args.warm_caches {
        // Before the Vulkan driver is loaded: measure naga and the driver's compile cold.
        std::env::set_var("RAYWAVE_NO_CACHE", "1");
        std::env::set_var("MESA_SHADER_CACHE_DISABLE", "true");
    }
    let ctx = Context::new(&ContextOptions {
        device: args.device.clone().unwrap_or_default(),
        validation: None,
        ..Default::default()
    })
    .context("starting Vulkan")?;
    let load = |p: PathBuf| crate::scene::load_scene(&p).with_context(|| format!("loading {}", p.display()));
    let mut spheres = load(args.scenes.join("spheres.toml"))?;
    spheres.planes.clear();
    let mut mesh = load(args.scenes.join("mesh.toml"))?;
    mesh.planes.clear();
    let everything = load(args.everything.clone())?;
    let scenes = [
        ("spheres only (spheres.toml without its plane)", spheres),
        ("mesh only (mesh.toml without its plane)", mesh),
        ("every feature (bench/scenes/everything.toml)", everything),
    ];
    println!(
        "Composed against everything-enabled pipelines, {}x{}, {} spp, {} reps, {} caches, on {}",
        args.width,
        args.height,
        args.spp,
        args.reps,
        if args.warm_caches { "warm" } else { "cold (RAYWAVE_NO_CACHE=1, MESA_SHADER_CACHE_DISABLE=true)" },
        ctx.info().name
    );
    let mut table = String::from(
        "| scene | pipeline | SPIR-V KiB | naga ms | pipeline creation ms | first dispatch (JIT) ms | trace ms | scene MiB | same image |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    let mut memory = String::from("| scene | kind | count | bytes | B per item |\n|---|---|---|---|---|\n");
    for (name, scene) in &scenes {
        let mut options = RenderOptions::from_scene(scene);
        (options.width, options.height, options.spp) = (args.width, args.height, args.spp);
        let data = SceneData::new(scene, BvhPreset::default());
        let all = everything_enabled(&data);
        let composed = measure(&ctx, scene, &data, &options, args.reps)?;
        let general = measure(&ctx, scene, &all, &options, args.reps)?;
        let same = composed.image == general.image;
        let diff = composed
            .image
            .pixels
            .iter()
            .zip(&general.image.pixels)
            .flat_map(|(a, b)| (0..3).map(move |c| (a[c] - b[c]).abs()))
            .fold(0f32, f32::max);
        for (label, f) in [("composed", &composed), ("everything", &general)] {
            let _ = writeln!(
                table,
                "| {name} | {label} | {:.1} | {:.1} | {:.1} | {:.0} | {:.1} | {} | {} |",
                f.spirv_bytes as f64 / 1024.0,
                f.translate_ms,
                f.pipeline_ms,
                f.jit_ms,
                f.trace_ms,
                mib(f.scene_bytes),
                if label == "composed" {
                    ""
                } else if same {
                    "yes"
                } else {
                    "no"
                }
            );
        }
        if !same {
            eprintln!("warning: {name}: the everything-enabled image differs (largest difference {diff:e})");
        }
        let rows = bytes_per_kind(&data);
        for (kind, count, bytes) in &rows {
            let _ = writeln!(memory, "| {name} | {kind} | {count} | {bytes} | {:.1} |", *bytes as f64 / *count as f64);
        }
        let listed: u64 = rows.iter().map(|r| r.2).sum();
        let _ = writeln!(
            memory,
            "| {name} | **all scene buffers** | | {} | (the rows above: {listed}) |",
            composed.scene_bytes
        );
    }
    println!();
    print!("{table}");
    println!();
    println!("Scene buffers of the composed pipeline (primitive kinds with their BVH nodes, 64 B each):");
    println!();
    print!("{memory}");
    Ok(())
}
