//! `raywave tradeoff SCENE`: what each speed-for-accuracy setting costs and buys on one
//! scene. A converged reference is rendered first (every knob at its most accurate value),
//! then each knob is swept alone from the scene's own settings, then the combinations that
//! matter. Every setting gets its time (BVH build, shader compile + pipeline creation,
//! first-dispatch JIT, trace), rays per second, GPU memory and its error against the
//! reference (RMSE, PSNR, NVIDIA FLIP mean, pixels off by more than 1/255), written as a
//! CSV, a Markdown table and a plot of error against time with the Pareto front marked.
//!
//! A knob is one entry of [`KNOBS`]: its name, its reference value, the values swept, and
//! how to set it from the text of a value.

use super::workloads::{encode_plot, preset_name, register_font};
use crate::gpu::{Context, ContextOptions, DeviceChoice};
use crate::output::Image;
use crate::render::{RenderOptions, Renderer};
use crate::scene::{RenderSettings, Scene};
use anyhow::{anyhow, bail, ensure, Context as _, Result};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// One configuration to render: the scene-side settings (they change the composed shaders
/// or the BVH, so a new [`Renderer`]) and the per-render options.
#[derive(Clone, Debug)]
pub struct Setting {
    pub label: String,
    pub kind: &'static str, // "reference", "noise floor", "default", "knob", "grid" or "combined"
    pub scene: RenderSettings,
    pub options: RenderOptions,
}

impl Setting {
    /// What decides the renderer: settings that change the shaders, the BVH or its build.
    fn renderer_key(&self) -> String {
        let mut s = self.scene.clone();
        // Per-render values of the scene settings are overridden by the options.
        (s.spp, s.seed, s.max_depth, s.min_weight) = (0, 0, 0, 0.0);
        format!("{s:?} {:?}", self.options.preset)
    }

    /// Every knob's value, the identity of a setting in the sweep.
    fn signature(&self) -> String {
        let knobs: Vec<String> = KNOBS.iter().map(|k| (k.current)(self)).collect();
        format!("{} seed {}", knobs.join(" "), self.options.seed)
    }
}

/// A speed-for-accuracy knob.
pub struct Knob {
    pub name: &'static str,             // CSV column, `--knob NAME=...`, labels "NAME=VALUE"
    pub reference: &'static str,        // the value of the converged reference
    pub quick_reference: &'static str,  // ... with --quick
    pub sweep: &'static [&'static str], // values tried, each alone from the scene's settings
    pub quick: &'static [&'static str], // ... with --quick
    pub applies: fn(&Scene) -> bool,    // whether the knob can change this scene's render
    pub apply: fn(&mut Setting, &str) -> std::result::Result<(), String>,
    pub current: fn(&Setting) -> String,
}

/// Set a scene setting written as its spelling (`scene::spelled!` types), or say which knob
/// could not read it.
fn spelled<T: std::str::FromStr<Err = String>>(field: &mut T, v: &str, knob: &str) -> std::result::Result<(), String> {
    *field = v.parse().map_err(|e| format!("{knob}: {e}"))?;
    Ok(())
}

fn parse<T: std::str::FromStr>(v: &str, what: &str) -> std::result::Result<T, String> {
    v.parse().map_err(|_| format!("{what}: cannot read {v:?}"))
}

fn spawns_rays(scene: &Scene) -> bool {
    scene.materials.iter().any(|m| m.mirror != glam::Vec3::ZERO || m.glass.is_some())
}

/// The knobs, most accurate value first as the reference. A new knob is one more entry
/// here: the reference takes the robust value, and `apply` sets the field (on
/// `Setting::options` for a per-render option, on `Setting::scene` for a setting that
/// changes the shaders or the BVH); the renderer key, the CSV and the labels follow.
pub const KNOBS: &[Knob] = &[
    Knob {
        name: "spp",
        reference: "256",
        quick_reference: "64",
        sweep: &["1", "4", "16", "64"],
        quick: &["1", "4"],
        applies: |s| s.camera.jitter,
        apply: |s, v| {
            s.options.spp = parse(v, "spp")?;
            if s.options.spp == 0 {
                return Err("spp must be at least 1".into());
            }
            Ok(())
        },
        current: |s| s.options.spp.to_string(),
    },
    Knob {
        // Adaptive sampling: "E/MAX" (target error, most samples a pixel gets, the first
        // pass the spp knob's) or "E/MAX/FIRST" (and the first pass's spp); "uniform" is
        // spp everywhere (docs/adaptive.md).
        name: "sampling",
        reference: "uniform",
        quick_reference: "uniform",
        sweep: &["0.1/16/1", "0.01/16/1", "0.002/16/1", "0.0005/16/1", "0.001/16/2", "0.002/64/4"],
        quick: &["0.1/16/1"],
        applies: |s| s.camera.jitter,
        apply: |s, v| {
            if v == "uniform" {
                s.options.sampling = crate::scene::Sampling::Uniform;
                return Ok(());
            }
            let parts: Vec<&str> = v.split('/').collect();
            let (e, max, first) = match parts[..] {
                [e, max] => (e, max, None),
                [e, max, first] => (e, max, Some(first)),
                _ => return Err(format!("sampling: {v:?} is not uniform, E/MAX or E/MAX/FIRST")),
            };
            s.options.sampling = crate::scene::Sampling::Adaptive;
            s.options.target_error = crate::scene::parse_target_error(e)?;
            s.options.max_spp = parse(max, "sampling: max_spp")?;
            if let Some(first) = first {
                s.options.spp = parse(first, "sampling: first pass spp")?;
            }
            if s.options.spp == 0 {
                return Err("sampling: the first pass needs at least 1 spp".into());
            }
            crate::scene::check_max_spp(s.options.spp, s.options.max_spp).map(|_| ())
        },
        current: |s| match s.options.sampling {
            crate::scene::Sampling::Uniform => "uniform".into(),
            crate::scene::Sampling::Adaptive => format!("{}/{}", s.options.target_error, s.options.max_spp),
        },
    },
    Knob {
        name: "max_depth",
        reference: "16",
        quick_reference: "12",
        sweep: &["0", "1", "2", "3", "5", "8"],
        quick: &["1", "2"],
        applies: spawns_rays,
        apply: |s, v| {
            s.options.max_depth = parse(v, "max_depth")?;
            Ok(())
        },
        current: |s| s.options.max_depth.to_string(),
    },
    Knob {
        name: "min_weight",
        reference: "0",
        quick_reference: "0",
        sweep: &["1e-4", "1e-3", "1e-2", "0.1"],
        quick: &["0.1"],
        applies: spawns_rays,
        apply: |s, v| {
            s.options.min_weight = parse(v, "min_weight")?;
            if !(0.0..1.0).contains(&s.options.min_weight) {
                return Err("min_weight must be in [0, 1)".into());
            }
            Ok(())
        },
        current: |s| format!("{:e}", s.options.min_weight),
    },
    Knob {
        name: "triangle_test",
        reference: "watertight",
        quick_reference: "watertight",
        sweep: &["moller-trumbore"],
        quick: &["moller-trumbore"],
        applies: |s| s.triangle_count() > 0,
        apply: |s, v| spelled(&mut s.scene.triangle_test, v, "triangle_test"),
        current: |s| s.scene.triangle_test.to_string(),
    },
    Knob {
        name: "bvh",
        reference: "very-slow-build",
        quick_reference: "very-slow-build",
        sweep: &["fastest-build", "fast-build", "medium-build"],
        quick: &["fastest-build"],
        applies: |_| true,
        apply: |s, v| {
            s.options.preset = clap::ValueEnum::from_str(v, false).map_err(|_| format!("bvh: unknown preset {v:?}"))?;
            Ok(())
        },
        current: |s| preset_name(s.options.preset),
    },
    Knob {
        // Pixels per tile of the wavefront (0: as many as the queue budget allows).
        name: "tile_pixels",
        reference: "0",
        quick_reference: "0",
        sweep: &["1024", "16384"],
        quick: &["256"],
        applies: |_| true,
        apply: |s, v| {
            s.options.tile_pixels = parse(v, "tile_pixels")?;
            Ok(())
        },
        current: |s| s.options.tile_pixels.to_string(),
    },
    Knob {
        // How spawned rays leave a surface: error bounds (robust) or a fixed epsilon.
        name: "ray_origin",
        reference: "error-bounds",
        quick_reference: "error-bounds",
        sweep: &["epsilon=1e-4", "epsilon=1e-3", "epsilon=1e-2"],
        quick: &["epsilon=1e-3"],
        applies: |_| true,
        apply: |s, v| spelled(&mut s.scene.ray_origin, v, "ray_origin"),
        current: |s| s.scene.ray_origin.to_string(),
    },
    Knob {
        // Arithmetic of the triangle, sphere and plane tests (f64 needs shaderFloat64;
        // `run_scene` takes f32 for the reference on a device without it).
        name: "precision",
        reference: "f64",
        quick_reference: "f64",
        sweep: &["f32", "f64"], // whichever the scene does not use
        quick: &["f32", "f64"],
        applies: |s| s.triangle_count() > 0 || !s.spheres.is_empty() || !s.planes.is_empty(),
        apply: |s, v| spelled(&mut s.scene.precision, v, "precision"),
        current: |s| s.scene.precision.to_string(),
    },
    Knob {
        // Node layout of the triangles' BVH. Both layouts find the same hits (tests/cwbvh.rs),
        // so the error column shows only noise and the time columns the layout; the
        // reference is the BVH2, the layout every other part of the renderer uses.
        name: "bvh_layout",
        reference: "bvh2",
        quick_reference: "bvh2",
        sweep: &["bvh2", "cwbvh"], // whichever the scene does not use
        quick: &["bvh2", "cwbvh"],
        applies: |s| s.triangle_count() > 0,
        apply: |s, v| spelled(&mut s.scene.bvh_layout, v, "bvh_layout"),
        current: |s| s.scene.bvh_layout.to_string(),
    },
    Knob {
        // Who finds the hits: our BVH traversal or the driver's acceleration structures
        // (docs/ray_query.md). The same images to float rounding, but for the rays the
        // driver's triangle test lets through; the reference is ours. `run_scene` takes
        // it out of the sweep on a device without ray queries.
        name: "backend",
        reference: "compute",
        quick_reference: "compute",
        sweep: &["compute", "ray-query"], // whichever the scene does not use
        quick: &["compute", "ray-query"],
        applies: |s| {
            s.triangle_count() > 0
                || !s.spheres.is_empty()
                || !s.shapes.is_empty()
                || !s.csgs.is_empty()
                || !s.blobs.is_empty()
                || !s.implicits.is_empty()
                || !s.instances.is_empty()
        },
        apply: |s, v| spelled(&mut s.scene.backend, v, "backend"),
        current: |s| s.scene.backend.to_string(),
    },
    Knob {
        // Threads per workgroup of every kernel: speed only, the image is the same
        // (tests/workgroup.rs); the reference takes the default.
        name: "workgroup_size",
        reference: "64",
        quick_reference: "64",
        sweep: &["16", "32", "128", "256"],
        quick: &["256"],
        applies: |_| true,
        apply: |s, v| {
            s.scene.workgroup_size = crate::scene::parse_workgroup_size(v)?;
            Ok(())
        },
        current: |s| s.scene.workgroup_size.to_string(),
    },
];

/// Knobs swept together over every pair of their values: samples and depth both cost
/// time in proportion and leave different errors (noise against missing bounces).
pub const GRIDS: &[(&str, &str)] = &[("spp", "max_depth")];

/// Settings that move several knobs at once ("knob=value" each).
pub const COMBINED: &[(&str, &[&str])] = &[
    ("cheapest", &["spp=1", "max_depth=1", "min_weight=0.1", "triangle_test=moller-trumbore", "bvh=fastest-build"]),
    ("fast", &["spp=4", "max_depth=3", "min_weight=1e-2", "bvh=fastest-build"]),
];

fn knob(name: &str) -> Result<&'static Knob> {
    KNOBS.iter().find(|k| k.name == name).ok_or_else(|| {
        let names: Vec<_> = KNOBS.iter().map(|k| k.name).collect();
        anyhow!("unknown knob {name:?} (knobs: {})", names.join(", "))
    })
}

/// Apply "name=value" to a setting.
fn set(s: &mut Setting, assignment: &str) -> Result<()> {
    let (name, value) = assignment.split_once('=').ok_or_else(|| anyhow!("{assignment:?} is not NAME=VALUE"))?;
    (knob(name)?.apply)(s, value).map_err(|e| anyhow!(e))
}

/// Arguments of `raywave tradeoff`.
#[derive(clap::Args, Debug, Clone)]
pub struct TradeoffArgs {
    /// Scene file (TOML).
    pub scene: PathBuf,
    /// A small sweep: a quarter of the scene's image size, a 64-spp reference, two or fewer
    /// values per knob (well under a minute on lavapipe).
    #[arg(long)]
    pub quick: bool,
    /// Folder for tradeoff.csv, tradeoff.md, tradeoff.png and reference.png.
    #[arg(short, long, default_value = "tradeoff-out")]
    pub out: PathBuf,
    /// Image width (default: the scene's, a quarter of it with --quick).
    #[arg(long)]
    pub width: Option<u32>,
    /// Image height (default: the scene's, a quarter of it with --quick).
    #[arg(long)]
    pub height: Option<u32>,
    /// Values to sweep for a knob instead of its own, e.g. `--knob spp=1,2,8`; repeatable.
    #[arg(long = "knob", value_name = "NAME=V1,V2,...")]
    pub knobs: Vec<String>,
    /// Override the reference's value of a knob, e.g. `--reference spp=1024`; repeatable.
    #[arg(long = "reference", value_name = "NAME=VALUE")]
    pub references: Vec<String>,
    /// Timed renders per setting (the median is reported); the reference and its noise
    /// floor are rendered once.
    #[arg(long, default_value_t = 1)]
    pub reps: usize,
    /// Device index or part of its name (see `raywave devices`).
    #[arg(long)]
    pub device: Option<DeviceChoice>,
    /// No progress lines on stderr.
    #[arg(short, long)]
    pub quiet: bool,
    /// Also run the extremes suite in every precision, ray-origin and triangle-test
    /// setting and draw its wrong answers against its time as a second panel (and a
    /// second table in tradeoff.md).
    #[arg(long)]
    pub robustness: bool,
}

/// The settings of a sweep: the reference, its noise floor (the reference again with
/// another seed), the scene's own settings, each knob alone, the grids, the combinations.
pub fn plan(scene: &Scene, args: &TradeoffArgs) -> Result<Vec<Setting>> {
    let mut options = RenderOptions::from_scene(scene);
    let divide = if args.quick { 4 } else { 1 };
    options.width = args.width.unwrap_or((scene.camera.width / divide).max(1));
    options.height = args.height.unwrap_or((scene.camera.height / divide).max(1));
    ensure!(options.width > 0 && options.height > 0, "--width and --height must be at least 1");
    let base = Setting { label: "scene settings".into(), kind: "default", scene: scene.settings.clone(), options };

    let mut sweeps: Vec<(&Knob, Vec<String>)> = KNOBS
        .iter()
        .filter(|k| (k.applies)(scene))
        .map(|k| (k, (if args.quick { k.quick } else { k.sweep }).iter().map(|v| v.to_string()).collect()))
        .collect();
    for spec in &args.knobs {
        let (name, values) = spec.split_once('=').ok_or_else(|| anyhow!("--knob {spec:?} is not NAME=V1,V2,..."))?;
        let k = knob(name)?;
        let values: Vec<String> = values.split(',').map(|v| v.trim().to_string()).filter(|v| !v.is_empty()).collect();
        match sweeps.iter_mut().find(|(s, _)| s.name == k.name) {
            Some(entry) => entry.1 = values,
            None => sweeps.push((k, values)),
        }
    }

    let mut reference = base.clone();
    (reference.label, reference.kind) = ("reference".into(), "reference");
    for k in KNOBS {
        (k.apply)(&mut reference, if args.quick { k.quick_reference } else { k.reference }).map_err(|e| anyhow!(e))?;
    }
    for r in &args.references {
        set(&mut reference, r).with_context(|| format!("--reference {r}"))?;
    }
    // The reference takes a seed no other setting uses, so that every error is measured
    // against independent noise; the noise floor takes another.
    reference.options.seed = base.options.seed.wrapping_add(1);
    let mut floor = reference.clone();
    (floor.label, floor.kind) = ("reference (other seed)".into(), "noise floor");
    floor.options.seed = base.options.seed.wrapping_add(2);

    let mut plan = vec![reference, floor, base.clone()];
    let push = |plan: &mut Vec<Setting>, s: Setting| {
        let sig = s.signature();
        if !plan.iter().any(|p| p.signature() == sig) {
            plan.push(s);
        }
    };
    for (k, values) in &sweeps {
        for v in values {
            let mut s = base.clone();
            (k.apply)(&mut s, v).map_err(|e| anyhow!(e)).with_context(|| format!("knob {}", k.name))?;
            (s.label, s.kind) = (format!("{}={v}", k.name), "knob");
            push(&mut plan, s);
        }
    }
    for (a, b) in GRIDS {
        let values = |name: &str| sweeps.iter().find(|(k, _)| k.name == name).map(|(_, v)| v.clone());
        let (Some(va), Some(vb)) = (values(a), values(b)) else { continue };
        for x in &va {
            for y in &vb {
                let mut s = base.clone();
                set(&mut s, &format!("{a}={x}"))?;
                set(&mut s, &format!("{b}={y}"))?;
                (s.label, s.kind) = (format!("{a}={x} {b}={y}"), "grid");
                push(&mut plan, s);
            }
        }
    }
    for (name, assignments) in COMBINED {
        let mut s = base.clone();
        for a in *assignments {
            if (knob(a.split('=').next().unwrap_or(""))?.applies)(scene) {
                set(&mut s, a)?;
            }
        }
        (s.label, s.kind) = (name.to_string(), "combined");
        push(&mut plan, s);
    }
    Ok(plan)
}

/// The target errors `render --target-flip` tries on its pilot, cheapest first.
pub const TARGET_ERRORS: &[f32] = &[0.4, 0.2, 0.1, 0.05, 0.025, 0.01, 0.005, 0.002, 0.001, 0.0005];

/// What `render --target-flip` chose, and what it measured on the pilot to choose it.
#[derive(Clone, Debug)]
pub struct TargetChoice {
    pub target_error: f32,
    pub met: bool,                   // the pilot's FLIP at the chosen error is at most the target
    pub pilot: (u32, u32),           // the pilot's width and height
    pub reference_spp: u32,          // the pilot's uniform reference
    pub tried: Vec<(f32, f64, f64)>, // (target error, FLIP mean, mean spp), in the order tried
}

impl std::fmt::Display for TargetChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        let &(_, flip, spp) = self.tried.last().expect("one pilot at least");
        write!(
            f,
            "{} target error {} (pilot {}x{} against a {}-spp uniform reference: FLIP {:.4}, {:.2} spp mean; tried",
            if self.met { "chose" } else { "not met, took the lowest tried:" },
            self.target_error,
            self.pilot.0,
            self.pilot.1,
            self.reference_spp,
            flip,
            spp
        )?;
        for (e, flip, spp) in &self.tried {
            write!(f, " {e}: {flip:.4} at {spp:.2} spp,")?;
        }
        f.write_str(")")
    }
}

/// `render --target-flip F`: the cheapest (largest) target error of [`TARGET_ERRORS`]
/// whose adaptive render at half the width and height has a FLIP mean of at most `flip`
/// against a uniform reference of the same renderer (2 max_spp, 64 to 256 spp, another
/// seed); the lowest tried when none does (max_spp then limits).
pub fn choose_target_error(renderer: &mut Renderer, options: &RenderOptions, flip: f32) -> Result<TargetChoice> {
    let mut pilot = options.clone();
    pilot.width = (options.width / 2).max(1);
    pilot.height = (options.height / 2).max(1);
    pilot.progress = None;
    pilot.sampling = crate::scene::Sampling::Adaptive;
    let mut reference = pilot.clone();
    reference.sampling = crate::scene::Sampling::Uniform;
    reference.spp = pilot.max_spp.saturating_mul(2).clamp(64, 256);
    reference.seed = pilot.seed.wrapping_add(1);
    let (reference_image, _) = renderer.render(&reference)?;
    let pixels = (pilot.width as u64 * pilot.height as u64) as f64;
    let mut choice = TargetChoice {
        target_error: TARGET_ERRORS[0],
        met: false,
        pilot: (pilot.width, pilot.height),
        reference_spp: reference.spp,
        tried: Vec::new(),
    };
    for &e in TARGET_ERRORS {
        pilot.target_error = e;
        let (image, stats) = renderer.render(&pilot)?;
        let error = compare(&reference_image, &image).flip_mean;
        let spp = stats.samples as f64 / pixels;
        choice.tried.push((e, error, spp));
        choice.target_error = e;
        if error <= flip as f64 {
            choice.met = true;
            break;
        }
        if spp >= pilot.max_spp as f64 {
            break; // every pixel at the most already: a lower error adds nothing
        }
    }
    Ok(choice)
}

/// How far an image is from the reference, on the 8-bit sRGB values a PNG holds.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImageError {
    pub rmse: f64,       // root mean square of the differences, values in [0, 1]
    pub psnr_db: f64,    // 20 log10(1 / rmse); infinite for identical images
    pub flip_mean: f64,  // NVIDIA FLIP (LDR), mean over the pixels
    pub pixels_off: u64, // pixels with a channel off by more than 1/255
}

/// Compare `test` with `reference` (same size) as PNG output would show them.
pub fn compare(reference: &Image, test: &Image) -> ImageError {
    assert_eq!((reference.width, reference.height), (test.width, test.height), "images differ in size");
    let (a, b) = (crate::output::to_srgb8(reference), crate::output::to_srgb8(test));
    let squares: f64 = a.iter().zip(&b).map(|(&x, &y)| ((x as f64 - y as f64) / 255.0).powi(2)).sum();
    let rmse = (squares / a.len().max(1) as f64).sqrt();
    let pixels_off = a
        .chunks_exact(3)
        .zip(b.chunks_exact(3))
        .filter(|(p, q)| p.iter().zip(*q).any(|(&x, &y)| x.abs_diff(y) > 1))
        .count() as u64;
    let flip = nv_flip::flip(
        nv_flip::FlipImageRgb8::with_data(reference.width, reference.height, &a),
        nv_flip::FlipImageRgb8::with_data(test.width, test.height, &b),
        nv_flip::DEFAULT_PIXELS_PER_DEGREE,
    );
    let flip_mean = nv_flip::FlipPool::from_image(&flip).mean() as f64;
    ImageError { rmse, psnr_db: 20.0 * (1.0 / rmse).log10(), flip_mean, pixels_off }
}

/// One measured setting.
#[derive(Clone, Debug)]
pub struct Measurement {
    pub setting: Setting,
    pub bvh_ms: f64,     // BVH build of the setting's renderer
    pub compile_ms: f64, // WGSL composition, naga (or the SPIR-V cache) and pipeline creation
    pub jit_ms: f64,     // a 16x16 warm-up render: the driver's compile at first dispatch
    pub trace_ms: f64,   // wall time of the render (median of the reps), after the warm-up
    pub rays: u64,       // camera, secondary and shadow rays traced
    pub gpu_bytes: u64,  // scene buffers and ray queues
    pub error: ImageError,
    pub pareto: bool, // no other setting is at once as fast and as accurate (FLIP mean)
}

impl Measurement {
    /// The cost of the setting for a run whose driver cache is warm: BVH, compile, trace.
    pub fn total_ms(&self) -> f64 {
        self.bvh_ms + self.compile_ms + self.trace_ms
    }

    pub fn mrays_per_second(&self) -> f64 {
        self.rays as f64 / (self.trace_ms * 1e3).max(1e-9)
    }
}

/// Mark the settings no other beats on both time and FLIP mean. The reference itself
/// (error 0 by definition) takes no part; its noise floor (another seed) does.
pub fn mark_pareto(rows: &mut [Measurement]) {
    let points: Vec<Option<(f64, f64)>> =
        rows.iter().map(|m| (m.setting.kind != "reference").then(|| (m.total_ms(), m.error.flip_mean))).collect();
    for (i, m) in rows.iter_mut().enumerate() {
        m.pareto = points[i].is_some_and(|(t, e)| {
            !points
                .iter()
                .enumerate()
                .any(|(j, p)| p.is_some_and(|(tj, ej)| j != i && tj <= t && ej <= e && (tj < t || ej < e)))
        });
    }
}

/// Render every setting of the plan, the reference first. Settings that share a renderer
/// (same shaders and BVH) are rendered one after another with it.
pub fn measure(
    ctx: &Context,
    scene: &Scene,
    plan: &[Setting],
    reps: usize,
    quiet: bool,
) -> Result<(Image, Vec<Measurement>)> {
    ensure!(!plan.is_empty(), "nothing to measure");
    let mut keys: Vec<String> = Vec::new();
    for s in plan {
        if !keys.contains(&s.renderer_key()) {
            keys.push(s.renderer_key());
        }
    }
    let mut reference: Option<Image> = None;
    let mut rows: Vec<Option<Measurement>> = vec![None; plan.len()];
    let mut done = 0;
    for key in &keys {
        let members: Vec<usize> = (0..plan.len()).filter(|&i| plan[i].renderer_key() == *key).collect();
        let first = &plan[members[0]];
        let mut scene = scene.clone();
        scene.settings = first.scene.clone();
        let mut renderer = Renderer::new(ctx, &scene, first.options.preset)?;
        // The driver compiles each kernel at its first dispatch (lavapipe): a tiny render.
        let mut warm = first.options.clone();
        (warm.width, warm.height, warm.spp) = (16, 16, 1);
        let start = Instant::now();
        let (_, built) = renderer.render(&warm)?;
        let jit_ms = start.elapsed().as_secs_f64() * 1e3;
        for i in members {
            let s = &plan[i];
            let mut times = Vec::new();
            let mut last = None;
            // The reference and its noise floor, by far the longest renders, once each.
            let reps = if matches!(s.kind, "reference" | "noise floor") { 1 } else { reps.max(1) };
            for _ in 0..reps {
                let start = Instant::now();
                let (image, stats) = renderer.render(&s.options)?;
                times.push(start.elapsed().as_secs_f64() * 1e3);
                last = Some((image, stats));
            }
            let (image, stats) = last.expect("one rep at least");
            times.sort_by(f64::total_cmp);
            if reference.is_none() {
                ensure!(s.kind == "reference", "the plan must start with the reference");
                reference = Some(image.clone());
            }
            let error = compare(reference.as_ref().expect("reference rendered first"), &image);
            let m = Measurement {
                setting: s.clone(),
                bvh_ms: built.bvh_build.as_secs_f64() * 1e3,
                compile_ms: built.compile.total().as_secs_f64() * 1e3,
                jit_ms,
                trace_ms: times[times.len() / 2],
                rays: stats.rays,
                gpu_bytes: stats.scene_bytes + stats.working_bytes,
                error,
                pareto: false,
            };
            done += 1;
            if !quiet {
                eprintln!(
                    "[{done}/{}] {}: {:.0} ms, FLIP {:.4}, RMSE {:.4}",
                    plan.len(),
                    s.label,
                    m.total_ms(),
                    m.error.flip_mean,
                    m.error.rmse
                );
            }
            rows[i] = Some(m);
        }
    }
    let mut rows: Vec<Measurement> = rows.into_iter().map(|m| m.expect("every setting measured")).collect();
    mark_pareto(&mut rows);
    Ok((reference.expect("reference rendered"), rows))
}

/// The CSV: one row per setting, one column per knob and per figure.
pub fn csv(rows: &[Measurement]) -> String {
    let mut out = String::from("label,kind");
    for k in KNOBS {
        let _ = write!(out, ",{}", k.name);
    }
    out.push_str(",bvh_ms,compile_ms,jit_ms,trace_ms,total_ms,rays,mrays_per_s,gpu_bytes,rmse,psnr_db,flip_mean,pixels_off,pareto\n");
    for m in rows {
        let _ = write!(out, "\"{}\",{}", m.setting.label, m.setting.kind);
        for k in KNOBS {
            let _ = write!(out, ",{}", (k.current)(&m.setting));
        }
        let e = &m.error;
        let _ = writeln!(
            out,
            ",{:.3},{:.3},{:.3},{:.3},{:.3},{},{:.3},{},{:.6},{:.3},{:.6},{},{}",
            m.bvh_ms,
            m.compile_ms,
            m.jit_ms,
            m.trace_ms,
            m.total_ms(),
            m.rays,
            m.mrays_per_second(),
            m.gpu_bytes,
            e.rmse,
            e.psnr_db,
            e.flip_mean,
            e.pixels_off,
            m.pareto
        );
    }
    out
}

/// The Markdown table, in sweep order.
pub fn markdown(rows: &[Measurement], pixels: u64) -> String {
    let mut out = String::from(
        "| setting | total ms | BVH ms | compile ms | trace ms | Mrays/s | GPU MiB | RMSE | PSNR dB | FLIP mean | pixels off > 1/255 | Pareto |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for m in rows {
        let e = &m.error;
        let _ = writeln!(
            out,
            "| {} | {:.0} | {:.1} | {:.1} | {:.0} | {:.2} | {:.1} | {:.4} | {:.1} | {:.4} | {} ({:.1}%) | {} |",
            m.setting.label,
            m.total_ms(),
            m.bvh_ms,
            m.compile_ms,
            m.trace_ms,
            m.mrays_per_second(),
            m.gpu_bytes as f64 / 1048576.0,
            e.rmse,
            e.psnr_db,
            e.flip_mean,
            e.pixels_off,
            100.0 * e.pixels_off as f64 / pixels.max(1) as f64,
            if m.pareto { "**yes**" } else { "" }
        );
    }
    out
}

/// The plot: FLIP mean against total time (both log scale), each point labelled, the
/// Pareto front joined and drawn in red. The reference itself is not a point (its error is
/// 0 by definition); its noise floor is. PNG bytes.
pub fn plot(rows: &[Measurement], title: &str) -> Result<Vec<u8>> {
    plot_with(rows, title, None)
}

/// `plot`, with the robustness panel (super::robustness) to its right when given.
pub fn plot_with(
    rows: &[Measurement],
    title: &str,
    robustness: Option<&[super::robustness::Point]>,
) -> Result<Vec<u8>> {
    use plotters::prelude::*;
    register_font();
    let (w, h) = (if robustness.is_some() { 2400u32 } else { 1200u32 }, 800u32);
    let mut buffer = vec![0u8; (w * h * 3) as usize];
    let points: Vec<(f64, f64, &Measurement)> = rows
        .iter()
        .filter(|m| m.setting.kind != "reference")
        .map(|m| (m.total_ms().max(1e-3) / 1e3, m.error.flip_mean.max(1e-6), m))
        .collect();
    ensure!(!points.is_empty(), "nothing to plot");
    let (xlo, xhi) = points.iter().fold((f64::INFINITY, 0f64), |(lo, hi), p| (lo.min(p.0), hi.max(p.0)));
    let (ylo, yhi) = points.iter().fold((f64::INFINITY, 0f64), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
    let err = |e: &dyn std::fmt::Display| anyhow!("drawing the plot: {e}");
    let tick = |v: &f64| {
        if *v >= 0.1 {
            format!("{v:.1}")
        } else if *v >= 0.01 {
            format!("{v:.2}")
        } else {
            format!("{v:.0e}")
        }
    };
    {
        let whole = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        whole.fill(&WHITE).map_err(|e| err(&e))?;
        let (root, right) = whole.split_horizontally(1200);
        if let Some(points) = robustness {
            super::robustness::draw(&right, points, "wrong answers at the extremes against time")?;
        }
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 22))
            .margin(20)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d((xlo / 1.5..xhi * 3.0).log_scale(), (ylo / 1.5..yhi * 1.5).log_scale())
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("time, s (BVH build + compile + trace)")
            .y_desc("FLIP mean against the reference")
            .x_label_formatter(&tick)
            .y_label_formatter(&tick)
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .draw()
            .map_err(|e| err(&e))?;
        let mut front: Vec<(f64, f64)> = points.iter().filter(|p| p.2.pareto).map(|p| (p.0, p.1)).collect();
        front.sort_by(|a, b| a.0.total_cmp(&b.0));
        chart
            .draw_series(LineSeries::new(front, RED.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label("Pareto front")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
        let font = ("sans-serif", 13).into_font();
        // Each label goes to the first of four places beside its point that overlaps no
        // label placed before it (Pareto points first), else to the first place.
        let mut order: Vec<usize> = (0..points.len()).collect();
        order.sort_by_key(|&i| !points[i].2.pareto);
        let mut placed: Vec<(i32, i32, i32, i32)> = Vec::new();
        let mut offsets = vec![(7, -6); points.len()];
        for i in order {
            let (x, y, m) = points[i];
            let (px, py) = chart.backend_coord(&(x, y));
            let (tw, th) = font.box_size(&m.setting.label).map_err(|e| err(&e))?;
            let (tw, th) = (tw as i32, th as i32);
            let candidates = [
                (7, -th - 2),
                (7, 4),
                (-tw - 7, -th - 2),
                (-tw - 7, 4),
                (7, -2 * th - 4),
                (7, th + 6),
                (-tw / 2, -2 * th - 4),
                (-tw / 2, th + 6),
            ];
            let overlaps = |&(dx, dy): &(i32, i32)| {
                let r = (px + dx, py + dy, px + dx + tw, py + dy + th);
                placed.iter().any(|q| r.0 < q.2 && q.0 < r.2 && r.1 < q.3 && q.1 < r.3)
            };
            let pick = candidates.iter().copied().find(|c| !overlaps(c)).unwrap_or(candidates[0]);
            placed.push((px + pick.0, py + pick.1, px + pick.0 + tw, py + pick.1 + th));
            offsets[i] = pick;
        }
        chart
            .draw_series(points.iter().zip(&offsets).map(|(&(x, y, m), &offset)| {
                let style = if m.pareto { RED.filled() } else { BLUE.mix(0.8).filled() };
                EmptyElement::at((x, y))
                    + Circle::new((0, 0), if m.pareto { 5 } else { 4 }, style)
                    + Text::new(m.setting.label.clone(), offset, font.clone())
            }))
            .map_err(|e| err(&e))?;
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .label_font(("sans-serif", 15))
            .draw()
            .map_err(|e| err(&e))?;
        whole.present().map_err(|e| err(&e))?;
    }
    encode_plot(w, h, buffer)
}

/// What a sweep wrote.
pub struct Report {
    pub rows: Vec<Measurement>,
    pub csv: PathBuf,
    pub markdown: PathBuf,
    pub plot: PathBuf,
}

/// Run a whole sweep on a loaded scene and write its files into `args.out`.
pub fn run_scene(ctx: &Context, scene: &Scene, name: &str, args: &TradeoffArgs) -> Result<Report> {
    let mut args = args.clone();
    if !ctx.info().shader_float64 {
        // No f64 on this device: the reference keeps f32 (and precision is not swept).
        args.references.insert(0, "precision=f32".into());
    }
    if !ctx.info().ray_query {
        // No ray queries on this device: the backend stays compute, and is not swept.
        args.knobs.push("backend=compute".into());
    }
    let args = &args;
    let plan = plan(scene, args)?;
    let (reference, rows) = measure(ctx, scene, &plan, args.reps, args.quiet)?;
    let out = &args.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let write = |file: &str, bytes: &[u8]| -> Result<PathBuf> {
        let path = out.join(file);
        crate::output::write_atomic(&path, bytes).with_context(|| format!("writing {}", path.display()))?;
        Ok(path)
    };
    let r = &plan[0].options;
    let pixels = (r.width * r.height) as u64;
    let heading = format!(
        "{name}, {}x{}, on {}; reference: {}\n\n",
        r.width,
        r.height,
        ctx.info().name,
        KNOBS.iter().map(|k| format!("{}={}", k.name, (k.current)(&plan[0]))).collect::<Vec<_>>().join(" ")
    );
    let csv_path = write("tradeoff.csv", csv(&rows).as_bytes())?;
    let robustness = args.robustness.then(|| super::robustness::measure(ctx, args.quiet)).transpose()?;
    let mut md = heading + &markdown(&rows, pixels);
    if let Some(points) = &robustness {
        md.push_str(
            "\n\nThe extremes suite (docs/robustness.md) in every precision, ray-origin and triangle-test setting:\n\n",
        );
        md.push_str(&super::robustness::markdown(points));
    }
    let md_path = write("tradeoff.md", md.as_bytes())?;
    let title = format!("{name}: error against time, {}x{}", r.width, r.height);
    let plot_path = write("tradeoff.png", &plot_with(&rows, &title, robustness.as_deref())?)?;
    crate::output::save(&reference, &out.join("reference.png"))?;
    Ok(Report { rows, csv: csv_path, markdown: md_path, plot: plot_path })
}

/// The device; with `scene`, lavapipe's lanes as `render` would choose them for it.
fn context(device: &Option<DeviceChoice>, scene: Option<&crate::scene::Scene>) -> Result<Context> {
    let cpu_lanes = scene.map(crate::render::cpu_lanes);
    let options = ContextOptions {
        device: device.clone().unwrap_or_default(),
        validation: None,
        cpu_lanes,
        ..Default::default()
    };
    Context::new(&options).context("starting Vulkan")
}

/// `raywave tradeoff SCENE`.
pub fn run(args: &TradeoffArgs) -> Result<()> {
    ensure!(args.reps >= 1, "--reps must be at least 1");
    let scene = crate::scene::load_scene(&args.scene)?;
    let ctx = context(&args.device, Some(&scene))?;
    let name = args.scene.file_stem().map_or_else(|| "scene".into(), |s| s.to_string_lossy().into_owned());
    let report = run_scene(&ctx, &scene, &name, args)?;
    print!("{}", std::fs::read_to_string(&report.markdown)?);
    println!();
    println!("wrote {}, {} and {}", report.csv.display(), report.markdown.display(), report.plot.display());
    Ok(())
}

/// Arguments of `raywave bench tradeoff`.
#[derive(clap::Args, Debug)]
pub struct FolderArgs {
    /// Folder of scene files: every `*.toml` in it is swept.
    #[arg(long, default_value = "scenes")]
    pub scenes: PathBuf,
    /// The small sweep of `raywave tradeoff --quick` for each scene.
    #[arg(long)]
    pub quick: bool,
    /// Folder for one subfolder of results per scene and summary.md.
    #[arg(short, long, default_value = "bench-out/tradeoff")]
    pub out: PathBuf,
    /// Timed renders per setting (the median is reported).
    #[arg(long, default_value_t = 1)]
    pub reps: usize,
    /// Device index or part of its name (see `raywave devices`).
    #[arg(long)]
    pub device: Option<DeviceChoice>,
    /// No progress lines on stderr.
    #[arg(short, long)]
    pub quiet: bool,
}

/// `raywave bench tradeoff`.
pub fn bench(args: &FolderArgs) -> Result<()> {
    ensure!(args.reps >= 1, "--reps must be at least 1");
    let sweep = TradeoffArgs {
        scene: PathBuf::new(),
        quick: args.quick,
        out: args.out.clone(),
        width: None,
        height: None,
        knobs: Vec::new(),
        references: Vec::new(),
        reps: args.reps,
        device: args.device.clone(),
        quiet: args.quiet,
        robustness: false,
    };
    run_folder(&args.scenes, &sweep)
}

/// The sweep over every scene of a folder, each into its own subfolder of `args.out`, and
/// a summary of the Pareto fronts.
pub fn run_folder(scenes: &Path, args: &TradeoffArgs) -> Result<()> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(scenes)
        .with_context(|| format!("reading {}", scenes.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!("no .toml scene in {}", scenes.display());
    }
    let ctx = context(&args.device, None)?;
    let mut summary = String::from(
        "| scene | settings | reference ms | scene settings: ms, FLIP | Pareto front (fastest first) |\n|---|---|---|---|---|\n",
    );
    for file in &files {
        let name = file.file_stem().map_or_else(|| "scene".into(), |s| s.to_string_lossy().into_owned());
        let scene = crate::scene::load_scene(file)?;
        let mut a = args.clone();
        (a.out, a.scene) = (args.out.join(&name), file.clone());
        if !args.quiet {
            eprintln!("{}", file.display());
        }
        let report = run_scene(&ctx, &scene, &name, &a)?;
        let mut front: Vec<&Measurement> = report.rows.iter().filter(|m| m.pareto).collect();
        front.sort_by(|a, b| a.total_ms().total_cmp(&b.total_ms()));
        let find = |kind: &str| report.rows.iter().find(|m| m.setting.kind == kind).expect("in every plan");
        let (reference, default) = (find("reference"), find("default"));
        let _ = writeln!(
            summary,
            "| {name} | {} | {:.0} | {:.0}, {:.4} | {} |",
            report.rows.len(),
            reference.total_ms(),
            default.total_ms(),
            default.error.flip_mean,
            front.iter().map(|m| m.setting.label.as_str()).collect::<Vec<_>>().join("; ")
        );
    }
    std::fs::create_dir_all(&args.out)?;
    crate::output::write_atomic(&args.out.join("summary.md"), summary.as_bytes())?;
    print!("{summary}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bvh::BvhPreset;
    use crate::scene::TriangleTest;

    fn row(label: &str, total_ms: f64, flip: f64) -> Measurement {
        let scene = crate::scene::default_scene();
        Measurement {
            setting: Setting {
                label: label.into(),
                kind: "knob",
                scene: scene.settings.clone(),
                options: RenderOptions::from_scene(&scene),
            },
            bvh_ms: 0.0,
            compile_ms: 0.0,
            jit_ms: 0.0,
            trace_ms: total_ms,
            rays: 1,
            gpu_bytes: 0,
            error: ImageError { flip_mean: flip, ..Default::default() },
            pareto: false,
        }
    }

    #[test]
    fn pareto_front_keeps_only_undominated_points() {
        let mut rows =
            vec![row("a", 1.0, 0.5), row("b", 2.0, 0.2), row("c", 3.0, 0.3), row("d", 2.0, 0.2), row("e", 9.0, 0.01)];
        rows.push(row("ref", 10.0, 0.0));
        rows[5].setting.kind = "reference";
        mark_pareto(&mut rows);
        let front: Vec<_> = rows.iter().filter(|m| m.pareto).map(|m| m.setting.label.as_str()).collect();
        // c is beaten by b (faster and better); b and d tie and both stay; the reference
        // (error 0 by definition) neither joins nor beats anyone.
        assert_eq!(front, ["a", "b", "d", "e"]);
    }

    fn args(quick: bool) -> TradeoffArgs {
        TradeoffArgs {
            scene: "x.toml".into(),
            quick,
            out: "out".into(),
            width: None,
            height: None,
            knobs: vec![],
            references: vec![],
            reps: 1,
            device: None,
            quiet: true,
            robustness: false,
        }
    }

    #[test]
    fn plan_starts_with_the_reference_and_has_no_duplicates() {
        // The default scene's mesh, with a mirror, makes every knob apply.
        let mut scene = crate::scene::default_scene();
        scene.materials[0].mirror = glam::Vec3::splat(0.5);
        assert!(KNOBS.iter().all(|k| (k.applies)(&scene)));
        let plan = plan(&scene, &args(false)).unwrap();
        assert_eq!(plan[0].kind, "reference");
        assert_eq!(plan[0].options.spp, 256);
        assert_eq!(plan[0].options.preset, BvhPreset::VerySlowBuild);
        assert_eq!(plan[1].kind, "noise floor");
        assert_ne!(plan[0].options.seed, plan[1].options.seed);
        let sigs: Vec<String> = plan.iter().map(Setting::signature).collect();
        for (i, s) in sigs.iter().enumerate() {
            assert!(!sigs[..i].contains(s), "{} repeats an earlier setting", plan[i].label);
        }
        // Every knob that applies is swept; the grid crosses spp and depth.
        for k in KNOBS.iter().filter(|k| (k.applies)(&scene)) {
            assert!(plan.iter().any(|s| s.label.starts_with(&format!("{}=", k.name))), "{} not swept", k.name);
        }
        assert!(plan.iter().any(|s| s.label == "spp=16 max_depth=2"));
        // The Moller-Trumbore setting differs from the base only in the scene settings.
        let mt = plan.iter().find(|s| s.label == "triangle_test=moller-trumbore").unwrap();
        assert_eq!(mt.scene.triangle_test, TriangleTest::MollerTrumbore);
        assert_ne!(mt.renderer_key(), plan[2].renderer_key());
        let rq = plan.iter().find(|s| s.label == "backend=ray-query").unwrap();
        assert_eq!(rq.scene.backend, crate::scene::Backend::RayQuery);
        assert_ne!(rq.renderer_key(), plan[2].renderer_key(), "a backend is a new renderer");
        let cw = plan.iter().find(|s| s.label == "bvh_layout=cwbvh").unwrap();
        assert_eq!(cw.scene.bvh_layout, crate::scene::BvhLayout::Cwbvh);
        assert_ne!(cw.renderer_key(), plan[2].renderer_key(), "a layout is a new renderer");
        let spp = plan.iter().find(|s| s.label == "spp=4").unwrap();
        assert_eq!(spp.renderer_key(), plan[2].renderer_key(), "spp needs no new renderer");
    }

    #[test]
    fn knob_overrides_and_bad_values() {
        let scene = crate::scene::default_scene();
        let mut a = args(true);
        a.knobs = vec!["spp=2,3".into()];
        a.references = vec!["spp=32".into()];
        let plan = plan(&scene, &a).unwrap();
        assert_eq!(plan[0].options.spp, 32);
        assert!(plan.iter().any(|s| s.label == "spp=3") && !plan.iter().any(|s| s.label == "spp=4"));
        assert_eq!(plan[0].options.width, scene.camera.width / 4);
        for bad in ["spp=0", "bvh=slowest", "colour=1", "spp"] {
            a.knobs = vec![bad.into()];
            assert!(super::plan(&scene, &a).is_err(), "{bad} accepted");
        }
    }

    #[test]
    fn identical_images_have_no_error_and_a_changed_pixel_counts() {
        let image = Image { width: 8, height: 8, pixels: vec![[0.5, 0.25, 0.125]; 64] };
        let e = compare(&image, &image);
        assert_eq!((e.rmse, e.pixels_off, e.flip_mean), (0.0, 0, 0.0));
        assert!(e.psnr_db.is_infinite());
        let mut other = image.clone();
        other.pixels[9] = [1.0, 0.25, 0.125];
        let e = compare(&image, &other);
        assert_eq!(e.pixels_off, 1);
        assert!(e.rmse > 0.0 && e.flip_mean > 0.0 && e.psnr_db.is_finite());
    }

    #[test]
    fn plot_draws_text_with_the_embedded_font() {
        let mut rows = vec![row("spp=1", 10.0, 0.3), row("spp=4", 40.0, 0.1), row("reference", 900.0, 0.01)];
        mark_pareto(&mut rows);
        let png = plot(&rows, "test").unwrap();
        let img = image::load_from_memory(&png).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (1200, 800));
        // Red Pareto points and dark text are drawn on the white background.
        assert!(img.pixels().any(|p| p.0 == [255, 0, 0]));
        assert!(img.pixels().filter(|p| p.0[0] < 60 && p.0[1] < 60 && p.0[2] < 60).count() > 500);
    }
}
