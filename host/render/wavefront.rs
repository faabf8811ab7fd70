//! The wavefront loop. Per tile of pixels and per sample pass:
//! generate (camera rays) -> intersect closest -> shade (direct light, shadow rays per
//! light slot) -> intersect any (shadow rays) -> accumulate (fixed-order sum per pixel).
//! Stages meet only in the named buffers below.

use super::{bind_list, camera_params, CompileStats, GpuScene, SceneData, StageKernels};
use crate::bvh::BvhPreset;
use crate::error::Result;
use crate::gpu::{Bind, Buffer, Context, Recording};
use crate::layout::{CameraParams, Hit, PassParams, Ray};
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
    pub trace: Duration,    // submission to completion of every render pass
    pub rays: u64,          // camera rays plus shadow-ray slots dispatched
    pub scene_bytes: u64,   // device memory of the scene's buffers
    pub working_bytes: u64, // device memory of the per-tile queues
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
    stats: RenderStats,
}

/// The most pixels one tile holds: queues of one tile stay inside the device's
/// maximum storage-buffer range (128 MiB on lavapipe).
fn tile_pixels(ctx: &Context, pixels: u32, lights: u32) -> u32 {
    let range = ctx.info().max_storage_buffer_range as u64;
    let widest = (size_of::<Hit>() as u64).max(size_of::<Ray>() as u64 * lights.max(1) as u64);
    (range / widest).min(1 << 20).min(pixels as u64).max(1) as u32
}

impl Renderer {
    pub fn new(ctx: &Context, scene: &Scene, preset: BvhPreset) -> Result<Renderer> {
        let data = SceneData::new(scene, preset);
        let upload_start = Instant::now();
        let gpu = GpuScene::upload(ctx, &data)?;
        let upload = upload_start.elapsed();
        let f = gpu.features.clone();
        let mut compile = CompileStats::default();
        let generate = StageKernels::new(ctx, Stage::Generate, &f, &["generate"], &mut compile)?;
        let intersect = StageKernels::new(ctx, Stage::Intersect, &f, &["closest", "occlusion"], &mut compile)?;
        let shade = StageKernels::new(ctx, Stage::Shade, &f, &["shade"], &mut compile)?;
        let accumulate = StageKernels::new(ctx, Stage::Accumulate, &f, &["accumulate"], &mut compile)?;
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
            stats,
        })
    }

    /// The composed modules of each stage (what the scene pulled in).
    pub fn modules(&self) -> Vec<(Stage, Vec<String>)> {
        [&self.generate, &self.intersect, &self.shade, &self.accumulate]
            .iter()
            .map(|k| (k.composition.stage, k.composition.modules.clone()))
            .collect()
    }

    pub fn render(&mut self, options: &RenderOptions) -> Result<(Image, RenderStats)> {
        let ctx = &self.ctx;
        let (w, h) = (options.width, options.height);
        let pixels = w * h;
        let lights = self.scene.features.lights;
        let tile = tile_pixels(ctx, pixels, lights);
        let slots = (tile * lights) as usize;
        let tile = tile as usize;

        let camera: Buffer<CameraParams> =
            Buffer::from_slice(ctx, &[camera_params(&self.camera_scene, w, h)], "camera")?;
        let rays = Buffer::<Ray>::new(ctx, tile, "rays")?;
        let hits = Buffer::<Hit>::new(ctx, tile, "hits")?;
        let direct = Buffer::<[f32; 4]>::new(ctx, tile, "direct")?;
        let mut accum = Buffer::<[f32; 4]>::new(ctx, tile, "accum")?;
        let shadow_rays = Buffer::<Ray>::new(ctx, slots, "shadow_rays")?;
        let shadow_contrib = Buffer::<[f32; 4]>::new(ctx, slots, "shadow_contrib")?;
        let occluded = Buffer::<u32>::new(ctx, slots, "occluded")?;
        let mut stats = self.stats;
        stats.working_bytes = [
            rays.size_bytes(),
            hits.size_bytes(),
            direct.size_bytes(),
            accum.size_bytes(),
            shadow_rays.size_bytes(),
            shadow_contrib.size_bytes(),
            occluded.size_bytes(),
        ]
        .iter()
        .sum();

        let mut image = Image { width: w, height: h, pixels: Vec::with_capacity(pixels as usize) };
        let tiles = (pixels as usize).div_ceil(tile) as u64;
        let total_passes = tiles * options.spp as u64;
        let mut done = 0u64;
        for first in (0..pixels as usize).step_by(tile) {
            let count = tile.min(pixels as usize - first) as u32;
            let mut rec = Recording::new(ctx)?;
            rec.fill(&accum, 0);
            stats.trace += rec.submit()?;
            for sample in 0..options.spp {
                let p = PassParams { count, sample, seed: options.seed, first: first as u32 };
                let ps = PassParams { count: count * lights, ..p };
                let mut rec = Recording::new(ctx)?;
                let s = &self.scene;
                let named: [(&str, &dyn Bind); 8] = [
                    ("camera", &camera),
                    ("rays", &rays),
                    ("hits", &hits),
                    ("direct", &direct),
                    ("accum", &accum),
                    ("shadow_contrib", &shadow_contrib),
                    ("occluded", &occluded),
                    ("shadow_rays", &shadow_rays),
                ];
                let k = &self.generate;
                rec.dispatch(&k.kernels[0], &bind_list(&k.composition.bindings, s, &named), &p, count)?;
                let k = &self.intersect;
                rec.dispatch(&k.kernels[0], &bind_list(&k.composition.bindings, s, &named), &p, count)?;
                let k = &self.shade;
                rec.dispatch(&k.kernels[0], &bind_list(&k.composition.bindings, s, &named), &p, count)?;
                if lights > 0 {
                    // The occlusion entry reads its rays from the shadow queue.
                    let mut shadow = named;
                    shadow[1] = ("rays", &shadow_rays);
                    let k = &self.intersect;
                    rec.dispatch(&k.kernels[1], &bind_list(&k.composition.bindings, s, &shadow), &ps, count * lights)?;
                }
                let k = &self.accumulate;
                rec.dispatch(&k.kernels[0], &bind_list(&k.composition.bindings, s, &named), &p, count)?;
                stats.trace += rec.submit()?;
                stats.rays += count as u64 * (1 + lights as u64);
                done += 1;
                if let Some(progress) = options.progress {
                    progress(done, total_passes);
                }
            }
            let sums = accum.read(ctx)?;
            let inv = 1.0 / options.spp.max(1) as f32;
            image.pixels.extend(sums[..count as usize].iter().map(|s| [s[0] * inv, s[1] * inv, s[2] * inv]));
        }
        Ok((image, stats))
    }
}
