//! What every benchmark shares: the generated workloads (UV spheres and the scenes around
//! them, coherent and incoherent ray sets), how a tracer's throughput is timed, the device
//! options, and the statistics and tables the reports print. The benchmark modules import
//! this file; it imports none of them.

use crate::bvh::BvhPreset;
use crate::gpu::{Context, ContextOptions, DeviceChoice};
use crate::layout::{Hit, Ray};
use crate::scene::{Camera, Material, Mesh, RenderSettings, Scene};
use crate::Tracer;
use anyhow::{Context as _, Result};
use glam::Vec3;
use std::time::Instant;

/// Options every GPU benchmark takes.
#[derive(clap::Args, Debug)]
pub(crate) struct DeviceArgs {
    /// Device index or part of its name (see `raywave devices`).
    #[arg(long)]
    pub(crate) device: Option<DeviceChoice>,
    /// BVH builder preset.
    #[arg(long, value_enum, default_value_t = BvhPreset::MediumBuild)]
    pub(crate) bvh: BvhPreset,
    /// Split scene arrays larger than this many MiB into parts, below the device's
    /// maxStorageBufferRange (what splitting costs, measured on scenes that fit).
    #[arg(long, value_name = "MIB")]
    pub(crate) split_mib: Option<u32>,
    /// Bind every scene array as a storage buffer, also the small read-only ones that a
    /// CPU device gets as uniform buffers (what those save, side by side).
    #[arg(long)]
    pub(crate) no_uniform_tables: bool,
}

impl DeviceArgs {
    /// The device, with lavapipe's default SIMD lanes (`gpu::lanes`): for the mesh
    /// benchmarks.
    pub(crate) fn context(&self) -> Result<Context> {
        self.context_with(None)
    }

    /// The device, with lavapipe's lanes as `render` would choose them for `scene`
    /// (`render::cpu_lanes`), so that a benchmark of one scene times what a render of it runs.
    pub(crate) fn context_for(&self, scene: &crate::scene::Scene) -> Result<Context> {
        self.context_with(Some(crate::render::cpu_lanes(scene)))
    }

    fn context_with(&self, cpu_lanes: Option<u32>) -> Result<Context> {
        Context::new(&ContextOptions {
            device: self.device.clone().unwrap_or_default(),
            validation: None,
            max_scene_binding_bytes: self.split_mib.map(|m| m.saturating_mul(1 << 20)),
            uniform_tables: self.no_uniform_tables.then_some(false),
            cpu_lanes,
        })
        .context("starting Vulkan")
    }
}

/// The ray sets a throughput benchmark traces (`bench rays`, `bench instances`).
#[derive(clap::Args, Debug)]
pub(crate) struct RaySetArgs {
    /// Rays per set, rounded to a square image: the pinhole camera has sqrt(rays)^2 pixels.
    #[arg(long, default_value_t = 1_000_000)]
    pub(crate) rays: usize,
    /// Ray sets to trace, comma-separated.
    #[arg(long, value_name = "SET,...", value_enum, value_delimiter = ',', default_values_t = [RaySet::Coherent, RaySet::Incoherent])]
    pub(crate) sets: Vec<RaySet>,
    /// Timed repetitions of each set (after one untimed warm-up dispatch).
    #[arg(long, default_value_t = 5)]
    pub(crate) reps: usize,
    /// Seed of the incoherent rays (and of `bench instances`' rotations).
    #[arg(long, default_value_t = 1)]
    pub(crate) seed: u64,
}

impl RaySetArgs {
    /// Each set's rays, after checking the counts.
    pub(crate) fn make(&self) -> Result<Vec<(RaySet, Vec<Ray>)>> {
        anyhow::ensure!(self.reps >= 1, "--reps must be at least 1");
        let side = (self.rays as f64).sqrt().round() as usize;
        anyhow::ensure!(side >= 1, "--rays must be at least 1");
        Ok(self.sets.iter().map(|&s| (s, make_rays(s, side, self.seed))).collect())
    }
}

/// Which rays a set holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub(crate) enum RaySet {
    /// A pinhole camera's pixel-centre rays, in row order, most of them hitting the sphere.
    Coherent,
    /// Random origins on a sphere around the mesh aimed at random points of its bounds.
    Incoherent,
}

impl RaySet {
    pub(crate) fn name(self) -> &'static str {
        match self {
            RaySet::Coherent => "coherent",
            RaySet::Incoherent => "incoherent",
        }
    }
}

// ---------------------------------------------------------------------------------------
// Workload: meshes and rays

/// Radius of the benchmark spheres (centred at the origin).
pub(crate) const SPHERE_RADIUS: f32 = 1.0;
/// Distance of the camera and of the incoherent rays' origins from the centre.
pub(crate) const VIEW_DISTANCE: f32 = 3.0;
/// tan(vfov / 2) of the coherent camera: the sphere's silhouette (tan 19.5 deg = 0.354)
/// covers about 90% of the square image.
pub(crate) const CAMERA_HALF_TAN: f32 = 0.3;

/// A UV sphere of radius `SPHERE_RADIUS` at the origin with about `triangles` triangles:
/// `stacks` bands of latitude and `slices` of longitude, one vertex at each pole; closed,
/// counter-clockwise seen from outside. Has `2 slices (stacks - 1)` triangles.
pub(crate) fn uv_sphere(triangles: usize) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let stacks = ((triangles as f64 / 4.0).sqrt().round() as usize).max(2);
    let slices = ((triangles as f64 / (2.0 * (stacks - 1) as f64)).round() as usize).max(3);
    let mut positions = vec![Vec3::Y * SPHERE_RADIUS];
    for k in 1..stacks {
        let theta = std::f64::consts::PI * k as f64 / stacks as f64;
        for j in 0..slices {
            let phi = std::f64::consts::TAU * j as f64 / slices as f64;
            let p = [theta.sin() * phi.cos(), theta.cos(), theta.sin() * phi.sin()];
            positions.push(Vec3::from(p.map(|c| c as f32)) * SPHERE_RADIUS);
        }
    }
    positions.push(-Vec3::Y * SPHERE_RADIUS);
    let south = (positions.len() - 1) as u32;
    // Vertex j of ring k (1..stacks), wrapping around the seam.
    let ring = |k: usize, j: usize| (1 + (k - 1) * slices + j % slices) as u32;
    let mut indices = Vec::with_capacity(2 * slices * (stacks - 1));
    for j in 0..slices {
        indices.push([0, ring(1, j + 1), ring(1, j)]);
    }
    for k in 1..stacks - 1 {
        for j in 0..slices {
            indices.push([ring(k, j), ring(k + 1, j + 1), ring(k + 1, j)]);
            indices.push([ring(k, j), ring(k, j + 1), ring(k + 1, j + 1)]);
        }
    }
    for j in 0..slices {
        indices.push([ring(stacks - 1, j), ring(stacks - 1, j + 1), south]);
    }
    (positions, indices)
}

/// A scene holding one mesh and nothing else (no lights): what the tracer needs.
pub(crate) fn mesh_scene(positions: Vec<Vec3>, indices: Vec<[u32; 3]>) -> Scene {
    Scene {
        camera: Camera {
            eye: Vec3::Z * VIEW_DISTANCE,
            look_at: Vec3::ZERO,
            up: Vec3::Y,
            vfov_degrees: (2.0 * CAMERA_HALF_TAN.atan()).to_degrees(),
            width: 1000,
            height: 1000,
            jitter: false,
        },
        lights: vec![],
        materials: vec![Material::diffuse("grey", Vec3::splat(0.5))],
        spheres: vec![],
        planes: vec![],
        meshes: vec![Mesh::new("uv sphere", positions, indices, 0)],
        shapes: Vec::new(),
        csgs: Vec::new(),
        blobs: Vec::new(),
        implicits: Vec::new(),
        instance_meshes: Vec::new(),
        instances: Vec::new(),
        textures: Vec::new(),
        settings: RenderSettings::default(),
        camera_keys: Vec::new(),
    }
}

/// splitmix64 (Steele, Lea, Flood 2014): a small seeded generator for the random rays.
pub(crate) struct SplitMix64(pub(crate) u64);

impl SplitMix64 {
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub(crate) fn next_f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Uniform on the unit sphere (Archimedes: z uniform in [-1, 1]).
    pub(crate) fn on_sphere(&mut self) -> Vec3 {
        let z = 1.0 - 2.0 * self.next_f32();
        let phi = std::f32::consts::TAU * self.next_f32();
        let r = (1.0 - z * z).max(0.0).sqrt();
        Vec3::new(r * phi.cos(), r * phi.sin(), z)
    }
}

/// `side * side` rays, unit directions, t in [0, inf).
pub(crate) fn make_rays(set: RaySet, side: usize, seed: u64) -> Vec<Ray> {
    let ray = |origin: Vec3, dir: Vec3| Ray {
        origin: origin.to_array(),
        tmin: 0.0,
        dir: dir.normalize().to_array(),
        tmax: f32::INFINITY,
    };
    match set {
        RaySet::Coherent => {
            // Camera on +z looking at the centre; pixel centres, row by row from the top.
            let eye = Vec3::Z * VIEW_DISTANCE;
            let (forward, right, up) = (-Vec3::Z, Vec3::X * CAMERA_HALF_TAN, Vec3::Y * CAMERA_HALF_TAN);
            let mut rays = Vec::with_capacity(side * side);
            for y in 0..side {
                for x in 0..side {
                    let sx = 2.0 * (x as f32 + 0.5) / side as f32 - 1.0;
                    let sy = 2.0 * (y as f32 + 0.5) / side as f32 - 1.0;
                    rays.push(ray(eye, forward + sx * right - sy * up));
                }
            }
            rays
        }
        RaySet::Incoherent => {
            // Origins on the sphere of radius VIEW_DISTANCE, targets uniform in the mesh's bounds.
            let mut rng = SplitMix64(seed);
            (0..side * side)
                .map(|_| {
                    let origin = rng.on_sphere() * VIEW_DISTANCE;
                    let target = Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32()) * 2.0 - 1.0;
                    ray(origin, target * SPHERE_RADIUS - origin)
                })
                .collect()
        }
    }
}

/// "100k", "1M", "1234": a short label of a requested triangle count.
pub(crate) fn count_label(n: usize) -> String {
    if n >= 1_000_000 && n.is_multiple_of(1_000_000) {
        format!("{}M", n / 1_000_000)
    } else if n >= 1000 && n.is_multiple_of(1000) {
        format!("{}k", n / 1000)
    } else {
        n.to_string()
    }
}

// ---------------------------------------------------------------------------------------
// Statistics and output

pub(crate) fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

pub(crate) fn min(values: &[f64]) -> f64 {
    values.iter().copied().fold(f64::INFINITY, f64::min)
}

pub(crate) fn max(values: &[f64]) -> f64 {
    values.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}

pub(crate) fn ms(seconds: f64) -> String {
    format!("{:.1}", seconds * 1e3)
}

/// Print a Markdown table.
pub(crate) fn print_table(header: &[&str], rows: &[Vec<String>]) {
    println!("| {} |", header.join(" | "));
    println!("|{}", "---|".repeat(header.len()));
    for row in rows {
        println!("| {} |", row.join(" | "));
    }
}

/// A preset as the command line spells it ("medium-build").
pub(crate) fn preset_name(preset: BvhPreset) -> String {
    use clap::ValueEnum as _;
    preset.to_possible_value().map_or_else(|| format!("{preset:?}"), |v| v.get_name().to_string())
}

pub(crate) fn device_line(ctx: &Context) -> String {
    let info = ctx.info();
    format!("{} ({}, Vulkan {}, {})", info.name, info.type_name(), info.api_version_string(), info.driver)
}

/// A plot drawn by plotters' bitmap backend (RGB rows) as PNG bytes.
pub(crate) fn encode_plot(w: u32, h: u32, buffer: Vec<u8>) -> Result<Vec<u8>> {
    let mut png = Vec::new();
    image::RgbImage::from_raw(w, h, buffer)
        .expect("buffer of the plot's size")
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .context("encoding the plot")?;
    Ok(png)
}

/// plotters draws text through ab_glyph with the fonts registered here: DejaVu Sans,
/// embedded in the binary, so no system font is needed.
pub(crate) fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        plotters::style::register_font("sans-serif", plotters::style::FontStyle::Normal, dejavu::sans::regular())
            .unwrap_or_else(|_| panic!("the embedded DejaVu Sans font parses"));
    });
}

// ---------------------------------------------------------------------------------------
// Timing a tracer

/// What tracing one ray set `reps` times measured.
pub(crate) struct Throughput {
    pub(crate) rays: usize,
    pub(crate) hits: Vec<Hit>,      // closest hits of the last repetition
    pub(crate) first_dispatch: f64, // seconds: a 1024-ray trace before timing, where lavapipe JIT-compiles
    pub(crate) device: Vec<f64>,    // seconds per repetition: device time of the intersect dispatch alone
    pub(crate) reorder: Vec<f64>,   // seconds per repetition: the host's reordering (Tracer::reorder_time)
    pub(crate) wall: Vec<f64>,      // seconds per repetition: trace_timed's wall time (upload, dispatch, readback)
}

impl Throughput {
    pub(crate) fn hit_count(&self) -> usize {
        self.hits.iter().filter(|h| h.is_hit()).count()
    }

    pub(crate) fn mrays(&self, seconds: f64) -> f64 {
        self.rays as f64 / seconds / 1e6
    }

    /// Seconds per repetition of the trace itself: the host's reordering of the rays
    /// (zero when off) plus the device time of the intersect dispatch.
    pub(crate) fn traced(&self) -> Vec<f64> {
        self.device.iter().zip(&self.reorder).map(|(d, r)| d + r).collect()
    }

    /// Table cells: rays, hit fraction, Mrays/s median, max and min of the trace (reorder
    /// + device), the reorder's median ms, wall Mrays/s median, first dispatch.
    pub(crate) fn cells(&self) -> Vec<String> {
        let (traced, wall) = (&self.traced(), &self.wall);
        vec![
            self.rays.to_string(),
            format!("{:.3}", self.hit_count() as f64 / self.rays as f64),
            format!("{:.2}", self.mrays(median(traced))),
            format!("{:.2}", self.mrays(max(traced))),
            format!("{:.2}", self.mrays(min(traced))),
            ms(median(&self.reorder)),
            format!("{:.2}", self.mrays(median(wall))),
            ms(self.first_dispatch),
        ]
    }
}

pub(crate) fn measure(tracer: &Tracer, rays: &[Ray], reps: usize) -> Result<Throughput> {
    Ok(measure_alternating(&[tracer], rays, reps)?.remove(0))
}

/// `measure` for several tracers of the same rays, their repetitions taken in turn so
/// that the machine's drift falls on all of them alike.
pub(crate) fn measure_alternating(tracers: &[&Tracer], rays: &[Ray], reps: usize) -> Result<Vec<Throughput>> {
    let mut out = Vec::new();
    for tracer in tracers {
        let start = Instant::now();
        tracer.trace_timed(&rays[..rays.len().min(1024)])?;
        let first_dispatch = start.elapsed().as_secs_f64();
        out.push(Throughput {
            rays: rays.len(),
            hits: vec![],
            first_dispatch,
            device: vec![],
            reorder: vec![],
            wall: vec![],
        });
    }
    for _ in 0..reps {
        for (tracer, t) in tracers.iter().zip(&mut out) {
            let start = Instant::now();
            let (h, time) = tracer.trace_timed(rays)?;
            t.wall.push(start.elapsed().as_secs_f64());
            t.device.push(time.as_secs_f64());
            t.reorder.push(tracer.reorder_time().as_secs_f64());
            t.hits = h;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    #[test]
    fn uv_sphere_is_closed_and_outward() {
        for target in [8, 100, 1000, 100_000] {
            let (positions, indices) = uv_sphere(target);
            assert!((indices.len() as f64 / target as f64 - 1.0).abs() < 0.2, "{target}: {}", indices.len());
            // Closed and consistently oriented: each directed edge once, and its reverse once.
            let mut edges = HashMap::new();
            for t in &indices {
                for k in 0..3 {
                    *edges.entry((t[k], t[(k + 1) % 3])).or_insert(0) += 1;
                }
            }
            assert!(edges.iter().all(|(&(a, b), &n)| n == 1 && edges.get(&(b, a)) == Some(&1)));
            // Outward: positive signed volume, close to the sphere's.
            let volume: f64 = indices
                .iter()
                .map(|t| {
                    let [a, b, c] = t.map(|i| positions[i as usize].as_dvec3());
                    a.dot(b.cross(c)) / 6.0
                })
                .sum();
            assert!(volume > 0.0);
            if target >= 1000 {
                assert!((volume / (4.0 / 3.0 * std::f64::consts::PI) - 1.0).abs() < 0.05);
            }
        }
    }

    #[test]
    fn coherent_rays_mostly_hit_the_sphere() {
        let rays = make_rays(RaySet::Coherent, 100, 0);
        assert_eq!(rays.len(), 10_000);
        let hits = rays
            .iter()
            .filter(|r| {
                // Distance of the centre from the ray's line below the radius.
                let (o, d) = (Vec3::from(r.origin), Vec3::from(r.dir));
                (o - d * o.dot(d)).length() < SPHERE_RADIUS
            })
            .count();
        assert!((0.85..0.95).contains(&(hits as f64 / 1e4)), "{hits}");
    }

    #[test]
    fn incoherent_rays_are_seeded_and_aim_inside_the_bounds() {
        let a = make_rays(RaySet::Incoherent, 30, 7);
        assert_eq!(a, make_rays(RaySet::Incoherent, 30, 7));
        assert_ne!(a, make_rays(RaySet::Incoherent, 30, 8));
        for r in &a {
            let (o, d) = (Vec3::from(r.origin), Vec3::from(r.dir));
            assert!((o.length() - VIEW_DISTANCE).abs() < 1e-4);
            assert!((d.length() - 1.0).abs() < 1e-5);
            assert!(o.dot(d) < 0.0, "aimed inwards");
        }
    }

    #[test]
    fn medians_and_labels() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert_eq!(count_label(100_000), "100k");
        assert_eq!(count_label(1_000_000), "1M");
        assert_eq!(count_label(1234), "1234");
    }
}
