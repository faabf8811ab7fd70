//! The `raywave` command line: a thin layer over the library.

use anyhow::{Context as _, Result};
use clap::{Parser, Subcommand};
use raywave::bvh::BvhPreset;
use raywave::gpu::{Context, ContextOptions, DeviceChoice};
use raywave::render::{RenderOptions, Renderer};
use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// Large host allocations on transparent huge pages: the BVH build's page faults were
/// 42% of its time (docs/benchmarks.md, "Huge pages").
#[global_allocator]
static ALLOCATOR: raywave::gpu::HostAllocator = raywave::gpu::HostAllocator;

#[derive(Parser)]
#[command(name = "raywave", version, about = "A ray tracer running as Vulkan compute shaders")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene file (or the built-in default scene) to PNG or EXR.
    Render(RenderArgs),
    /// Trace a file of rays through a scene; write the closest hit of each.
    Query(QueryArgs),
    /// Merge the tile parts of `render --tile` into the whole image (see docs/distributed.md).
    Merge(MergeArgs),
    /// List the Vulkan devices.
    Devices,
    /// Measure ray throughput, BVH build, memory and cold start (see docs/benchmarks.md).
    Bench(raywave::measure::BenchArgs),
    /// Sweep the speed-for-accuracy knobs against a converged reference: CSV, table, plot.
    Tradeoff(raywave::measure::TradeoffArgs),
}

#[derive(clap::Args)]
struct RenderArgs {
    /// Scene file: TOML, or a glTF file (.gltf, .glb) as the whole scene; the built-in
    /// default scene when absent.
    scene: Option<PathBuf>,
    /// A glTF file's camera, by its index in the file (default: the first perspective
    /// camera, else a framing of the scene's bounds).
    #[arg(long, value_name = "N")]
    camera: Option<usize>,
    /// Output image: .png (sRGB 8-bit) or .exr (linear f32); with --tile, the tile part
    /// (.exr); with --frames, a pattern whose `{}` (or `{:04}`: zero-padded to 4 digits)
    /// becomes the frame number.
    #[arg(short, long)]
    output: PathBuf,
    /// Render only the tile X,Y,W,H (pixels from the top left) of the image, as a part for
    /// `raywave merge`: an EXR whose header says where it belongs and what produced it.
    /// Its pixels are those of the whole render, bit for bit.
    #[arg(long, value_name = "X,Y,W,H", conflicts_with = "frames")]
    tile: Option<raywave::render::Region>,
    /// Render frames A to B-1 of the scene's camera path (`[[camera_key]]`), one output
    /// each, e.g. `--frames 0..100 -o frame_{:04}.png`.
    #[arg(long, value_name = "A..B", value_parser = parse_frames)]
    frames: Option<std::ops::Range<u32>>,
    /// Jittered samples per pixel (default: the scene's, else 1).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    spp: Option<u32>,
    /// Image width in pixels (default: the scene's); see docs/reliability.md for the limits.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    width: Option<u32>,
    /// Image height in pixels (default: the scene's).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    height: Option<u32>,
    /// RNG seed (default: the scene's, else 0).
    #[arg(long)]
    seed: Option<u32>,
    /// Device index or part of its name (see `raywave devices`).
    #[arg(long)]
    device: Option<DeviceChoice>,
    /// BVH builder preset.
    #[arg(long, value_enum, default_value_t = BvhPreset::MediumBuild)]
    bvh: BvhPreset,
    /// Mirror and glass bounces followed, at most 64 as in a scene file (default: the
    /// scene's, else 5).
    #[arg(long, value_parser = clap::value_parser!(u32).range(0..=raywave::scene::MAX_RAY_DEPTH as i64))]
    max_depth: Option<u32>,
    /// Secondary rays whose weight (largest channel) falls below this are dropped, in
    /// [0, 1) (default: the scene's, else 1e-4).
    #[arg(long, value_parser = parse_min_weight, allow_negative_numbers = true)]
    min_weight: Option<f32>,
    #[command(flatten)]
    settings: SettingOverrides,
    #[command(flatten)]
    adaptive: AdaptiveArgs,
    /// Tone mapping of PNG output (EXR keeps linear radiance).
    #[arg(long, value_enum, default_value_t = raywave::output::ToneMap::Clamp)]
    tonemap: raywave::output::ToneMap,
    /// No progress bar or summary.
    #[arg(short, long)]
    quiet: bool,
    /// Neither read nor write the SPIR-V and pipeline caches in ~/.cache/raywave (as
    /// RAYWAVE_NO_CACHE=1 does).
    #[arg(long)]
    no_cache: bool,
    /// Time each kernel's dispatches on the device (timestamps around each, first
    /// dispatches left out) and print the sums in the summary.
    #[arg(long)]
    kernel_times: bool,
}

/// Adaptive sampling: more samples where the image needs them (docs/adaptive.md).
#[derive(clap::Args)]
struct AdaptiveArgs {
    /// uniform: --spp samples in every pixel; adaptive: a first pass of --spp, then rounds
    /// doubling the samples of pixels whose estimated error is above --target-error, up to
    /// --max-spp (default: the scene's, else uniform; adaptive when --target-error,
    /// --max-spp or --target-flip is given).
    #[arg(long, value_name = "uniform|adaptive")]
    sampling: Option<raywave::scene::Sampling>,
    /// Adaptive: a pixel gets no more samples once its estimated error (tone-mapped
    /// contrast with its neighbours over sqrt(samples)) is at most this; finite, > 0
    /// (default: the scene's, else 0.05).
    #[arg(long, value_name = "E", value_parser = raywave::scene::parse_target_error, allow_negative_numbers = true)]
    target_error: Option<f32>,
    /// Adaptive: the most samples a pixel gets, at least --spp (default: the scene's, else 64).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    max_spp: Option<u32>,
    /// Adaptive, choosing the target error: the cheapest one whose FLIP against a
    /// converged reference, on a pilot render at half the width and height, is at most F
    /// (in (0, 1)); the choice is printed in the summary.
    #[arg(long, value_name = "F", value_parser = parse_target_flip, conflicts_with = "target_error")]
    target_flip: Option<f32>,
    /// Write the samples each pixel got as a grey PNG (black: the first pass, white:
    /// --max-spp, log scale).
    #[arg(long, value_name = "OUT.png")]
    sample_map: Option<PathBuf>,
}

impl AdaptiveArgs {
    fn apply(&self, o: &mut RenderOptions) -> Result<()> {
        use raywave::scene::Sampling;
        let asks = self.target_error.is_some() || self.max_spp.is_some() || self.target_flip.is_some();
        o.sampling = match self.sampling {
            Some(Sampling::Uniform) if asks => {
                let msg = "--target-error, --max-spp and --target-flip need --sampling adaptive";
                return Err(raywave::Error::Invalid(msg.into()).into());
            }
            Some(s) => s,
            None if asks => Sampling::Adaptive,
            None => o.sampling,
        };
        o.target_error = self.target_error.unwrap_or(o.target_error);
        o.max_spp = self.max_spp.unwrap_or(o.max_spp.max(o.spp));
        Ok(())
    }
}

/// `--target-flip`: a FLIP mean in (0, 1).
fn parse_target_flip(s: &str) -> std::result::Result<f32, String> {
    let f: f32 = s.trim().parse().map_err(|_| format!("not a number: {s:?}"))?;
    if f > 0.0 && f < 1.0 {
        Ok(f)
    } else {
        Err(format!("must be in (0, 1), got {f}"))
    }
}

/// The sample map: each pixel's sample count as grey, log2 from `first` (black) to `most`
/// (white).
fn sample_map_png(counts: &[u32], width: u32, height: u32, first: u32, most: u32) -> Result<Vec<u8>> {
    let (lo, hi) = ((first.max(1) as f64).log2(), (most.max(1) as f64).log2());
    let grey: Vec<u8> = counts
        .iter()
        .map(|&n| {
            let t = if hi > lo { ((n.max(1) as f64).log2() - lo) / (hi - lo) } else { 1.0 };
            (t.clamp(0.0, 1.0) * 255.0).round() as u8
        })
        .collect();
    let mut bytes = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut bytes),
        &grey,
        width,
        height,
        image::ExtendedColorType::L8,
    )?;
    Ok(bytes)
}

/// The scene's render settings that `render` and `query` both override.
#[derive(clap::Args)]
struct SettingOverrides {
    /// How rays spawned at hits avoid their surface: error-bounds, epsilon or
    /// epsilon=VALUE (default: the scene's, else error-bounds).
    #[arg(long, value_name = "error-bounds|epsilon[=VALUE]")]
    ray_origin: Option<raywave::scene::RayOrigin>,
    /// Arithmetic of the ray-primitive tests: f32 or f64 (default: the scene's, else f32).
    #[arg(long, value_name = "f32|f64")]
    precision: Option<raywave::scene::Precision>,
    /// Layout of the triangles' BVH: bvh2 or cwbvh, the compressed 8-wide BVH (default:
    /// the scene's, else bvh2). Spheres, shapes and instances keep bvh2.
    #[arg(long, value_name = "bvh2|cwbvh")]
    bvh_layout: Option<raywave::scene::BvhLayout>,
    /// Who finds the hits: compute (raywave's own BVH traversal, any device) or ray-query
    /// (the driver's acceleration structures, VK_KHR_ray_query; default: the scene's, else
    /// compute). See docs/ray_query.md.
    #[arg(long, value_name = "compute|ray-query")]
    backend: Option<raywave::scene::Backend>,
    /// Threads per workgroup of every kernel, a power of two up to 1024 (default: the
    /// scene's, else 64). Changes speed only, never the image.
    #[arg(long, value_name = "N", value_parser = raywave::scene::parse_workgroup_size)]
    workgroup_size: Option<u32>,
}

impl SettingOverrides {
    fn apply(&self, s: &mut raywave::scene::RenderSettings) {
        s.ray_origin = self.ray_origin.unwrap_or(s.ray_origin);
        s.precision = self.precision.unwrap_or(s.precision);
        s.bvh_layout = self.bvh_layout.unwrap_or(s.bvh_layout);
        s.backend = self.backend.unwrap_or(s.backend);
        s.workgroup_size = self.workgroup_size.unwrap_or(s.workgroup_size);
    }
}

#[derive(clap::Args)]
struct QueryArgs {
    /// Scene file (TOML); its camera and lights are ignored.
    scene: PathBuf,
    /// Rays: .csv (ox,oy,oz,dx,dy,dz[,tmin,tmax]) or binary (see docs/query.md).
    #[arg(long)]
    rays: PathBuf,
    /// Hits: .csv or binary, by extension.
    #[arg(long)]
    out: PathBuf,
    /// Any-hit (occlusion) instead of closest hit: writes 0 or 1 per ray, one a line.
    #[arg(long)]
    any: bool,
    /// Spawn targets, CSV, one per ray (dx,dy,dz or x,y,z,w; see docs/query.md): from
    /// each ray's hit, the ray the renderer would spawn towards it goes to --spawned.
    #[arg(long, requires = "spawned", conflicts_with = "any")]
    spawn: Option<PathBuf>,
    /// Where the spawned rays go: a ray file (.csv or binary) that --rays reads back.
    #[arg(long, requires = "spawn")]
    spawned: Option<PathBuf>,
    /// Trace only rays FIRST to FIRST+COUNT-1 of the ray file (and of --spawn's targets):
    /// the output holds those rays' rows, as a whole query's rows FIRST.. would be.
    #[arg(long, value_name = "FIRST,COUNT", value_parser = parse_range)]
    range: Option<(u64, u64)>,
    /// Trace the rays sorted by where they enter and leave the scene (faster on
    /// incoherent rays, the default on CPU devices) or in the file's order (the default
    /// elsewhere). The output is the same either way.
    #[arg(long, value_name = "sorted|given")]
    ray_order: Option<RayOrder>,
    #[command(flatten)]
    settings: SettingOverrides,
    /// Device index or part of its name.
    #[arg(long)]
    device: Option<DeviceChoice>,
}

/// `raywave query --ray-order`.
#[derive(Clone, Copy, clap::ValueEnum)]
enum RayOrder {
    Sorted,
    Given,
}

#[derive(clap::Args)]
struct MergeArgs {
    /// Tile parts written by `raywave render --tile` (EXR).
    #[arg(required = true)]
    parts: Vec<PathBuf>,
    /// The whole image: .png (sRGB 8-bit) or .exr (linear f32), as `raywave render -o` writes it.
    #[arg(short, long)]
    output: PathBuf,
    /// Tone mapping of PNG output.
    #[arg(long, value_enum, default_value_t = raywave::output::ToneMap::Clamp)]
    tonemap: raywave::output::ToneMap,
}

/// `--frames A..B`: frames A to B-1 (B > A).
fn parse_frames(s: &str) -> std::result::Result<std::ops::Range<u32>, String> {
    let (a, b) = s.split_once("..").ok_or_else(|| format!("{s:?} is not A..B (e.g. 0..100)"))?;
    let n = |p: &str| p.trim().parse::<u32>().map_err(|_| format!("not a frame number: {p:?} in {s:?}"));
    let (a, b) = (n(a)?, n(b)?);
    if b <= a {
        return Err(format!("{s:?} has no frames: B must be greater than A (frames A to B-1)"));
    }
    Ok(a..b)
}

/// `--range FIRST,COUNT`.
fn parse_range(s: &str) -> std::result::Result<(u64, u64), String> {
    let (a, b) = s.split_once(',').ok_or_else(|| format!("{s:?} is not FIRST,COUNT (e.g. 0,1000000)"))?;
    let n = |p: &str| p.trim().parse::<u64>().map_err(|_| format!("not an unsigned integer: {p:?} in {s:?}"));
    Ok((n(a)?, n(b)?))
}

/// `--min-weight`: a number in [0, 1), as `min_weight` in a scene file.
fn parse_min_weight(s: &str) -> std::result::Result<f32, String> {
    let w: f32 = s.trim().parse().map_err(|_| format!("not a number: {s:?}"))?;
    if (0.0..1.0).contains(&w) {
        Ok(w)
    } else {
        Err(format!("must be in [0, 1), got {w}"))
    }
}

/// The exit status of a failed command, one mapping for all: 2 when the input is at fault
/// (a scene, a setting, a file, a device choice, a limit: `raywave::Error::is_bad_input`;
/// clap exits 2 for bad flags too), 1 for anything else (the Vulkan installation, the
/// driver, raywave itself).
fn exit_code(e: &anyhow::Error) -> i32 {
    match e.chain().find_map(|c| c.downcast_ref::<raywave::Error>()) {
        Some(e) if e.is_bad_input() => 2,
        _ => 1,
    }
}

fn main() {
    let cli = Cli::parse();
    // An interrupt removes the unfinished output file (see raywave::output) and exits 130.
    if let Err(e) = raywave::output::remove_temp_files_on_signals() {
        eprintln!("warning: cannot handle SIGINT and SIGTERM ({e}): an interrupted write may leave a temporary file");
    }
    if let Err(e) = run(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(exit_code(&e));
    }
    // Every Vulkan object is gone by now: leaks and misuse were reported to the counter.
    let errors = raywave::gpu::validation_error_count();
    if errors > 0 {
        eprintln!("error: the Vulkan validation layer reported {errors} error(s)");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Devices => devices(),
        Command::Query(args) => query(args),
        Command::Render(args) => render(args),
        Command::Merge(args) => merge(args),
        Command::Bench(args) => raywave::measure::bench::run(&args),
        Command::Tradeoff(args) => raywave::measure::tradeoff::run(&args),
    }
}

fn query(args: QueryArgs) -> Result<()> {
    // The outputs can be written: found out before any work.
    for path in std::iter::once(&args.out).chain(&args.spawned) {
        raywave::output::check_writable(path)?;
    }
    let mut scene = raywave::scene::load_scene(&args.scene)?;
    args.settings.apply(&mut scene.settings);
    let mut rays = raywave::rayfile::read_rays(&args.rays)?;
    let mut targets = args.spawn.as_deref().map(raywave::rayfile::read_spawn_targets).transpose()?;
    if let Some((first, count)) = args.range {
        let n = rays.len() as u64;
        if first.checked_add(count).is_none_or(|end| end > n) {
            let msg = format!(
                "--range {first},{count} reaches past the {n} rays of {}: FIRST + COUNT must be at most {n}",
                args.rays.display()
            );
            return Err(raywave::Error::Invalid(msg).into());
        }
        let slice = first as usize..(first + count) as usize;
        rays = rays[slice.clone()].to_vec();
        if let Some(t) = &mut targets {
            if t.len() as u64 == n {
                *t = t[slice].to_vec();
            }
        }
    }
    if let Some(t) = &targets {
        if t.len() != rays.len() {
            let msg = format!("{} spawn targets for {} rays: give one per ray", t.len(), rays.len());
            return Err(raywave::Error::Invalid(msg).into());
        }
    }
    let ctx = Context::new(&ContextOptions {
        device: args.device.clone().unwrap_or_default(),
        validation: None,
        cpu_lanes: Some(raywave::render::cpu_lanes(&scene)),
        ..Default::default()
    })
    .context("starting Vulkan")?;
    let mut tracer = raywave::Tracer::new(&ctx, &scene, BvhPreset::default())?;
    if let Some(order) = args.ray_order {
        tracer.reorder = matches!(order, RayOrder::Sorted);
    }
    let bytes = if args.any {
        let occluded = tracer.occluded(&rays)?;
        occluded.iter().map(|&o| if o { "1\n" } else { "0\n" }).collect::<String>().into_bytes()
    } else {
        let hits = tracer.trace(&rays)?;
        if let (Some(targets), Some(path)) = (&targets, &args.spawned) {
            let spawned = tracer.spawn(&hits, targets)?;
            let bytes = raywave::rayfile::encode_rays(&spawned, path);
            raywave::output::write_atomic(path, &bytes).with_context(|| format!("writing {}", path.display()))?;
        }
        raywave::rayfile::encode_hits(&hits, &args.out)
    };
    raywave::output::write_atomic(&args.out, &bytes).with_context(|| format!("writing {}", args.out.display()))?;
    Ok(())
}

/// Create pipelines through the on-disk pipeline cache (unless caches are off); says
/// what it found, for the summary. A corrupt or foreign file is ignored (and replaced).
fn open_pipeline_cache(ctx: &Context) -> Result<String> {
    use raywave::gpu::PipelineCacheLoad;
    let Some(dir) = raywave::shaders::pipeline_cache_dir() else { return Ok("no pipeline cache".into()) };
    Ok(match ctx.use_pipeline_cache(&dir)? {
        PipelineCacheLoad::Loaded(bytes) => format!("pipeline cache {bytes} B"),
        PipelineCacheLoad::Missing | PipelineCacheLoad::AlreadyOpen => "pipeline cache empty".into(),
        PipelineCacheLoad::Rejected(why) => format!("pipeline cache file ignored: {why}"),
    })
}

fn devices() -> Result<()> {
    for d in raywave::gpu::list_devices()? {
        println!(
            "{}: {} ({}, Vulkan {}, {}){}; backends: compute{}",
            d.index,
            d.name,
            d.type_name(),
            d.api_version_string(),
            d.driver,
            if d.usable { "" } else { " [unusable: needs Vulkan 1.3]" },
            if d.ray_query { ", ray-query" } else { "" }
        );
    }
    Ok(())
}

/// The render's progress bar and when the render started; the bar stays hidden for the
/// first half second, so quick renders print only their summary.
static BAR: OnceLock<(indicatif::ProgressBar, Instant)> = OnceLock::new();
static BAR_SHOWN: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
const BAR_DELAY: Duration = Duration::from_millis(500);

fn progress(done: u64, total: u64) {
    use std::sync::atomic::Ordering;
    if let Some((bar, start)) = BAR.get() {
        if start.elapsed() >= BAR_DELAY && !BAR_SHOWN.swap(true, Ordering::Relaxed) {
            bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            bar.enable_steady_tick(Duration::from_millis(250));
        }
        bar.set_length(total);
        bar.set_position(done);
    }
}

fn ms(d: Duration) -> String {
    format!("{:.1} ms", d.as_secs_f64() * 1e3)
}

fn render(args: RenderArgs) -> Result<()> {
    let start = Instant::now();
    // The outputs: one image, a tile part, or one image per frame.
    let outputs: Vec<(Option<u32>, PathBuf)> = match &args.frames {
        Some(frames) => frames.clone().map(|f| Ok((Some(f), frame_path(&args.output, f)?))).collect::<Result<_>>()?,
        None => vec![(None, args.output.clone())],
    };
    // Check the output paths before any work: a bad extension, a missing or read-only
    // directory, a directory in its place fail at once.
    let mut format = raywave::output::Format::Png;
    for (_, path) in &outputs {
        format = raywave::output::check_image_path(path)?;
    }
    if args.tile.is_some() && format != raywave::output::Format::Exr {
        let msg = format!(
            "{}: a tile part is an EXR file (linear, for `raywave merge`): give -o PART.exr",
            args.output.display()
        );
        return Err(raywave::Error::Invalid(msg).into());
    }
    let (mut scene, notes) = match &args.scene {
        Some(path) => {
            let options = raywave::scene::GltfOptions { camera: args.camera };
            raywave::scene::load_scene_with_notes(path, &options)?
        }
        None if args.camera.is_some() => {
            return Err(
                raywave::Error::Invalid("--camera chooses a glTF file's camera: give a glTF file".into()).into()
            );
        }
        None => (raywave::scene::default_scene(), Default::default()),
    };
    // Ignored properties are said once each, never silently (even with --quiet).
    for warning in &notes.warnings {
        eprintln!("warning: {warning}");
    }
    args.settings.apply(&mut scene.settings);
    let mut options = RenderOptions::from_scene(&scene);
    options.spp = args.spp.unwrap_or(options.spp);
    options.seed = args.seed.unwrap_or(options.seed);
    options.width = args.width.unwrap_or(options.width);
    options.height = args.height.unwrap_or(options.height);
    options.preset = args.bvh;
    options.max_depth = args.max_depth.unwrap_or(options.max_depth);
    options.min_weight = args.min_weight.unwrap_or(options.min_weight);
    args.adaptive.apply(&mut options)?;
    if let Some(map) = &args.adaptive.sample_map {
        if raywave::output::check_image_path(map)? != raywave::output::Format::Png {
            return Err(raywave::Error::Invalid(format!("--sample-map {}: write a .png", map.display())).into());
        }
    }
    options.region = args.tile;
    // The cameras of the frames, before any work.
    let cameras: Vec<Option<raywave::scene::Camera>> =
        outputs.iter().map(|(f, _)| f.map(|f| scene.camera_at_frame(f)).transpose()).collect::<Result<_, _>>()?;
    // The final settings (the file's, overridden by flags), before any work: their ranges,
    // the image size limits, and the host memory the image and its encoding take.
    options.check()?;
    let (w, h) = (options.width, options.height);
    let need = options.image_bytes() + raywave::output::encode_bytes(w, h, format);
    raywave::render::check_host_memory(need, &format!("rendering and writing a {w}x{h} {} image", format.name()))?;
    if args.no_cache {
        raywave::shaders::disable_disk_caches();
    }
    let ctx = Context::new(&ContextOptions {
        device: args.device.clone().unwrap_or_default(),
        validation: None,
        cpu_lanes: Some(raywave::render::cpu_lanes(&scene)),
        ..Default::default()
    })
    .context("starting Vulkan")?;
    let pipeline_cache = open_pipeline_cache(&ctx)?;
    let mut renderer = Renderer::new(&ctx, &scene, options.preset)?;
    let chosen = match args.adaptive.target_flip {
        Some(flip) => {
            let choice = raywave::measure::tradeoff::choose_target_error(&mut renderer, &options, flip)?;
            options.target_error = choice.target_error;
            Some(choice)
        }
        None => None,
    };
    if args.kernel_times && !ctx.time_kernels(true) {
        eprintln!("warning: --kernel-times: device \"{}\" writes no timestamps on its queue", ctx.info().name);
    }
    let bar = indicatif::ProgressBar::new(u64::from(options.spp));
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} rendering [{bar:30}] {pos}/{len} passes, {elapsed}")
            .expect("valid template"),
    );
    // The bar appears only on renders longer than BAR_DELAY (see `progress`).
    bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    if !args.quiet {
        let _ = BAR.set((bar.clone(), Instant::now()));
        options.progress = Some(progress);
    }
    let mut stats = raywave::render::RenderStats::default();
    for ((_, path), camera) in outputs.iter().zip(&cameras) {
        if let Some(camera) = camera {
            renderer.set_camera(camera);
        }
        let (image, s) = renderer.render(&options)?;
        stats = s;
        match options.region {
            Some(tile) => {
                let key = options.work_key(renderer.scene());
                let info = raywave::parts::PartInfo {
                    tile,
                    width: options.width,
                    height: options.height,
                    key,
                    settings: options.settings_text(),
                };
                raywave::parts::write_part(path, &image, &info)?;
            }
            None => raywave::output::save_with(&image, path, args.tonemap)?,
        }
        if let Some(map) = &args.adaptive.sample_map {
            let uniform = vec![options.spp; image.pixels.len()];
            let counts = renderer.sample_counts().unwrap_or(&uniform);
            let most = if renderer.sample_counts().is_some() { options.max_spp } else { options.spp };
            let png = sample_map_png(counts, image.width, image.height, options.spp, most)?;
            raywave::output::write_atomic(map, &png).with_context(|| format!("writing {}", map.display()))?;
        }
    }
    bar.finish_and_clear();
    if !args.quiet {
        let info = ctx.info();
        let what = match (&args.tile, outputs.len()) {
            (Some(tile), _) => format!("{} (tile {tile} of ", args.output.display()),
            (None, 1) => format!("{} (", args.output.display()),
            (None, n) => format!("{n} frames {} .. {} (", outputs[0].1.display(), outputs[n - 1].1.display()),
        };
        println!("wrote {what}{}x{}, {} spp) on {}", options.width, options.height, options.spp, info.name);
        for line in &notes.summary {
            println!("  {line}");
        }
        if let Some(counts) = renderer.sample_counts() {
            let at = |n: u32| counts.iter().filter(|&&c| c == n).count() as f64 * 100.0 / counts.len().max(1) as f64;
            println!(
                "  adaptive sampling: target error {}, {} spp first pass, at most {}: {:.2} spp mean ({:.1}% of pixels first pass only, {:.1}% at the most)",
                options.target_error,
                options.spp,
                options.max_spp,
                stats.samples as f64 / counts.len().max(1) as f64,
                at(options.spp),
                at(options.max_spp)
            );
        }
        if let (Some(c), Some(flip)) = (&chosen, args.adaptive.target_flip) {
            println!("  target FLIP {flip}: {c}");
        }
        let build = match stats.accel_build {
            Some(t) => format!("backend ray-query: acceleration structures built by the driver in {}", ms(t)),
            None => format!("BVH build {}", ms(stats.bvh_build)),
        };
        println!(
            "  {build} | shader compile {} ({} cached) + pipelines {} ({}) | trace {} | {} rays ({} secondary, depth {}), {:.2} Mrays/s",
            ms(stats.compile.compose_and_translate),
            stats.compile.cache_hits,
            ms(stats.compile.pipeline_create),
            pipeline_cache,
            ms(stats.trace),
            stats.rays,
            stats.secondary_rays,
            stats.deepest,
            stats.mrays_per_second()
        );
        let first: Vec<String> =
            renderer.first_dispatches().iter().map(|(name, t)| format!("{name} {}", ms(*t))).collect();
        println!("  first dispatch of each kernel (on lavapipe, its compile): {}", first.join(", "));
        let warmed = renderer.warmed_kernels();
        if !warmed.is_empty() {
            println!("  handed to a second device to compile meanwhile: {}", warmed.join(", "));
        }
        let times = ctx.kernel_times();
        if args.kernel_times && !times.is_empty() {
            let all: std::time::Duration = times.iter().map(|k| k.time).sum();
            let each: Vec<String> = times
                .iter()
                .map(|k| {
                    let share = 100.0 * k.time.as_secs_f64() / all.as_secs_f64().max(1e-12);
                    format!("{} {} in {} dispatches ({share:.0}%)", k.kernel, ms(k.time), k.dispatches)
                })
                .collect();
            println!("  device time per kernel (timestamps, first dispatches apart): {}", each.join(", "));
        }
        println!(
            "  GPU memory: scene {:.2} MiB, queues {:.2} MiB | total {}",
            stats.scene_bytes as f64 / 1048576.0,
            stats.working_bytes as f64 / 1048576.0,
            ms(start.elapsed())
        );
    }
    Ok(())
}

/// The output of frame `frame`: the pattern's `{}` or `{:0N}` (N digits, zero-padded)
/// replaced by the frame number.
fn frame_path(pattern: &std::path::Path, frame: u32) -> Result<PathBuf> {
    let text = pattern.to_string_lossy();
    let name = if let Some(at) = text.find("{}") {
        format!("{}{frame}{}", &text[..at], &text[at + 2..])
    } else if let Some(at) = text.find("{:0") {
        let rest = &text[at + 3..];
        let end = rest.find('}').unwrap_or(rest.len());
        let digits: usize = rest[..end].parse().map_err(|_| bad_pattern(pattern))?;
        format!("{}{frame:0digits$}{}", &text[..at], &rest[(end + 1).min(rest.len())..])
    } else {
        return Err(bad_pattern(pattern));
    };
    Ok(PathBuf::from(name))
}

fn bad_pattern(pattern: &std::path::Path) -> anyhow::Error {
    raywave::Error::Invalid(format!(
        "{}: --frames writes one image a frame: give -o a pattern with {{}} or {{:04}} for the frame number, \
         e.g. frame_{{:04}}.png",
        pattern.display()
    ))
    .into()
}

fn merge(args: MergeArgs) -> Result<()> {
    raywave::output::check_image_path(&args.output)?;
    let mut parts = Vec::with_capacity(args.parts.len());
    for path in &args.parts {
        let (info, image) = raywave::parts::read_part(path)?;
        parts.push(raywave::parts::Part { path: path.clone(), info, image });
    }
    let image = raywave::parts::merge(&parts)?;
    drop(parts);
    raywave::output::save_with(&image, &args.output, args.tonemap)?;
    Ok(())
}
