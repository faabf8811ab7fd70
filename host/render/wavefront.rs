//! The wavefront loop. Per tile of pixels and per sample pass, camera rays fill the
//! level-0 queue; then, chunk by chunk: intersect closest -> shade (background, ambient,
//! a shadow ray per light, children in fixed slots) -> intersect any (shadow rays) ->
//! accumulate (per-pixel runs, in order) -> compact (children, in parent order, into the
//! next level's queue). A level's queue is processed depth first: each chunk's children
//! are traced to the end before the next chunk, so no queue ever overflows and a ray tree
//! of any depth needs (depth + 1) queues of one tile. Stages meet only in named buffers.

use super::{bind_list, camera_params, CompileStats, GpuScene, SceneData, StageKernels};
use crate::bvh::BvhPreset;
use crate::error::Result;
use crate::gpu::{Bind, Buffer, Context, Recording};
use crate::layout::{CameraParams, Hit, PassParams, PathState, Ray};
use crate::output::Image;
use crate::scene::Scene;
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
            progress: None,
        }
    }
}

/// Where the time went and what was traced.
#[derive(Clone, Copy, Debug, Default)]
pub struct RenderStats {
    pub bvh_build: Duration,
    pub compile: CompileStats,
    pub upload: Duration,
    pub trace: Duration,     // submission to completion of every render pass
    pub rays: u64,           // camera and secondary rays traced, plus shadow-ray slots
    pub secondary_rays: u64, // mirror and glass rays among them
    pub deepest: u32,        // deepest level of the ray tree that had rays
    pub scene_bytes: u64,    // device memory of the scene's buffers
    pub working_bytes: u64,  // device memory of the per-tile queues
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
    stats: RenderStats,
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
    let per_pixel = levels as u64 * level + 16 + per_chunk_ray / 2;
    (range / widest).min(QUEUE_BUDGET / per_pixel).min(1 << 20).min(pixels as u64).max(1) as u32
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
        let entries: &[&str] =
            if f.shading.transmit_shadows { &["closest", "occlusion", "transmit"] } else { &["closest", "occlusion"] };
        let intersect = StageKernels::new(ctx, Stage::Intersect, &f, entries, &mut compile)?;
        let shade = StageKernels::new(ctx, Stage::Shade, &f, &["shade"], &mut compile)?;
        let accumulate = StageKernels::new(ctx, Stage::Accumulate, &f, &["accumulate"], &mut compile)?;
        let compact =
            StageKernels::new(ctx, Stage::Compact, &f, &["scan_blocks", "scan_sums", "scatter"], &mut compile)?;
        let stats = RenderStats {
            bvh_build: data.bvh_build_time(),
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
            stats,
        })
    }

    /// The scene arrays split over several bindings, and how (none on most scenes).
    pub fn splits(&self) -> &[(&'static str, crate::shaders::Split)] {
        &self.scene.features.splits
    }

    /// The composed modules of each stage (what the scene pulled in).
    pub fn modules(&self) -> Vec<(Stage, Vec<String>)> {
        [&self.generate, &self.intersect, &self.shade, &self.accumulate, &self.compact]
            .iter()
            .map(|k| (k.composition.stage, k.composition.modules.clone()))
            .collect()
    }

    pub fn render(&mut self, options: &RenderOptions) -> Result<(Image, RenderStats)> {
        let ctx = &self.ctx;
        let (w, h) = (options.width, options.height);
        let pixels = w * h;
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

        let camera: Buffer<CameraParams> =
            Buffer::from_slice(ctx, &[camera_params(&self.camera_scene, w, h)], "camera")?;
        let hits = Buffer::<Hit>::new(ctx, chunk, "hits")?;
        let contrib = Buffer::<[f32; 4]>::new(ctx, chunk, "contrib")?;
        let mut accum = Buffer::<[f32; 4]>::new(ctx, tile, "accum")?;
        let shadow_rays = Buffer::<Ray>::new(ctx, slots, "shadow_rays")?;
        let shadow_contrib = Buffer::<[f32; 4]>::new(ctx, slots, "shadow_contrib")?;
        let transmit = sh.transmit_shadows;
        let occluded = Buffer::<u32>::new(ctx, if transmit { 0 } else { slots }, "occluded")?;
        let transmittance = Buffer::<[f32; 4]>::new(ctx, if transmit { slots } else { 0 }, "transmittance")?;
        let child_count = Buffer::<u32>::new(ctx, chunk, "child_count")?;
        let child_offset = Buffer::<u32>::new(ctx, if spawns { chunk } else { 0 }, "child_offset")?;
        let child_rays = Buffer::<Ray>::new(ctx, children, "child_rays")?;
        let child_paths = Buffer::<PathState>::new(ctx, children, "child_paths")?;
        let block_sums =
            Buffer::<u32>::new(ctx, chunk.div_ceil(self.scene.features.threads_per_group() as usize), "block_sums")?;
        let mut queue_count = Buffer::<u32>::new(ctx, 1, "queue_count")?;
        let new_level = |d: usize| -> Result<Level> {
            Ok(Level {
                rays: Buffer::new(ctx, capacity, &format!("queue {d} rays"))?,
                paths: Buffer::new(ctx, capacity, &format!("queue {d} paths"))?,
            })
        };
        let mut levels = vec![new_level(0)?];

        let mut stats = self.stats;

        let mut image = Image { width: w, height: h, pixels: Vec::with_capacity(pixels as usize) };
        let total_passes = (pixels as usize).div_ceil(tile) as u64 * options.spp as u64;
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
            stats.trace += rec.submit()?;
            for sample in 0..options.spp {
                let mut rec = Recording::new(ctx)?;
                let named: [(&str, &dyn Bind); 3] =
                    [("camera", &camera), ("rays", &levels[0].rays), ("paths", &levels[0].paths)];
                let k = &self.generate;
                rec.dispatch(
                    &k.kernels[0],
                    &bind_list(&k.composition.bindings, &self.scene, &named),
                    &PassParams { count, sample, ..base },
                    count,
                )?;
                stats.trace += rec.submit()?;
                // Depth-first over the ray tree: (level, next chunk offset, rays in the level).
                let mut todo: Vec<(usize, u32, u32)> = vec![(0, 0, count)];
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
                    let p = PassParams { count: m, sample, offset, depth: d as u32, ..base };
                    let (cur, next) = (&levels[d], levels.get(d + 1).unwrap_or(&levels[d]));
                    let named: [(&str, &dyn Bind); 18] = [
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
                        ("child_offset", &child_offset),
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
                        let ps = PassParams { count: m * lights, offset: 0, ..p };
                        rec.dispatch(
                            &self.intersect.kernels[if transmit { 2 } else { 1 }],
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
                        let c = &self.compact;
                        let pc = PassParams { offset: 0, ..p };
                        rec.dispatch(&c.kernels[0], &bind_list(&c.composition.bindings, &self.scene, &named), &pc, m)?;
                        rec.dispatch(
                            &c.kernels[1],
                            &bind_list(&c.composition.bindings, &self.scene, &named),
                            &pc,
                            self.scene.features.threads_per_group(),
                        )?;
                        rec.dispatch(&c.kernels[2], &bind_list(&c.composition.bindings, &self.scene, &named), &pc, m)?;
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
            }
            let sums = accum.read(ctx)?;
            let inv = 1.0 / options.spp.max(1) as f32;
            image.pixels.extend(sums[..count as usize].iter().map(|s| [s[0] * inv, s[1] * inv, s[2] * inv]));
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
        let more = [&child_offset as &dyn Bind, &child_rays, &child_paths, &block_sums];
        stats.working_bytes = fixed.iter().chain(&more).map(|b| b.raw().size_bytes()).sum::<u64>()
            + levels.iter().map(|l| l.rays.size_bytes() + l.paths.size_bytes()).sum::<u64>();
        Ok((image, stats))
    }
}
