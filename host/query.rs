//! Batch ray queries: the render's intersect kernel over a caller's rays, and the rays
//! the shade stage would spawn from the hits (the same WGSL, `lib/spawn_*.wgsl`).

use crate::bvh::BvhPreset;
use crate::error::Result;
use crate::gpu::{Bind, Buffer, Context, ContextOptions, Recording};
use crate::layout::{Hit, PassParams, Ray, QUERY_ANY, QUERY_CLOSEST, QUERY_ORDERED};
use crate::render::{bind_list, CompileStats, GpuScene, SceneData, StageKernels};
use crate::scene::Scene;
use crate::shaders::Stage;
use std::ops::Range;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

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
    /// Whether batches are traced in the order of `crate::reorder` (on by default on CPU
    /// devices such as lavapipe, off elsewhere). The hits are the same either way, in the
    /// caller's order; only the speed changes.
    pub reorder: bool,
    /// The box the rays are sorted by: every primitive but the planes (None: no sort).
    bounds: Option<([f32; 3], [f32; 3])>,
    /// Host time of the last query's reordering (keys, sort, the order's upload), ns.
    reorder_ns: AtomicU64,
    /// Whether the last query's rays (some submission of them) were traced sorted.
    reordered: AtomicBool,
    /// Tests: the order every submission gets, whatever `reorder` says.
    #[cfg(test)]
    forced_order: Option<Vec<u32>>,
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
        let bounds = data.finite_bounds();
        features.query_order = bounds.is_some();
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
            // Measured to pay on lavapipe (docs/benchmarks.md, "Ray reordering"); other
            // devices keep the given order until measured.
            reorder: ctx.info().is_cpu(),
            bounds,
            reorder_ns: AtomicU64::new(0),
            reordered: AtomicBool::new(false),
            #[cfg(test)]
            forced_order: None,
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

    /// The scene arrays bound as uniform buffers, with their lengths (small read-only
    /// arrays, on CPU devices: `gpu::ContextOptions::uniform_tables`).
    pub fn uniforms(&self) -> &[(&'static str, u32)] {
        &self.scene.features.uniforms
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

    /// Host time the last query spent on reordering its rays: the sort keys, the sort and
    /// the order's upload, or the look at a sample of keys that left a coherent batch in
    /// its order (zero when `reorder` is off or the scene has only planes). Not part of
    /// the device time the `_timed` queries return.
    pub fn reorder_time(&self) -> Duration {
        Duration::from_nanos(self.reorder_ns.load(Ordering::Relaxed))
    }

    /// Whether the last query traced its rays (some submission of them) in a sorted
    /// order: `reorder` on, something but planes in the scene, and rays not as coherent
    /// already (`crate::reorder::order`).
    pub fn reordered(&self) -> bool {
        self.reordered.load(Ordering::Relaxed)
    }

    /// A new query's figures: no reordering yet.
    fn start_query(&self) {
        self.reorder_ns.store(0, Ordering::Relaxed);
        self.reordered.store(false, Ordering::Relaxed);
    }

    /// `query` over `n` rays in submissions of at most `CHUNK`.
    fn ranges(&self, n: usize, query: Query, fill: &mut FillRays<'_>, take: &mut TakeResults<'_>) -> Result<Duration> {
        self.start_query();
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
        self.start_query();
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
    /// the hits (closest) or the occlusion words (any) where they were read back, in the
    /// order `fill` wrote the rays (traced in the order of `crate::reorder` when on: the
    /// kernel takes ray `order[k]` at thread k and writes its result at the same index).
    fn run<R>(
        &self,
        n: usize,
        query: Query,
        fill: impl FnOnce(&mut [Ray]),
        take: impl FnOnce(&[Hit], &[u32]) -> R,
    ) -> Result<(R, Duration)> {
        let ctx = &self.ctx;
        let mut ray_buf = Buffer::<Ray>::new(ctx, n, "query rays")?;
        let mut order = None;
        let mut reorder_time = Duration::ZERO;
        // The sort keys are read from the rays where `fill` wrote them.
        ray_buf.write_with(ctx, n, |rays| {
            fill(rays);
            if let Some((lo, hi)) = self.bounds.filter(|_| self.reorder) {
                let start = Instant::now();
                order = crate::reorder::order(rays, lo, hi);
                reorder_time = start.elapsed();
            }
        })?;
        #[cfg(test)]
        if let Some(forced) = &self.forced_order {
            order = Some(forced.clone());
        }
        let start = Instant::now();
        // Without an order of the host's the kernel reads no `ray_order`: bind one word.
        let order_buf = Buffer::from_slice(ctx, order.as_deref().unwrap_or(&[0]), "query ray order")?;
        // The sort's cost: its keys (or the look at the given order that kept it) and
        // the order's upload.
        if order.is_some() {
            reorder_time += start.elapsed();
        }
        self.reorder_ns.fetch_add(reorder_time.as_nanos() as u64, Ordering::Relaxed);
        let mut hits = Buffer::<Hit>::new(ctx, if query == Query::Closest { n } else { 0 }, "query hits")?;
        let mut occluded = Buffer::<u32>::new(ctx, if query == Query::Any { n } else { 0 }, "query occluded")?;
        let extra: [(&str, &dyn Bind); 4] =
            [("rays", &ray_buf), ("hits", &hits), ("occluded", &occluded), ("ray_order", &order_buf)];
        let buffers = bind_list(&self.intersect.composition.bindings, &self.scene, &extra);
        let which = if query == Query::Closest { QUERY_CLOSEST } else { QUERY_ANY };
        let ordered = if order.is_some() { QUERY_ORDERED } else { 0 };
        self.reordered.fetch_or(order.is_some(), Ordering::Relaxed);
        let mut rec = Recording::new(ctx)?;
        let params = PassParams { count: n as u32, query: which | ordered, ..Default::default() };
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The kernel takes the ray and the result slot of thread k from the order: with every
    /// thread told to take ray 5, only slot 5 gets its hit.
    #[test]
    fn the_intersect_kernel_follows_the_order() {
        let ctx = Context::new(&ContextOptions::default()).unwrap();
        let mut scene = Scene::empty();
        scene.spheres.push(crate::scene::Sphere { center: glam::Vec3::ZERO, radius: 1.0, material: 0 });
        let rays: Vec<Ray> = (0..64)
            .map(|i| Ray { origin: [0.0, 0.0, 2.0 + i as f32], tmin: 0.0, dir: [0.0, 0.0, -1.0], tmax: f32::INFINITY })
            .collect();
        let mut tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
        let expected = tracer.trace(&rays).unwrap();
        assert!(expected.iter().enumerate().all(|(i, h)| h.is_hit() && h.t == 1.0 + i as f32));
        tracer.forced_order = Some(vec![5; rays.len()]);
        let hits = tracer.trace(&rays).unwrap();
        assert_eq!(hits[5].t, expected[5].t);
        for (j, (h, e)) in hits.iter().zip(&expected).enumerate() {
            assert!(j == 5 || h.t != e.t, "slot {j} was written although no thread was given it");
        }
    }
}
