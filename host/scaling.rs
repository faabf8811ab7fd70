//! `raywave bench scaling`: how cost grows with the scene and the image. A generated UV
//! sphere of 10^3 .. 10^7 triangles: BVH build time, scene bytes on the GPU and device time
//! per ray (the `bench rays` sets) against N; then the Whitted scene at 256^2 .. 4096^2
//! pixels: time per pixel. Markdown tables, a CSV and a log-log plot (PNG).
//!
//! Scene buffers are not split: a mesh whose triangle buffer exceeds the device's
//! maxStorageBufferRange (128 MiB on lavapipe: 2.79 M triangles of 48 B) is built on the
//! CPU but not traced, and the tables say so.

use crate::bench::{make_rays, median, mesh_scene, triangle_boxes, uv_sphere, RaySet};
use crate::gpu::{Context, ContextOptions, DeviceChoice};
use crate::layout;
use crate::render::{RenderOptions, Renderer};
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
    scene_bytes: Option<u64>,     // None: not uploaded (beyond the buffer range)
    ns_per_ray: Option<[f64; 2]>, // coherent, incoherent
    hit_fraction: Option<[f64; 2]>,
}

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
        let fits = (triangles * size_of::<layout::Triangle>()) as u64 <= range;
        let mut row =
            MeshRow { triangles, build_ms: 0.0, depth: 0, scene_bytes: None, ns_per_ray: None, hit_fraction: None };
        if fits {
            let tracer = Tracer::new(&ctx, &scene, Default::default())?;
            row.build_ms = tracer.bvh_build.as_secs_f64() * 1e3;
            row.scene_bytes = Some(tracer.scene_bytes());
            tracer.trace(&sets[0][..1024.min(sets[0].len())])?; // the driver's compile
            let mut ns = [0.0; 2];
            let mut hits = [0.0; 2];
            for (k, rays) in sets.iter().enumerate() {
                let mut times = Vec::new();
                for _ in 0..args.reps {
                    let (h, t) = tracer.trace_timed(rays)?;
                    times.push(t.as_secs_f64());
                    hits[k] = h.iter().filter(|h| h.is_hit()).count() as f64 / rays.len() as f64;
                }
                ns[k] = median(&times) / rays.len() as f64 * 1e9;
            }
            row.ns_per_ray = Some(ns);
            row.hit_fraction = Some(hits);
        }
        // The BVH's depth (and, for meshes too large to trace, its build time): the tree
        // of the triangles' boxes alone.
        let mut builds = Vec::new();
        for _ in 0..if fits { 1 } else { args.reps } {
            let boxes = triangle_boxes(&scene);
            let flat = crate::bvh::build(&boxes, Default::default());
            builds.push(flat.build_time.as_secs_f64() * 1e3);
            row.depth = flat.depth;
        }
        if !fits {
            row.build_ms = median(&builds);
        }
        eprintln!("{triangles} triangles: BVH {:.0} ms{}", row.build_ms, if fits { "" } else { ", not traced" });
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
        "| triangles | BVH build ms | BVH depth | scene MiB | B/tri | coherent ns/ray | incoherent ns/ray | hit fraction (coh., inc.) |\n|---|---|---|---|---|---|---|---|\n",
    );
    let mut csv =
        String::from("triangles,bvh_build_ms,bvh_depth,scene_bytes,coherent_ns_per_ray,incoherent_ns_per_ray\n");
    for m in &meshes {
        let opt = |v: Option<f64>, p: usize| v.map_or("not traced".into(), |v| format!("{v:.p$}"));
        let _ = writeln!(
            md,
            "| {} | {:.1} | {} | {} | {} | {} | {} | {} |",
            m.triangles,
            m.build_ms,
            m.depth,
            m.scene_bytes.map_or(
                format!("> range ({:.0} MiB of triangles)", (m.triangles * 48) as f64 / 1048576.0),
                |b| format!("{:.2}", b as f64 / 1048576.0)
            ),
            opt(m.scene_bytes.map(|b| b as f64 / m.triangles as f64), 1),
            opt(m.ns_per_ray.map(|n| n[0]), 1),
            opt(m.ns_per_ray.map(|n| n[1]), 1),
            m.hit_fraction.map_or("".into(), |h| format!("{:.3}, {:.3}", h[0], h[1])),
        );
        let num = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.3}"));
        let _ = writeln!(
            csv,
            "{},{:.3},{},{},{},{}",
            m.triangles,
            m.build_ms,
            m.depth,
            m.scene_bytes.map_or(String::new(), |b| b.to_string()),
            num(m.ns_per_ray.map(|n| n[0])),
            num(m.ns_per_ray.map(|n| n[1]))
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

/// A tick label: two significant digits, with k and M for large values.
fn significant(v: f64) -> String {
    let digits = |x: f64| {
        let p = 10f64.powf(x.abs().log10().floor() - 1.0);
        (x / p).round() * p
    };
    match v {
        v if v >= 1e6 => format!("{}M", digits(v / 1e6)),
        v if v >= 1e3 => format!("{}k", digits(v / 1e3)),
        v if v >= 1.0 => format!("{}", digits(v)),
        v => format!("{:.2}", digits(v)),
    }
}

type Series = (&'static str, plotters::style::RGBColor, Vec<(f64, f64)>);

/// Four log-log panels: BVH build, scene bytes and time per ray against triangles, and
/// time per pixel against pixels.
fn plot(meshes: &[MeshRow], images: &[ImageRow], scene: &std::path::Path) -> Result<Vec<u8>> {
    use plotters::prelude::*;
    crate::tradeoff::register_font();
    let (w, h) = (1400u32, 1000u32);
    let mut buffer = vec![0u8; (w * h * 3) as usize];
    let n = |m: &MeshRow| m.triangles as f64;
    let traced: Vec<&MeshRow> = meshes.iter().filter(|m| m.ns_per_ray.is_some()).collect();
    let panels: [(&str, &str, &str, Vec<Series>); 4] = [
        (
            "BVH build (CPU, one thread)",
            "triangles",
            "ms",
            vec![("build", BLUE, meshes.iter().map(|m| (n(m), m.build_ms)).collect())],
        ),
        (
            "scene buffers on the GPU",
            "triangles",
            "MiB",
            vec![(
                "scene",
                BLUE,
                traced.iter().map(|m| (n(m), m.scene_bytes.unwrap_or(0) as f64 / 1048576.0)).collect(),
            )],
        ),
        (
            "closest hit, device time per ray",
            "triangles",
            "ns per ray",
            vec![
                ("coherent", BLUE, traced.iter().map(|m| (n(m), m.ns_per_ray.expect("traced")[0])).collect()),
                ("incoherent", RED, traced.iter().map(|m| (n(m), m.ns_per_ray.expect("traced")[1])).collect()),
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
        for (area, (title, xdesc, ydesc, series)) in root.split_evenly((2, 2)).iter().zip(panels) {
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
    crate::tradeoff::encode_plot(w, h, buffer)
}
