//! The wavefront loop. Per tile of pixels and per sample pass, camera rays fill the
//! level-0 queue; then, chunk by chunk: intersect closest -> shade (background, ambient,
//! a shadow ray per light, children in fixed slots) -> intersect any (shadow rays) ->
//! accumulate (per-pixel runs, in order) -> compact (children, in parent order, into the
//! next level's queue). A level's queue is processed depth first: each chunk's children
//! are traced to the end before the next chunk, so no queue ever overflows and a ray tree
//! of any depth needs (depth + 1) queues of one tile. Stages meet only in named buffers.

use super::{bind_list, camera_params, CompileStats, GpuScene, SceneData, StageKernels};
use crate::bvh::BvhPreset;
use crate::error::{Error, Result};
use crate::gpu::{Bind, Buffer, Context, Kernel, Recording};
use crate::layout::{CameraParams, Hit, PassParams, PathState, Ray, QUERY_ANY};
use crate::output::{Image, Region};
use crate::scene::{check_max_spp, check_target_error, Sampling, Scene, MAX_RAY_DEPTH};
use crate::shaders::Stage;
use std::time::{Duration, Instant};

/// How to render; `from_scene` takes the scene's own settings.
#[derive(Clone, Debug)]
pub struct RenderOptions {
    pub spp: u32,    // jittered samples per pixel
    pub seed: u32,   // RNG seed: same seed, same device, same bytes
    pub width: u32,  // image width in pixels
    pub height: u32, // image height in pixels
    pub preset: BvhPreset,
    pub max_depth: u32,   // mirror and glass bounces followed
    pub min_weight: f32,  // secondary rays of a lower weight are dropped
    pub tile_pixels: u32, // pixels per tile (0: as many as the device's buffer range allows)
    /// Uniform: `spp` samples in every pixel. Adaptive: a first pass of `spp`, then rounds
    /// doubling the samples of the pixels whose estimated error is above `target_error`,
    /// up to `max_spp` (see `Renderer::render`).
    pub sampling: Sampling,
    pub target_error: f32,
    pub max_spp: u32,
    /// The part of the width x height image to render (None: all of it). Its pixels come
    /// out bit for bit as in the whole image's render: a sample's jitter hashes the pixel's
    /// place in the whole image, and no sum depends on how the work is cut.
    pub region: Option<Region>,
    /// Called after each sample pass of each tile with (passes done, passes in all).
    pub progress: Option<fn(u64, u64)>,
}

impl RenderOptions {
    pub fn from_scene(scene: &Scene) -> RenderOptions {
        RenderOptions {
            spp: scene.settings.spp,
            seed: scene.settings.seed,
            width: scene.camera.width,
            height: scene.camera.height,
            preset: BvhPreset::default(),
            max_depth: scene.settings.max_depth,
            min_weight: scene.settings.min_weight,
            tile_pixels: 0,
            sampling: scene.settings.sampling,
            target_error: scene.settings.target_error,
            max_spp: scene.settings.max_spp,
            region: None,
            progress: None,
        }
    }
}

/// The widest or tallest image: PNG and OpenEXR store a side as a 31-bit number.
pub const MAX_IMAGE_SIDE: u32 = i32::MAX as u32;

/// The most pixels of one image: kernels index pixels by a u32. Host memory for the image
/// (12 bytes a pixel, more to encode it) usually runs out long before.
pub const MAX_IMAGE_PIXELS: u64 = u32::MAX as u64;

impl RenderOptions {
    /// The options' ranges and the image size limits, checked before any work (no device
    /// needed; `Renderer::render` checks memory too).
    pub fn check(&self) -> Result<()> {
        let (w, h) = (self.width, self.height);
        let invalid = |msg: String| Err(Error::Invalid(msg));
        if self.spp == 0 {
            return invalid("spp (samples per pixel) must be at least 1".into());
        }
        if w == 0 || h == 0 {
            return invalid(format!("a {w}x{h} image has no pixels: width and height must be at least 1"));
        }
        if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE {
            return invalid(format!(
                "a {w}x{h} image is too large: a side may be at most {MAX_IMAGE_SIDE} pixels (PNG and OpenEXR)"
            ));
        }
        let pixels = w as u64 * h as u64;
        if pixels > MAX_IMAGE_PIXELS {
            return invalid(format!(
                "a {w}x{h} image is too large: {pixels} pixels, more than the {MAX_IMAGE_PIXELS} the kernels index"
            ));
        }
        if self.region.is_some() && self.sampling == Sampling::Adaptive {
            // An adaptive pixel's error reads its neighbours, which a region cuts off at
            // its edges: its parts would not merge into the whole image's render.
            return invalid(
                "a region (--tile) renders uniform sampling only: adaptive sampling reads neighbouring pixels \
                 across its edges"
                    .into(),
            );
        }
        if let Some(r) = self.region {
            if !r.fits(w, h) {
                return invalid(format!(
                    "the tile {r} (X,Y,W,H) is not inside the {w}x{h} image: it must have pixels and end within it"
                ));
            }
        }
        if self.max_depth > MAX_RAY_DEPTH {
            return invalid(format!("max_depth must be at most {MAX_RAY_DEPTH}, got {}", self.max_depth));
        }
        if !(0.0..1.0).contains(&self.min_weight) {
            return invalid(format!("min_weight must be in [0, 1), got {}", self.min_weight));
        }
        if self.sampling == Sampling::Adaptive {
            check_target_error(self.target_error).map_err(Error::Invalid)?;
            check_max_spp(self.spp, self.max_spp).map_err(Error::Invalid)?;
        }
        Ok(())
    }

    /// The settings that decide a render's pixels, in words (`region`, `tile_pixels` and
    /// `progress` decide none).
    pub fn settings_text(&self) -> String {
        format!(
            "{}x{} spp={} seed={} max_depth={} min_weight={} bvh={:?}",
            self.width, self.height, self.spp, self.seed, self.max_depth, self.min_weight, self.preset
        )
    }

    /// A hash of what decides the pixels of a render of `scene` with these options: the
    /// scene (its data, not where its files lie), [`Self::settings_text`] and raywave's
    /// version. Parts of one render share it (`raywave merge` checks); FNV-1a, the same on
    /// every machine.
    pub fn work_key(&self, scene: &Scene) -> u64 {
        use std::fmt::Write as _;
        let mut scene = scene.clone();
        for m in scene.meshes.iter_mut().chain(&mut scene.instance_meshes) {
            m.source = None;
        }
        for t in &mut scene.textures {
            t.path = t.path.file_name().map(Into::into).unwrap_or_default();
        }
        let mut h = crate::files::Fnv::default();
        let _ = write!(h, "raywave {}\n{scene:?}\n{}", env!("CARGO_PKG_VERSION"), self.settings_text());
        h.0
    }

    /// The part of the image rendered: `region`, else the whole image.
    pub fn region(&self) -> Region {
        self.region.unwrap_or(Region::whole(self.width, self.height))
    }

    /// Bytes of host memory the rendered image (or region) takes (linear f32 RGB).
    pub fn image_bytes(&self) -> u64 {
        self.region().pixels() * size_of::<[f32; 3]>() as u64
    }
}

/// Bytes of memory the system can give this process now without swapping: MemAvailable
/// in /proc/meminfo (None where it is not known).
pub fn host_memory_available() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kib: u64 = line.trim_start_matches("MemAvailable:").trim().trim_end_matches("kB").trim().parse().ok()?;
    Some(kib * 1024)
}

/// Fail unless `need` bytes of host memory are available (see [`host_memory_available`];
/// nothing is checked where that is unknown). `what` says what needs them.
pub fn check_host_memory(need: u64, what: &str) -> Result<()> {
    match host_memory_available() {
        Some(available) if need > available => Err(Error::Invalid(format!(
            "{what} needs {} of host memory, but {} is available (MemAvailable in /proc/meminfo): \
             render a smaller image",
            format_bytes(need),
            format_bytes(available)
        ))),
        _ => Ok(()),
    }
}

/// Bytes for messages: "1.50 GiB", "12.0 MiB", "512 B".
pub fn format_bytes(n: u64) -> String {
    match n {
        n if n >= 1 << 30 => format!("{:.2} GiB", n as f64 / (1u64 << 30) as f64),
        n if n >= 1 << 20 => format!("{:.1} MiB", n as f64 / (1u64 << 20) as f64),
        n => format!("{n} B"),
    }
}

/// Where the time went and what was traced.
#[derive(Clone, Copy, Debug, Default)]
pub struct RenderStats {
    pub bvh_build: Duration,
    /// The ray-query backend: submission to completion of the driver's acceleration-
    /// structure builds (None under the compute backend, whose BVH is `bvh_build`).
    pub accel_build: Option<Duration>,
    pub compile: CompileStats,
    pub upload: Duration,
    pub trace: Duration,     // submission to completion of every render pass
    pub rays: u64,           // camera and secondary rays traced, plus shadow-ray slots
    pub secondary_rays: u64, // mirror and glass rays among them
    pub deepest: u32,        // deepest level of the ray tree that had rays
    pub scene_bytes: u64,    // device memory of the scene's buffers
    pub working_bytes: u64,  // device memory of the per-tile queues
    pub samples: u64,        // camera rays (samples) in all pixels
}

impl RenderStats {
    pub fn mrays_per_second(&self) -> f64 {
        self.rays as f64 / self.trace.as_secs_f64().max(1e-9) / 1e6
    }
}

/// A scene on the device with its composed kernels, ready to render.
pub struct Renderer {
    ctx: Context,
    scene: GpuScene,
    camera_scene: Scene,
    generate: StageKernels,
    intersect: StageKernels,
    shade: StageKernels,
    accumulate: StageKernels,
    compact: StageKernels,
    adaptive: Option<StageKernels>, // composed at the first adaptive render
    sample_counts: Option<Vec<u32>>,
    stats: RenderStats,
    /// The kernels compiled on a second device meanwhile (lavapipe; `warm_kernels`).
    _warmup: Option<crate::gpu::Warmup>,
}

/// One level of the ray tree: a queue of rays and their path states.
struct Level {
    rays: Buffer<Ray>,
    paths: Buffer<PathState>,
}

/// Device memory the queues of one tile may take; deep ray trees get smaller tiles.
const QUEUE_BUDGET: u64 = 256 << 20;

/// The most pixels one tile holds: every queue of a tile stays inside the device's maximum
/// storage-buffer range (128 MiB on lavapipe), and all of them together inside
/// `QUEUE_BUDGET` with (levels) ray-tree levels.
fn tile_pixels(ctx: &Context, pixels: u32, lights: u32, levels: u32) -> u32 {
    let range = ctx.info().max_storage_buffer_range as u64;
    let widest = (size_of::<Hit>() as u64).max(size_of::<Ray>() as u64 * lights.max(1) as u64);
    let level = (size_of::<Ray>() + size_of::<PathState>()) as u64;
    // Per pixel of a tile: its queue entry at each level, the accumulator, and per ray of
    // a (half-tile) chunk: hit, contribution, child slots and counts, shadow-ray slots.
    let per_chunk_ray = size_of::<Hit>() as u64 + 16 + 8 + 2 * level + lights as u64 * (size_of::<Ray>() as u64 + 20);
    // The accumulator holds one sum per pixel and level.
    let accum = 16 * levels as u64;
    let per_pixel = levels as u64 * level + accum + per_chunk_ray / 2;
    (range / widest).min(range / accum).min(QUEUE_BUDGET / per_pixel).min(1 << 20).min(pixels as u64).max(1) as u32
}

/// On a driver that compiles at the first dispatch (`gpu::warm_up_helps`), the kernels
/// a render dispatches after its largest one (in `stages`' order, the order a render
/// first dispatches them) are compiled on a second device meanwhile, while this one
/// compiles the others at their first dispatch: on two cores, the intersect kernel
/// beside shade and accumulate.
fn warm_kernels(ctx: &Context, stages: &[&StageKernels]) -> Option<crate::gpu::Warmup> {
    if !crate::gpu::warm_up_helps(ctx) {
        return None;
    }
    let kernels: Vec<&Kernel> = stages.iter().flat_map(|s| &s.kernels).collect();
    let largest = (0..kernels.len()).max_by_key(|&i| kernels[i].spirv_words())?;
    Some(crate::gpu::warm_up(ctx, &kernels[largest + 1..]))
}

impl Renderer {
    pub fn new(ctx: &Context, scene: &Scene, preset: BvhPreset) -> Result<Renderer> {
        Renderer::from_data(ctx, scene, &SceneData::new(scene, preset))
    }

    /// A renderer of prepared scene arrays (`scene` gives the camera), e.g. the
    /// everything-enabled variant of `render::everything_enabled`.
    pub fn from_data(ctx: &Context, scene: &Scene, data: &SceneData) -> Result<Renderer> {
        let upload_start = Instant::now();
        let gpu = GpuScene::upload(ctx, data)?;
        let upload = upload_start.elapsed();
        let f = gpu.features.clone();
        let mut compile = CompileStats::default();
        let generate = StageKernels::new(ctx, Stage::Generate, &f, &["generate"], &mut compile)?;
        let entries: &[&str] = if f.shading.transmit_shadows { &["intersect", "transmit"] } else { &["intersect"] };
        let intersect = StageKernels::new(ctx, Stage::Intersect, &f, entries, &mut compile)?;
        let shade = StageKernels::new(ctx, Stage::Shade, &f, &["shade"], &mut compile)?;
        let accumulate = StageKernels::new(ctx, Stage::Accumulate, &f, &["accumulate"], &mut compile)?;
        let compact =
            StageKernels::new(ctx, Stage::Compact, &f, &["scan_blocks", "scan_sums", "scatter"], &mut compile)?;
        // Kernels raywave's SPIR-V cache held were compiled on this machine before, so
        // Mesa's shader cache most likely holds their code too: no warm-up then.
        let all_cached = compile.cache_hits == compile.compositions;
        let warmup = (!all_cached).then(|| warm_kernels(ctx, &[&generate, &intersect, &shade, &accumulate])).flatten();
        let stats = RenderStats {
            bvh_build: data.bvh_build_time(),
            accel_build: gpu.acceleration_structure_build_time(),
            compile,
            upload,
            scene_bytes: gpu.size_bytes(),
            ..Default::default()
        };
        Ok(Renderer {
            ctx: ctx.clone(),
            scene: gpu,
            camera_scene: scene.clone(),
            generate,
            intersect,
            shade,
            accumulate,
            compact,
            adaptive: None,
            sample_counts: None,
            stats,
            _warmup: warmup,
        })
    }

    /// Before a render allocates anything: the device memory of its buffers (the scene's,
    /// the queues and the read-back) against the device's largest device-local heap, and
    /// the host memory of the image (and, on a CPU device, of the buffers) against what
    /// the host has available. Sizes are counted from above.
    fn check_memory(
        &self,
        options: &RenderOptions,
        accum: usize,
        chunk: usize,
        slots: usize,
        children: usize,
        queued: usize,
    ) -> Result<()> {
        let adaptive = if options.sampling == Sampling::Adaptive { accum } else { 0 }; // counted from above
        let info = self.ctx.info();
        let (ray, path, hit) = (size_of::<Ray>() as u64, size_of::<PathState>() as u64, size_of::<Hit>() as u64);
        let (accum, chunk, slots, children, queued) =
            (accum as u64, chunk as u64, slots as u64, children as u64, queued as u64);
        let working = chunk * (hit + 16 + 4 + 4 + 4)          // hits, contrib, child counts, offsets, block sums
            + accum * 16 * 2                                   // accum (a sum per pixel and level), its read-back copy
            + slots * (ray + 16 + 16)                          // shadow rays, contributions, occlusion
            + children * (ray + path)                          // child rays and paths
            + queued * (ray + path)                            // every level's queue
            + adaptive as u64 * 16                             // sample counts, offsets, list, sums
            + 64 * 1024; // camera, counters, alignment
        let scene = self.scene.size_bytes();
        let (w, h) = (options.width, options.height);
        let device_need = scene + working;
        if device_need > info.device_memory_bytes {
            return Err(Error::Invalid(format!(
                "a {w}x{h} render needs {} of device memory ({} scene, {} queues), more than the {} of device \
                 \"{}\": render a smaller image or a smaller max_depth",
                format_bytes(device_need),
                format_bytes(scene),
                format_bytes(working),
                format_bytes(info.device_memory_bytes),
                info.name
            )));
        }
        let on_host = if info.is_cpu() { working } else { 0 }; // lavapipe's memory is the host's
        check_host_memory(options.image_bytes() + on_host, &format!("a {w}x{h} image"))
    }

    /// The scene it renders, with the camera last set.
    pub fn scene(&self) -> &Scene {
        &self.camera_scene
    }

    /// Render from `camera` from now on (a frame of a camera path): the scene's buffers
    /// and kernels stay as they are.
    pub fn set_camera(&mut self, camera: &crate::scene::Camera) {
        self.camera_scene.camera = camera.clone();
    }

    /// The scene arrays split over several bindings, and how (none on most scenes).
    pub fn splits(&self) -> &[(&'static str, crate::shaders::Split)] {
        &self.scene.features.splits
    }

    /// The scene arrays bound as uniform buffers, with their lengths (small read-only
    /// arrays, on CPU devices: `gpu::ContextOptions::uniform_tables`).
    pub fn uniforms(&self) -> &[(&'static str, u32)] {
        &self.scene.features.uniforms
    }

    /// The composed modules of each stage (what the scene pulled in).
    pub fn modules(&self) -> Vec<(Stage, Vec<String>)> {
        [&self.generate, &self.intersect, &self.shade, &self.accumulate, &self.compact]
            .iter()
            .map(|k| (k.composition.stage, k.composition.modules.clone()))
            .collect()
    }

    /// Each kernel that has run, with the time of its first dispatch, submitted on its own
    /// (on lavapipe, which compiles at the first dispatch, nearly all of it is the compile).
    pub fn first_dispatches(&self) -> Vec<(&str, Duration)> {
        [&self.generate, &self.intersect, &self.shade, &self.accumulate, &self.compact]
            .into_iter()
            .chain(&self.adaptive)
            .flat_map(|k| &k.kernels)
            .filter_map(|k| Some((k.name.as_str(), k.first_dispatch()?)))
            .collect()
    }

    /// The kernels compiled on a second device while this one compiled the others
    /// (`warm_kernels`; empty on other drivers and when the caches were warm).
    pub fn warmed_kernels(&self) -> Vec<&str> {
        [&self.generate, &self.intersect, &self.shade, &self.accumulate]
            .into_iter()
            .flat_map(|k| &k.kernels)
            .filter(|k| k.warmed())
            .map(|k| k.name.as_str())
            .collect()
    }

    /// The samples each pixel got in the last render, row by row, when it was adaptive.
    pub fn sample_counts(&self) -> Option<&[u32]> {
        self.sample_counts.as_deref()
    }

    /// Render the image. Adaptive sampling (`options.sampling`) runs, per tile, the first
    /// pass of `spp` samples in every pixel, then rounds: the error of each pixel that got
    /// every sample so far is estimated (its tone-mapped mean against its neighbours',
    /// over sqrt(n), shaders/adaptive.wgsl), those above the target are compacted into an
    /// active list in pixel order, and each gets samples n..min(2n, max_spp) through the
    /// same wavefront passes; until no pixel is active or max_spp is reached. Sample k of
    /// a pixel is the uniform render's sample k, whatever round adds it, and each pixel is
    /// divided by its own count.
    pub fn render(&mut self, options: &RenderOptions) -> Result<(Image, RenderStats)> {
        options.check()?;
        let adaptive = options.sampling == Sampling::Adaptive;
        if adaptive && self.adaptive.is_none() {
            let entries = ["generate_active", "estimate", "active_sums", "active_scatter"];
            let mut compile = CompileStats::default();
            let k = StageKernels::new(&self.ctx, Stage::Adaptive, &self.scene.features, &entries, &mut compile)?;
            self.stats.compile.compose_and_translate += compile.compose_and_translate;
            self.stats.compile.pipeline_create += compile.pipeline_create;
            self.stats.compile.spirv_bytes += compile.spirv_bytes;
            self.stats.compile.cache_hits += compile.cache_hits;
            self.stats.compile.compositions += compile.compositions;
            self.adaptive = Some(k);
        }
        self.sample_counts = None;
        let ctx = &self.ctx;
        let (w, h) = (options.width, options.height);
        let region = options.region();
        let pixels = region.width * region.height; // fits: checked above
        let lights = self.scene.features.lights;
        let sh = &self.scene.features.shading;
        let spawns = options.max_depth > 0 && (sh.mirror || sh.glass);
        let levels = if spawns { options.max_depth + 1 } else { 1 };
        let mut tile = tile_pixels(ctx, pixels, lights, levels) as usize;
        if options.tile_pixels > 0 {
            tile = tile.min(options.tile_pixels.max(2) as usize);
        }
        // A chunk's children (at most two a ray) must fit in one level's queue.
        let chunk = if spawns { tile.div_ceil(2) } else { tile };
        let slots = chunk * lights as usize;
        let children = if spawns { 2 * chunk } else { 0 };
        // Every level's queue holds a tile of camera rays, or all the children of a chunk.
        let capacity = tile.max(children);
        let adaptive_pixels = if adaptive { tile } else { 0 };
        self.check_memory(options, tile * levels as usize, chunk, slots, children, capacity * levels as usize)?;
        let tree_levels = levels as usize;

        let camera = CameraParams {
            region_x: region.x,
            region_y: region.y,
            region_width: region.width,
            accum_stride: tile as u32,
            ..camera_params(&self.camera_scene, w, h)
        };
        let camera: Buffer<CameraParams> = Buffer::from_slice(ctx, &[camera], "camera")?;
        let hits = Buffer::<Hit>::new(ctx, chunk, "hits")?;
        let contrib = Buffer::<[f32; 4]>::new(ctx, chunk, "contrib")?;
        let mut accum = Buffer::<[f32; 4]>::new(ctx, tile * tree_levels, "accum")?;
        let shadow_rays = Buffer::<Ray>::new(ctx, slots, "shadow_rays")?;
        let shadow_contrib = Buffer::<[f32; 4]>::new(ctx, slots, "shadow_contrib")?;
        let transmit = sh.transmit_shadows;
        let occluded = Buffer::<u32>::new(ctx, if transmit { 0 } else { slots }, "occluded")?;
        let transmittance = Buffer::<[f32; 4]>::new(ctx, if transmit { slots } else { 0 }, "transmittance")?;
        let child_count = Buffer::<u32>::new(ctx, chunk, "child_count")?;
        let child_rays = Buffer::<Ray>::new(ctx, children, "child_rays")?;
        let child_paths = Buffer::<PathState>::new(ctx, children, "child_paths")?;
        let block_sums =
            Buffer::<u32>::new(ctx, chunk.div_ceil(self.scene.features.threads_per_group() as usize), "block_sums")?;
        let mut queue_count = Buffer::<u32>::new(ctx, 1, "queue_count")?;
        // Adaptive sampling's: each tile pixel's sample count, the active list, the scan.
        let tpg = self.scene.features.threads_per_group();
        let mut spp_count = Buffer::<u32>::new(ctx, adaptive_pixels, "spp_count")?;
        let active = Buffer::<u32>::new(ctx, adaptive_pixels, "active")?;
        let active_offset = Buffer::<u32>::new(ctx, adaptive_pixels, "active_offset")?;
        let pixel_block_sums = Buffer::<u32>::new(ctx, adaptive_pixels.div_ceil(tpg as usize), "pixel_block_sums")?;
        let mut active_count = Buffer::<u32>::new(ctx, adaptive as usize, "active_count")?;
        let mut counts: Vec<u32> = Vec::new();
        let new_level = |d: usize| -> Result<Level> {
            Ok(Level {
                rays: Buffer::new(ctx, capacity, &format!("queue {d} rays"))?,
                paths: Buffer::new(ctx, capacity, &format!("queue {d} paths"))?,
            })
        };
        let mut levels = vec![new_level(0)?];

        let mut stats = self.stats;

        let mut image =
            Image { width: region.width, height: region.height, pixels: Vec::with_capacity(pixels as usize) };
        let most = if adaptive { options.max_spp } else { options.spp };
        let total_passes = (pixels as usize).div_ceil(tile) as u64 * most as u64;
        let mut done = 0u64;
        for tile_first in (0..pixels as usize).step_by(tile) {
            let count = tile.min(pixels as usize - tile_first) as u32;
            let base = PassParams {
                seed: options.seed,
                max_depth: options.max_depth,
                min_weight: options.min_weight,
                tile_first: tile_first as u32,
                ..Default::default()
            };
            let mut rec = Recording::new(ctx)?;
            rec.fill(&accum, 0);
            if adaptive {
                rec.fill(&spp_count, options.spp);
            }
            stats.trace += rec.submit()?;
            // Sample passes: the first pass's, one per sample over every pixel of the tile;
            // then each adaptive round's batches (first list entry, pixels, first sample,
            // samples): one pass of pixels x samples camera rays, a pixel's samples adjacent
            // (one run for accumulate), at most a tile of them.
            let mut round_end = options.spp;
            let mut sample = 0; // the first pass's next sample
            let mut batches: Vec<(u32, u32, u32, u32)> = Vec::new(); // the round's, last first
            loop {
                let (rays, gen, from_list) = if sample < options.spp {
                    sample += 1;
                    (count, PassParams { count, sample: sample - 1, ..base }, false)
                } else if let Some((first, n, s0, k)) = batches.pop() {
                    (n * k, PassParams { count: n * k, sample: s0, depth: k, offset: first, ..base }, true)
                } else {
                    if !adaptive || round_end >= options.max_spp {
                        break;
                    }
                    let next = round_end.saturating_mul(2).min(options.max_spp);
                    let k = self.adaptive.as_ref().expect("composed above");
                    let named: [(&str, &dyn Bind); 5] = [
                        ("accum", &accum),
                        ("spp_count", &spp_count),
                        ("active_offset", &active_offset),
                        ("block_sums", &pixel_block_sums),
                        ("active_count", &active_count),
                    ];
                    let mut all: Vec<(&str, &dyn Bind)> =
                        vec![("camera", &camera), ("rays", &levels[0].rays), ("paths", &levels[0].paths)];
                    all.extend(named);
                    all.push(("active_pixels", &active));
                    let bindings = bind_list(&k.composition.bindings, &self.scene, &all);
                    let p =
                        PassParams { count, sample: round_end, depth: next, min_weight: options.target_error, ..base };
                    let mut rec = Recording::new(ctx)?;
                    rec.dispatch(&k.kernels[1], &bindings, &p, count)?;
                    rec.dispatch(&k.kernels[2], &bindings, &p, tpg)?;
                    // A thread per run of tpg pixels (adaptive.wgsl).
                    rec.dispatch(&k.kernels[3], &bindings, &p, count.div_ceil(tpg))?;
                    stats.trace += rec.submit()?;
                    let n = active_count.read(ctx)?[0];
                    if n == 0 {
                        break;
                    }
                    let sub = (next - round_end).min(tile as u32);
                    for s0 in (round_end..next).step_by(sub as usize) {
                        let k = sub.min(next - s0);
                        let per = (tile as u32 / k).max(1);
                        for f in (0..n).step_by(per as usize) {
                            batches.push((f, per.min(n - f), s0, k));
                        }
                    }
                    batches.reverse();
                    round_end = next;
                    continue;
                };
                let mut rec = Recording::new(ctx)?;
                let named: [(&str, &dyn Bind); 9] = [
                    ("camera", &camera),
                    ("rays", &levels[0].rays),
                    ("paths", &levels[0].paths),
                    ("active_pixels", &active),
                    ("accum", &accum),
                    ("spp_count", &spp_count),
                    ("active_offset", &active_offset),
                    ("block_sums", &pixel_block_sums),
                    ("active_count", &active_count),
                ];
                let k = if from_list { self.adaptive.as_ref().expect("composed above") } else { &self.generate };
                rec.dispatch(&k.kernels[0], &bind_list(&k.composition.bindings, &self.scene, &named), &gen, rays)?;
                stats.trace += rec.submit()?;
                // Depth-first over the ray tree: (level, next chunk offset, rays in the level).
                let mut todo: Vec<(usize, u32, u32)> = vec![(0, 0, rays)];
                while let Some(top) = todo.last_mut() {
                    let (d, offset, n) = *top;
                    if offset >= n {
                        todo.pop();
                        continue;
                    }
                    let m = (chunk as u32).min(n - offset);
                    top.1 += m;
                    let last_level = d as u32 >= options.max_depth || !spawns;
                    if !last_level && levels.len() < d + 2 {
                        levels.push(new_level(d + 1)?);
                    }
                    let p = PassParams { count: m, sample: gen.sample, offset, depth: d as u32, ..base };
                    let (cur, next) = (&levels[d], levels.get(d + 1).unwrap_or(&levels[d]));
                    let named: [(&str, &dyn Bind); 17] = [
                        ("rays", &cur.rays),
                        ("paths", &cur.paths),
                        ("hits", &hits),
                        ("contrib", &contrib),
                        ("accum", &accum),
                        ("shadow_rays", &shadow_rays),
                        ("shadow_contrib", &shadow_contrib),
                        ("occluded", &occluded),
                        ("transmittance", &transmittance),
                        ("child_count", &child_count),
                        ("child_rays", &child_rays),
                        ("child_paths", &child_paths),
                        ("block_sums", &block_sums),
                        ("queue_count", &queue_count),
                        ("next_rays", &next.rays),
                        ("next_paths", &next.paths),
                        ("camera", &camera),
                    ];
                    let mut rec = Recording::new(ctx)?;
                    rec.dispatch(
                        &self.intersect.kernels[0],
                        &bind_list(&self.intersect.composition.bindings, &self.scene, &named),
                        &p,
                        m,
                    )?;
                    rec.dispatch(
                        &self.shade.kernels[0],
                        &bind_list(&self.shade.composition.bindings, &self.scene, &named),
                        &p,
                        m,
                    )?;
                    if lights > 0 {
                        // The occlusion entry reads the shadow queue from its start.
                        let mut shadow = named;
                        shadow[0] = ("rays", &shadow_rays);
                        let ps = PassParams { count: m * lights, offset: 0, query: QUERY_ANY, ..p };
                        rec.dispatch(
                            &self.intersect.kernels[if transmit { 1 } else { 0 }],
                            &bind_list(&self.intersect.composition.bindings, &self.scene, &shadow),
                            &ps,
                            m * lights,
                        )?;
                    }
                    rec.dispatch(
                        &self.accumulate.kernels[0],
                        &bind_list(&self.accumulate.composition.bindings, &self.scene, &named),
                        &p,
                        m,
                    )?;
                    if !last_level {
                        // A thread per run of threads_per_group parents (compact.wgsl).
                        let c = &self.compact;
                        let pc = PassParams { offset: 0, ..p };
                        let tpg = self.scene.features.threads_per_group();
                        let runs = m.div_ceil(tpg);
                        let bound = bind_list(&c.composition.bindings, &self.scene, &named);
                        rec.dispatch(&c.kernels[0], &bound, &pc, runs)?;
                        rec.dispatch(&c.kernels[1], &bound, &pc, tpg)?;
                        rec.dispatch(&c.kernels[2], &bound, &pc, runs)?;
                    }
                    stats.trace += rec.submit()?;
                    stats.rays += m as u64 * (1 + lights as u64);
                    if d > 0 {
                        stats.secondary_rays += m as u64;
                    }
                    stats.deepest = stats.deepest.max(d as u32);
                    if !last_level {
                        let children = queue_count.read(ctx)?[0];
                        if children > 0 {
                            todo.push((d + 1, 0, children));
                        }
                    }
                }
                done += 1;
                if let Some(progress) = options.progress {
                    progress(done, total_passes);
                }
                stats.samples += rays as u64;
            }
            let count = count as usize;
            let spp = if adaptive { Some(spp_count.read(ctx)?) } else { None };
            let uniform = 1.0 / options.spp.max(1) as f32;
            // Each level's sum over the samples, summed in level order, over the pixel's
            // own sample count.
            accum.read_with(ctx, |sums| {
                image.pixels.extend((0..count).map(|p| {
                    let mut s = sums[p];
                    for level in sums[p..].iter().step_by(tile).skip(1) {
                        for (sum, add) in s.iter_mut().zip(level).take(3) {
                            *sum += add;
                        }
                    }
                    let inv = spp.as_ref().map_or(uniform, |n| 1.0 / n[p] as f32);
                    [s[0] * inv, s[1] * inv, s[2] * inv]
                }))
            })?;
            if let Some(n) = &spp {
                counts.extend_from_slice(&n[..count]);
            }
        }
        let fixed = [
            &hits as &dyn Bind,
            &contrib,
            &accum,
            &shadow_rays,
            &shadow_contrib,
            &occluded,
            &transmittance,
            &child_count,
        ];
        let more = [
            &child_rays as &dyn Bind,
            &child_paths,
            &block_sums,
            &spp_count,
            &active,
            &active_offset,
            &pixel_block_sums,
            &active_count,
        ];
        stats.working_bytes = fixed.iter().chain(&more).map(|b| b.raw().size_bytes()).sum::<u64>()
            + levels.iter().map(|l| l.rays.size_bytes() + l.paths.size_bytes()).sum::<u64>();
        self.sample_counts = adaptive.then_some(counts);
        Ok((image, stats))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options(width: u32, height: u32) -> RenderOptions {
        RenderOptions { width, height, ..RenderOptions::from_scene(&crate::scene::default_scene()) }
    }

    #[test]
    fn max_depth_is_the_scene_files_limit() {
        let scene = |depth: u32| {
            let src =
                format!("[camera]\neye = [0, 1, 5]\nlook_at = [0, 0, 0]\nfov = 45\n[render]\nmax_depth = {depth}\n");
            crate::scene::parse_scene(&src, std::path::Path::new("s.toml"))
        };
        assert_eq!(scene(MAX_RAY_DEPTH).unwrap().settings.max_depth, MAX_RAY_DEPTH);
        assert!(scene(MAX_RAY_DEPTH + 1).is_err(), "a scene file allows no more than MAX_RAY_DEPTH");
        assert!(RenderOptions { max_depth: MAX_RAY_DEPTH, ..options(4, 4) }.check().is_ok());
        let e = RenderOptions { max_depth: MAX_RAY_DEPTH + 1, ..options(4, 4) }.check().unwrap_err();
        assert_eq!(e.to_string(), "max_depth must be at most 64, got 65");
    }

    #[test]
    fn options_out_of_range_are_errors_before_any_work() {
        let e = |o: RenderOptions| o.check().unwrap_err().to_string();
        assert!(options(640, 480).check().is_ok());
        assert_eq!(e(RenderOptions { spp: 0, ..options(4, 4) }), "spp (samples per pixel) must be at least 1");
        assert_eq!(e(options(0, 4)), "a 0x4 image has no pixels: width and height must be at least 1");
        assert_eq!(
            e(options(65536, 65536)),
            "a 65536x65536 image is too large: 4294967296 pixels, more than the 4294967295 the kernels index"
        );
        assert_eq!(
            e(options(u32::MAX, 1)),
            "a 4294967295x1 image is too large: a side may be at most 2147483647 pixels (PNG and OpenEXR)"
        );
        for w in [f32::NAN, -0.5, 1.0, f32::INFINITY] {
            assert!(e(RenderOptions { min_weight: w, ..options(4, 4) }).starts_with("min_weight must be in [0, 1)"));
        }
        assert!(options(65535, 65535).check().is_ok(), "within the limits; memory is checked by render");
        assert_eq!(options(65535, 65535).image_bytes(), 65535 * 65535 * 12);
    }

    #[test]
    fn host_memory_is_checked_against_what_is_available() {
        let Some(available) = host_memory_available() else { return };
        assert!(available > 0);
        assert!(check_host_memory(1, "a byte").is_ok());
        let e = check_host_memory(u64::MAX / 2, "a 65535x65535 image").unwrap_err().to_string();
        assert!(e.starts_with("a 65535x65535 image needs 8589934592.00 GiB of host memory, but "), "{e}");
        assert!(e.ends_with("is available (MemAvailable in /proc/meminfo): render a smaller image"), "{e}");
    }
}
