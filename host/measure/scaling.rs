//! `raywave bench scaling`: how cost grows with the scene and the image. A generated UV
//! sphere of 10^3 .. 10^7 triangles: BVH build time, scene bytes on the GPU and trace time
//! per ray (the `bench rays` sets; the host's reordering and the device time) against N;
//! then the Whitted scene at 256^2 .. 4096^2 pixels: time per pixel. Markdown tables, a
//! CSV and a log-log plot (PNG).
//!
//! Scene arrays beyond the device's maxStorageBufferRange (128 MiB on lavapipe: 2.8 M
//! triangles of 48 B) are split over several bindings (`shaders::Split`), so every size is
//! traced. Beside the device time, the traversal's work per ray (inner nodes visited,
//! triangles tested) is replayed on the CPU for a sample of the rays: where time per ray
//! grows faster than the work, memory is the cause, not the tree.

use super::workloads::{encode_plot, make_rays, median, mesh_scene, register_font, uv_sphere, RaySet};
use crate::bvh::FlatBvh;
use crate::gpu::{Context, ContextOptions, DeviceChoice};
use crate::layout::{Ray, Triangle, LEAF_BIT};
use crate::render::{RenderOptions, Renderer, SceneData};
use crate::Tracer;
use anyhow::{anyhow, ensure, Context as _, Result};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `raywave bench scaling`.
#[derive(clap::Args, Debug)]
pub struct ScalingArgs {
    /// Triangle counts of the UV spheres, comma-separated (each rounded to a UV sphere's count).
    #[arg(long, value_delimiter = ',', default_values_t = [1_000, 10_000, 100_000, 1_000_000, 2_500_000, 10_000_000])]
    pub tris: Vec<usize>,
    /// Rays per set, rounded to a square.
    #[arg(long, default_value_t = 1_000_000)]
    pub rays: usize,
    /// Image sides of the Whitted renders, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [256, 512, 1024, 2048, 4096])]
    pub sides: Vec<u32>,
    /// The scene rendered at each image size.
    #[arg(long, default_value = "scenes/whitted.toml")]
    pub scene: PathBuf,
    /// Timed repetitions (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub reps: usize,
    /// Folder for scaling.csv and scaling.png.
    #[arg(short, long, default_value = "bench-out/scaling")]
    pub out: PathBuf,
    /// Device index or part of its name (see `raywave devices`).
    #[arg(long)]
    pub device: Option<DeviceChoice>,
}

/// One mesh size.
struct MeshRow {
    triangles: usize,
    build_ms: f64,
    depth: u32,
    scene_bytes: u64,
    parts: u32,             // bindings of the triangle array (1 unsplit)
    ns_per_ray: [f64; 2],   // coherent, incoherent
    hit_fraction: [f64; 2], // ...
    nodes_per_ray: [f64; 2],
    tris_per_ray: [f64; 2],
}

/// Rays of each set whose traversal is replayed on the CPU (every k-th ray).
const WORK_SAMPLE: usize = 100_000;

/// One image size.
struct ImageRow {
    side: u32,
    ms: f64,
    rays: u64,
    working_bytes: u64,
}

pub fn run(args: &ScalingArgs) -> Result<()> {
    ensure!(args.reps >= 1 && !args.tris.is_empty(), "--reps and --tris must not be empty or zero");
    let ctx = Context::new(&ContextOptions {
        device: args.device.clone().unwrap_or_default(),
        validation: None,
        ..Default::default()
    })
    .context("starting Vulkan")?;
    let range = ctx.info().max_storage_buffer_range as u64;
    println!("Scaling on {} (maxStorageBufferRange {} MiB)", ctx.info().name, range >> 20);
    let side = (args.rays as f64).sqrt().round().max(1.0) as usize;
    let sets = [make_rays(RaySet::Coherent, side, 1), make_rays(RaySet::Incoherent, side, 1)];

    let mut meshes = Vec::new();
    for &requested in &args.tris {
        let (positions, indices) = uv_sphere(requested);
        let scene = mesh_scene(positions, indices);
        let triangles = scene.triangle_count();
        let data = SceneData::new(&scene, Default::default());
        let tracer = Tracer::from_data(&ctx, &data)?;
        let (bvh, tris) = data.triangles.as_ref().ok_or_else(|| anyhow!("the UV sphere has no triangles"))?;
        let parts = tracer.splits().iter().find(|(n, _)| *n == "tri_prims").map_or(1, |(_, s)| s.parts);
        tracer.trace(&sets[0][..1024.min(sets[0].len())])?; // the driver's compile
        let mut row = MeshRow {
            triangles,
            build_ms: tracer.bvh_build.as_secs_f64() * 1e3,
            depth: bvh.depth,
            scene_bytes: tracer.scene_bytes(),
            parts,
            ns_per_ray: [0.0; 2],
            hit_fraction: [0.0; 2],
            nodes_per_ray: [0.0; 2],
            tris_per_ray: [0.0; 2],
        };
        for (k, rays) in sets.iter().enumerate() {
            let mut times = Vec::new();
            for _ in 0..args.reps {
                let (h, t) = tracer.trace_timed(rays)?;
                times.push((t + tracer.reorder_time()).as_secs_f64()); // with the host's reordering
                row.hit_fraction[k] = h.iter().filter(|h| h.is_hit()).count() as f64 / rays.len() as f64;
            }
            row.ns_per_ray[k] = median(&times) / rays.len() as f64 * 1e9;
            let step = rays.len().div_ceil(WORK_SAMPLE);
            let (mut nodes, mut tested, mut n) = (0u64, 0u64, 0u64);
            for ray in rays.iter().step_by(step) {
                let w = traversal_work(bvh, tris, ray);
                (nodes, tested, n) = (nodes + w.0 as u64, tested + w.1 as u64, n + 1);
            }
            row.nodes_per_ray[k] = nodes as f64 / n as f64;
            row.tris_per_ray[k] = tested as f64 / n as f64;
        }
        eprintln!(
            "{triangles} triangles: BVH {:.0} ms, {} part(s), {:.0}/{:.0} ns per ray",
            row.build_ms, row.parts, row.ns_per_ray[0], row.ns_per_ray[1]
        );
        drop(tracer);
        meshes.push(row);
    }

    let scene = crate::scene::load_scene(&args.scene)?;
    let mut renderer = Renderer::new(&ctx, &scene, Default::default())?;
    let mut images = Vec::new();
    let mut options = RenderOptions::from_scene(&scene);
    (options.width, options.height, options.spp) = (64, 64, 1);
    renderer.render(&options)?; // the driver's compile
    for &s in &args.sides {
        (options.width, options.height) = (s, s);
        let mut times = Vec::new();
        let mut last = None;
        for _ in 0..args.reps {
            let start = Instant::now();
            let (_, stats) = renderer.render(&options)?;
            times.push(start.elapsed().as_secs_f64() * 1e3);
            last = Some(stats);
        }
        let stats = last.expect("one rep at least");
        images.push(ImageRow { side: s, ms: median(&times), rays: stats.rays, working_bytes: stats.working_bytes });
        eprintln!("{s}x{s}: {:.0} ms", median(&times));
    }

    let mut md = String::from(
        "| triangles | BVH build ms | BVH depth | scene MiB | B/tri | triangle bindings | coherent ns/ray | incoherent ns/ray | nodes/ray (coh., inc.) | triangles tested/ray | ns per node visit | hit fraction |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let mut csv = String::from(
        "triangles,bvh_build_ms,bvh_depth,scene_bytes,triangle_bindings,coherent_ns_per_ray,incoherent_ns_per_ray,\
         coherent_nodes_per_ray,incoherent_nodes_per_ray,coherent_tris_per_ray,incoherent_tris_per_ray\n",
    );
    for m in &meshes {
        let per_visit = [0, 1].map(|k| m.ns_per_ray[k] / m.nodes_per_ray[k].max(1.0));
        let _ = writeln!(
            md,
            "| {} | {:.1} | {} | {:.2} | {:.1} | {} | {:.1} | {:.1} | {:.1}, {:.1} | {:.1}, {:.1} | {:.2}, {:.2} | {:.3}, {:.3} |",
            m.triangles,
            m.build_ms,
            m.depth,
            m.scene_bytes as f64 / 1048576.0,
            m.scene_bytes as f64 / m.triangles as f64,
            m.parts,
            m.ns_per_ray[0],
            m.ns_per_ray[1],
            m.nodes_per_ray[0],
            m.nodes_per_ray[1],
            m.tris_per_ray[0],
            m.tris_per_ray[1],
            per_visit[0],
            per_visit[1],
            m.hit_fraction[0],
            m.hit_fraction[1],
        );
        let _ = writeln!(
            csv,
            "{},{:.3},{},{},{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3}",
            m.triangles,
            m.build_ms,
            m.depth,
            m.scene_bytes,
            m.parts,
            m.ns_per_ray[0],
            m.ns_per_ray[1],
            m.nodes_per_ray[0],
            m.nodes_per_ray[1],
            m.tris_per_ray[0],
            m.tris_per_ray[1]
        );
    }
    md.push_str("\n| image | render ms | ns per pixel | rays | ns per ray | queues MiB |\n|---|---|---|---|---|---|\n");
    csv.push_str("\nside,render_ms,ns_per_pixel,rays,working_bytes\n");
    for i in &images {
        let pixels = (i.side as f64).powi(2);
        let _ = writeln!(
            md,
            "| {0}x{0} | {1:.0} | {2:.1} | {3} | {4:.1} | {5:.1} |",
            i.side,
            i.ms,
            i.ms * 1e6 / pixels,
            i.rays,
            i.ms * 1e6 / i.rays as f64,
            i.working_bytes as f64 / 1048576.0
        );
        let _ = writeln!(csv, "{},{:.3},{:.3},{},{}", i.side, i.ms, i.ms * 1e6 / pixels, i.rays, i.working_bytes);
    }
    print!("\n{md}");
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    crate::output::write_atomic(&args.out.join("scaling.csv"), csv.as_bytes())?;
    crate::output::write_atomic(&args.out.join("scaling.md"), md.as_bytes())?;
    crate::output::write_atomic(&args.out.join("scaling.png"), &plot(&meshes, &images, &args.scene)?)?;
    println!("\nwrote {}/scaling.{{csv,md,png}}", args.out.display());
    Ok(())
}

/// The closest-hit traversal of lib/bvh.wgsl (nearest child first, the far one stacked)
/// replayed on the CPU: the inner nodes it fetches and the triangles it tests for `ray`.
/// Hits come from obvhs's Moller-Trumbore test; a rounding difference from the device's
/// watertight test moves a count by a node or two on rare rays, not the mean. The box test
/// is lib/ray.wgsl's ray_box (its rounded-up exit included) on its inverse direction.
fn traversal_work(bvh: &FlatBvh, tris: &[Triangle], ray: &Ray) -> (u32, u32) {
    use glam::Vec3A;
    let mut r = obvhs::ray::Ray::new(ray.origin.into(), ray.dir.into(), ray.tmin, ray.tmax);
    // lib/ray.wgsl's safe_inverse (obvhs clamps at f32::EPSILON instead).
    r.inv_direction = r.direction.map(|x| if x.abs() < 1e-30 { 1e30f32.copysign(x) } else { 1.0 / x });
    let robust_exit = 1.000_000_4_f32;
    let slab = |lo: [f32; 3], hi: [f32; 3], r: &obvhs::ray::Ray| -> Option<f32> {
        let (t0, t1) = ((Vec3A::from(lo) - r.origin) * r.inv_direction, (Vec3A::from(hi) - r.origin) * r.inv_direction);
        let near = t0.min(t1).max_element().max(r.tmin);
        let far = (t0.max(t1) * robust_exit).min_element().min(r.tmax);
        (near <= far).then_some(near)
    };
    let (mut nodes, mut tested) = (0, 0);
    let mut stack = Vec::with_capacity(bvh.depth as usize + 1);
    let mut word = bvh.root;
    loop {
        if word & LEAF_BIT != 0 {
            let (first, count) = crate::bvh::leaf_range(word);
            let (first, count) = (first as usize, count as usize);
            for t in &tris[first..first + count] {
                tested += 1;
                let tri = obvhs::triangle::Triangle { v0: t.v0.into(), v1: t.v1.into(), v2: t.v2.into() };
                r.tmax = r.tmax.min(tri.intersect(&r));
            }
        } else {
            nodes += 1;
            let n = &bvh.nodes[word as usize];
            match (slab(n.left_min, n.left_max, &r), slab(n.right_min, n.right_max, &r)) {
                (Some(tl), Some(tr)) => {
                    let (near, far) = if tl <= tr { (n.left, n.right) } else { (n.right, n.left) };
                    stack.push(far);
                    word = near;
                    continue;
                }
                (Some(_), None) => {
                    word = n.left;
                    continue;
                }
                (None, Some(_)) => {
                    word = n.right;
                    continue;
                }
                (None, None) => {}
            }
        }
        match stack.pop() {
            Some(w) => word = w,
            None => return (nodes, tested),
        }
    }
}

/// A tick label: two significant digits, with k and M for large values.
fn significant(v: f64) -> String {
    let (scaled, suffix) = match v {
        v if v >= 1e6 => (v / 1e6, "M"),
        v if v >= 1e3 => (v / 1e3, "k"),
        v => (v, ""),
    };
    let decimals = (1 - scaled.abs().max(1e-12).log10().floor() as i32).max(0) as usize;
    let text = format!("{scaled:.decimals$}");
    let text = if text.contains('.') { text.trim_end_matches('0').trim_end_matches('.') } else { &text };
    format!("{text}{suffix}")
}

type Series = (&'static str, plotters::style::RGBColor, Vec<(f64, f64)>);

/// Six log-log panels: BVH build, scene bytes, time per ray, traversal work per ray and
/// time per node visited against triangles, and time per pixel against pixels.
fn plot(meshes: &[MeshRow], images: &[ImageRow], scene: &std::path::Path) -> Result<Vec<u8>> {
    use plotters::prelude::*;
    register_font();
    let (w, h) = (1800u32, 1000u32);
    let mut buffer = vec![0u8; (w * h * 3) as usize];
    let n = |m: &MeshRow| m.triangles as f64;
    let series = |name, color, f: &dyn Fn(&MeshRow) -> f64| -> Series {
        (name, color, meshes.iter().map(|m| (n(m), f(m))).collect())
    };
    let panels: [(&str, &str, &str, Vec<Series>); 6] = [
        ("BVH build (CPU, one thread)", "triangles", "ms", vec![series("build", BLUE, &|m| m.build_ms)]),
        (
            "scene buffers on the GPU",
            "triangles",
            "MiB",
            vec![series("scene", BLUE, &|m| m.scene_bytes as f64 / 1048576.0)],
        ),
        (
            "closest hit, device time per ray",
            "triangles",
            "ns per ray",
            vec![series("coherent", BLUE, &|m| m.ns_per_ray[0]), series("incoherent", RED, &|m| m.ns_per_ray[1])],
        ),
        (
            "traversal work per ray (CPU replay)",
            "triangles",
            "per ray",
            vec![
                series("nodes, coherent", BLUE, &|m| m.nodes_per_ray[0]),
                series("nodes, incoherent", RED, &|m| m.nodes_per_ray[1]),
                series("triangles, coherent", CYAN, &|m| m.tris_per_ray[0]),
                series("triangles, incoherent", MAGENTA, &|m| m.tris_per_ray[1]),
            ],
        ),
        (
            "device time per node visited",
            "triangles",
            "ns per node",
            vec![
                series("coherent", BLUE, &|m| m.ns_per_ray[0] / m.nodes_per_ray[0].max(1.0)),
                series("incoherent", RED, &|m| m.ns_per_ray[1] / m.nodes_per_ray[1].max(1.0)),
            ],
        ),
        (
            "render time per pixel (1 spp)",
            "pixels",
            "ns per pixel",
            vec![(
                "render",
                BLUE,
                images.iter().map(|i| ((i.side as f64).powi(2), i.ms * 1e6 / (i.side as f64).powi(2))).collect(),
            )],
        ),
    ];
    let err = |e: &dyn std::fmt::Display| anyhow!("drawing the scaling plot: {e}");
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let title = format!("raywave scaling: UV spheres; {}", scene.display());
        let root = root.titled(&title, ("sans-serif", 22)).map_err(|e| err(&e))?;
        for (area, (title, xdesc, ydesc, series)) in root.split_evenly((2, 3)).iter().zip(panels) {
            // Log-log as log10 of both on linear axes, labelled with the values themselves:
            // plotters' log axes label only whole decades, too few over one or two.
            let log = |(x, y): (f64, f64)| (x.log10(), y.log10());
            let points: Vec<(f64, f64)> =
                series.iter().flat_map(|s| s.2.iter().copied()).filter(|p| p.0 > 0.0 && p.1 > 0.0).map(log).collect();
            if points.is_empty() {
                continue;
            }
            let (xlo, xhi) =
                points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.0), b.max(p.0)));
            let (ylo, yhi) =
                points.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
            let (xpad, ypad) = (((xhi - xlo) * 0.08).max(0.1), ((yhi - ylo) * 0.1).max(0.1));
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 18))
                .margin(15)
                .x_label_area_size(45)
                .y_label_area_size(65)
                .build_cartesian_2d(xlo - xpad..xhi + xpad, ylo - ypad..yhi + ypad)
                .map_err(|e| err(&e))?;
            chart
                .configure_mesh()
                .x_desc(format!("{xdesc} (log scale)"))
                .y_desc(format!("{ydesc} (log scale)"))
                .x_labels(8)
                .y_labels(10)
                .x_label_formatter(&|v| significant(10f64.powf(*v)))
                .y_label_formatter(&|v| significant(10f64.powf(*v)))
                .label_style(("sans-serif", 13))
                .axis_desc_style(("sans-serif", 15))
                .draw()
                .map_err(|e| err(&e))?;
            for (name, color, data) in series {
                let data: Vec<(f64, f64)> = data.into_iter().filter(|p| p.0 > 0.0 && p.1 > 0.0).map(log).collect();
                chart
                    .draw_series(LineSeries::new(data.clone(), color.stroke_width(2)))
                    .map_err(|e| err(&e))?
                    .label(name)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
                chart.draw_series(data.iter().map(|&p| Circle::new(p, 4, color.filled()))).map_err(|e| err(&e))?;
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperLeft)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 13))
                .draw()
                .map_err(|e| err(&e))?;
        }
        root.present().map_err(|e| err(&e))?;
    }
    encode_plot(w, h, buffer)
}

#[cfg(test)]
mod tests {
    #[test]
    fn tick_labels_have_two_significant_digits() {
        let labels: Vec<String> =
            [6300.000000001, 32.0, 0.316, 7.94, 1.0, 4.6e3, 2.5e6, 1e7].map(super::significant).into();
        assert_eq!(labels, ["6.3k", "32", "0.32", "7.9", "1", "4.6k", "2.5M", "10M"]);
    }
}
