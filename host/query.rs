//! Batch ray queries: the render's intersect kernel over a caller's rays, and the rays
//! the shade stage would spawn from the hits (the same WGSL, `lib/spawn_*.wgsl`).

use crate::bvh::BvhPreset;
use crate::error::Result;
use crate::gpu::{Bind, Buffer, Context, ContextOptions, Recording};
use crate::layout::{Hit, PassParams, Ray, QUERY_ANY, QUERY_CLOSEST};
use crate::render::{bind_list, CompileStats, GpuScene, SceneData, StageKernels};
use crate::scene::Scene;
use crate::shaders::Stage;
use std::ops::Range;
use std::time::Duration;

/// Rays per submission: keeps every buffer well under lavapipe's 128 MiB storage range.
const CHUNK: usize = 1 << 21;

/// Where a spawned ray goes (`Tracer::spawn`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SpawnTo {
    /// Along this direction (any length), to infinity: a mirror, glass or directional
    /// light's shadow ray.
    Direction([f32; 3]),
    /// Towards this point, t = 1 there, stopping short of it: a point light's shadow ray.
    Point([f32; 3]),
}

/// Writes rays `range` of a caller's into the upload buffer (`Tracer::trace_with`).
type FillRays<'a> = dyn FnMut(Range<usize>, &mut [Ray]) + 'a;
/// Reads the hits (closest) or the occlusion words (any) of rays `range`.
type TakeResults<'a> = dyn FnMut(Range<usize>, &[Hit], &[u32]) + 'a;

/// A scene on the device with its intersect kernels (closest hit and any hit) and its
/// spawn kernel.
pub struct Tracer {
    ctx: Context,
    scene: GpuScene,
    intersect: StageKernels,
    spawn: StageKernels,
    pub compile: CompileStats,
    pub bvh_build: Duration,
    /// The ray-query backend: the driver's acceleration-structure builds (None: compute).
    pub accel_build: Option<Duration>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Query {
    Closest,
    Any,
}

impl Tracer {
    pub fn new(ctx: &Context, scene: &Scene, preset: BvhPreset) -> Result<Tracer> {
        Self::from_data(ctx, &SceneData::new(scene, preset))
    }

    pub fn from_data(ctx: &Context, data: &SceneData) -> Result<Tracer> {
        let gpu = GpuScene::upload(ctx, data)?;
        let mut compile = CompileStats::default();
        // Queries answer plain visibility: no shading options reach the intersect stage.
        let mut features = gpu.features.clone();
        features.shading.transmit_shadows = false;
        let intersect = StageKernels::new(ctx, Stage::Intersect, &features, &["intersect"], &mut compile)?;
        let spawn = StageKernels::new(ctx, Stage::Spawn, &features, &["spawn"], &mut compile)?;
        let accel_build = gpu.acceleration_structure_build_time();
        Ok(Tracer {
            ctx: ctx.clone(),
            scene: gpu,
            intersect,
            spawn,
            compile,
            bvh_build: data.bvh_build_time(),
            accel_build,
        })
    }

    /// The ray the renderer would spawn from each hit towards `to[i]`, by the scene's
    /// ray-origin strategy (`RenderSettings::ray_origin`), computed on the device by the
    /// shade stage's own WGSL. A miss gives an empty ray (tmin 1 > tmax 0).
    pub fn spawn(&self, hits: &[Hit], to: &[SpawnTo]) -> Result<Vec<Ray>> {
        assert_eq!(hits.len(), to.len(), "one spawn target per hit");
        let ctx = &self.ctx;
        let mut out = Vec::with_capacity(hits.len());
        for (hits, to) in hits.chunks(CHUNK).zip(to.chunks(CHUNK)) {
            let goals: Vec<[f32; 4]> = to
                .iter()
                .map(|t| match *t {
                    SpawnTo::Direction([x, y, z]) => [x, y, z, 0.0],
                    SpawnTo::Point([x, y, z]) => [x, y, z, 1.0],
                })
                .collect();
            let hit_buf = Buffer::from_slice(ctx, hits, "spawn hits")?;
            let goal_buf = Buffer::from_slice(ctx, &goals, "spawn targets")?;
            let mut spawned = Buffer::<Ray>::new(ctx, hits.len(), "spawned rays")?;
            let extra: [(&str, &dyn Bind); 3] = [("hits", &hit_buf), ("spawn_to", &goal_buf), ("spawned", &spawned)];
            let buffers = bind_list(&self.spawn.composition.bindings, &self.scene, &extra);
            let mut rec = Recording::new(ctx)?;
            let n = hits.len() as u32;
            rec.dispatch(&self.spawn.kernels[0], &buffers, &PassParams { count: n, ..Default::default() }, n)?;
            rec.submit()?;
            out.extend(spawned.read(ctx)?);
        }
        Ok(out)
    }

    /// The scene arrays split over several bindings, and how (none on most scenes).
    pub fn splits(&self) -> &[(&'static str, crate::shaders::Split)] {
        &self.scene.features.splits
    }

    pub fn context(&self) -> &Context {
        &self.ctx
    }

    /// Device bytes held by the scene's buffers.
    pub fn scene_bytes(&self) -> u64 {
        self.scene.size_bytes()
    }

    /// The closest hit of each ray (`Hit::object == NO_HIT` on a miss).
    pub fn trace(&self, rays: &[Ray]) -> Result<Vec<Hit>> {
        Ok(self.trace_timed(rays)?.0)
    }

    /// Closest hits and the device time of the intersect dispatches alone.
    pub fn trace_timed(&self, rays: &[Ray]) -> Result<(Vec<Hit>, Duration)> {
        self.chunked(rays, Query::Closest, |hits, _| hits.to_vec())
    }

    /// Whether anything blocks each ray within (tmin, tmax).
    pub fn occluded(&self, rays: &[Ray]) -> Result<Vec<bool>> {
        Ok(self.occluded_timed(rays)?.0)
    }

    pub fn occluded_timed(&self, rays: &[Ray]) -> Result<(Vec<bool>, Duration)> {
        self.chunked(rays, Query::Any, |_, occluded| occluded.iter().map(|&w| w != 0).collect())
    }

    /// Closest hits of `n` rays that are never gathered in host vectors: `fill(range,
    /// rays)` writes rays `range` of the caller's into the upload buffer in place, and
    /// `take(range, hits)` reads their hits where they were read back (one upload, one
    /// readback: what the Python package does with numpy arrays). In submissions of at
    /// most `CHUNK` rays, each calling `fill` then `take` once; returns the device time.
    pub fn trace_with(
        &self,
        n: usize,
        mut fill: impl FnMut(Range<usize>, &mut [Ray]),
        mut take: impl FnMut(Range<usize>, &[Hit]),
    ) -> Result<Duration> {
        self.ranges(n, Query::Closest, &mut fill, &mut |range, hits, _| take(range, hits))
    }

    /// Any-hit queries as [`Tracer::trace_with`]: `take(range, occluded)` gets one word a
    /// ray, nonzero when something blocks it within (tmin, tmax).
    pub fn occluded_with(
        &self,
        n: usize,
        mut fill: impl FnMut(Range<usize>, &mut [Ray]),
        mut take: impl FnMut(Range<usize>, &[u32]),
    ) -> Result<Duration> {
        self.ranges(n, Query::Any, &mut fill, &mut |range, _, occluded| take(range, occluded))
    }

    /// `query` over `n` rays in submissions of at most `CHUNK`.
    fn ranges(&self, n: usize, query: Query, fill: &mut FillRays<'_>, take: &mut TakeResults<'_>) -> Result<Duration> {
        let mut time = Duration::ZERO;
        for start in (0..n).step_by(CHUNK) {
            let range = start..(start + CHUNK).min(n);
            let (_, t) =
                self.run(range.len(), query, |rays| fill(range.clone(), rays), |h, o| take(range.clone(), h, o))?;
            time += t;
        }
        Ok(time)
    }

    /// `query` over `rays` in submissions of at most `CHUNK`, each one's results taken by
    /// `pick` (from its hits and occlusion words), with the dispatches' summed device time.
    fn chunked<T>(
        &self,
        rays: &[Ray],
        query: Query,
        pick: impl Fn(&[Hit], &[u32]) -> Vec<T>,
    ) -> Result<(Vec<T>, Duration)> {
        let mut out = Vec::with_capacity(rays.len());
        let mut time = Duration::ZERO;
        for chunk in rays.chunks(CHUNK) {
            let (picked, t) = self.run(chunk.len(), query, |dst| dst.copy_from_slice(chunk), &pick)?;
            out.extend(picked);
            time += t;
        }
        Ok((out, time))
    }

    /// One submission of `n` rays, written by `fill` into the upload buffer; `take` gets
    /// the hits (closest) or the occlusion words (any) where they were read back.
    fn run<R>(
        &self,
        n: usize,
        query: Query,
        fill: impl FnOnce(&mut [Ray]),
        take: impl FnOnce(&[Hit], &[u32]) -> R,
    ) -> Result<(R, Duration)> {
        let ctx = &self.ctx;
        let mut ray_buf = Buffer::<Ray>::new(ctx, n, "query rays")?;
        ray_buf.write_with(ctx, n, fill)?;
        let mut hits = Buffer::<Hit>::new(ctx, if query == Query::Closest { n } else { 0 }, "query hits")?;
        let mut occluded = Buffer::<u32>::new(ctx, if query == Query::Any { n } else { 0 }, "query occluded")?;
        let extra: [(&str, &dyn Bind); 3] = [("rays", &ray_buf), ("hits", &hits), ("occluded", &occluded)];
        let buffers = bind_list(&self.intersect.composition.bindings, &self.scene, &extra);
        let which = if query == Query::Closest { QUERY_CLOSEST } else { QUERY_ANY };
        let mut rec = Recording::new(ctx)?;
        let params = PassParams { count: n as u32, query: which, ..Default::default() };
        rec.dispatch(&self.intersect.kernels[0], &buffers, &params, n as u32)?;
        let time = rec.submit()?;
        let picked = match query {
            Query::Closest => hits.read_with(ctx, |h| take(h, &[]))?,
            Query::Any => occluded.read_with(ctx, |o| take(&[], o))?,
        };
        Ok((picked, time))
    }
}

/// The closest hit of each ray in `scene`, on the default device: a convenience for
/// one-off queries (build a [`Tracer`] to query a scene repeatedly).
pub fn trace(scene: &Scene, rays: &[Ray]) -> Result<Vec<Hit>> {
    let ctx = Context::new(&ContextOptions::default())?;
    Tracer::new(&ctx, scene, BvhPreset::default())?.trace(rays)
}
