//! `raywave bench adaptive`: adaptive against uniform sampling on every scene of a folder,
//! at equal FLIP. Per scene, one renderer renders a uniform reference (another seed), then
//! uniform settings and adaptive settings, the runs of all settings alternated `reps`
//! times (the median time is reported); the figure is the time of the cheapest adaptive
//! setting whose FLIP mean is at most that of uniform `--equal-spp` (16) against that
//! uniform render's time.

use super::tradeoff::compare;
use crate::gpu::{Context, ContextOptions, DeviceChoice};
use crate::render::{RenderOptions, Renderer};
use crate::scene::Sampling;
use anyhow::{anyhow, Context as _, Result};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args, Debug)]
pub struct AdaptiveArgs {
    /// Folder of scenes (every .toml in it).
    #[arg(long, default_value = "scenes")]
    pub scenes: PathBuf,
    /// Divide each scene's image size by this (2: 320x240 for 640x480).
    #[arg(long, default_value_t = 2)]
    pub divide: u32,
    /// Alternated timed runs of every setting (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub reps: usize,
    /// Samples per pixel of the uniform reference.
    #[arg(long, default_value_t = 64)]
    pub reference_spp: u32,
    /// Uniform settings (spp).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16")]
    pub uniform: Vec<u32>,
    /// Adaptive settings: TARGET_ERROR/MAX_SPP/FIRST_SPP each.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "0.05/16/1,0.01/16/1,0.002/16/1,0.0005/16/1,0.002/16/2,0.0005/16/2"
    )]
    pub adaptive: Vec<String>,
    /// The uniform spp whose FLIP the adaptive settings must match.
    #[arg(long, default_value_t = 16)]
    pub equal_spp: u32,
    /// Only scenes whose file name contains this.
    #[arg(long)]
    pub only: Option<String>,
    /// Where adaptive.md and adaptive.csv go.
    #[arg(short, long, default_value = "bench-out/adaptive")]
    pub out: PathBuf,
    #[arg(long)]
    pub device: Option<DeviceChoice>,
}

struct Row {
    label: String,
    options: RenderOptions,
    times: Vec<f64>,
    flip: f64,
    mean_spp: f64,
}

impl Row {
    fn median_ms(&self) -> f64 {
        let mut t = self.times.clone();
        t.sort_by(f64::total_cmp);
        t[t.len() / 2]
    }
}

fn adaptive_options(base: &RenderOptions, spec: &str) -> Result<RenderOptions> {
    let parts: Vec<&str> = spec.split('/').collect();
    let [e, max, first] = parts[..] else { return Err(anyhow!("{spec:?} is not TARGET_ERROR/MAX_SPP/FIRST_SPP")) };
    let o = RenderOptions {
        sampling: Sampling::Adaptive,
        target_error: e.parse().with_context(|| format!("target error of {spec:?}"))?,
        max_spp: max.parse().with_context(|| format!("max spp of {spec:?}"))?,
        spp: first.parse().with_context(|| format!("first pass of {spec:?}"))?,
        ..base.clone()
    };
    o.check()?;
    Ok(o)
}

pub fn run(args: &AdaptiveArgs) -> Result<()> {
    let ctx = Context::new(&ContextOptions { device: args.device.clone().unwrap_or_default(), ..Default::default() })
        .context("starting Vulkan")?;
    let mut files: Vec<PathBuf> = std::fs::read_dir(&args.scenes)
        .with_context(|| format!("reading {}", args.scenes.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .filter(|p| args.only.as_ref().is_none_or(|o| p.file_name().is_some_and(|n| n.to_string_lossy().contains(o))))
        .collect();
    files.sort();
    let mut md = format!(
        "Adaptive against uniform sampling on {}, images at 1/{} of each scene's size, {}-spp uniform \
         reference (another seed), median of {} alternated runs (render time: trace and passes, the \
         renderer built once).\n\n",
        ctx.info().name,
        args.divide,
        args.reference_spp,
        args.reps
    );
    let mut summary = format!(
        "| scene | size | uniform {0} spp: ms, FLIP | cheapest adaptive at FLIP <= uniform {0}'s | ms, FLIP, mean spp | time against uniform {0} |\n|---|---|---|---|---|---|\n",
        args.equal_spp
    );
    let mut detail = String::new();
    let mut csv = String::from("scene,setting,ms,flip,mean_spp\n");
    for file in &files {
        let name = file.file_name().unwrap_or_default().to_string_lossy().to_string();
        let scene = crate::scene::load_scene(file)?;
        let mut base = RenderOptions::from_scene(&scene);
        base.width = (scene.camera.width / args.divide).max(1);
        base.height = (scene.camera.height / args.divide).max(1);
        base.sampling = Sampling::Uniform;
        let mut renderer = Renderer::new(&ctx, &scene, base.preset)?;
        // The driver compiles each kernel at its first dispatch: warm both paths up.
        let warm = RenderOptions { width: 16, height: 16, spp: 1, ..base.clone() };
        renderer.render(&warm)?;
        renderer.render(&adaptive_options(&warm, "0.1/2/1")?)?;
        let reference_options =
            RenderOptions { spp: args.reference_spp, seed: base.seed.wrapping_add(1), ..base.clone() };
        let (reference, _) = renderer.render(&reference_options)?;
        let mut rows: Vec<Row> = Vec::new();
        for &spp in &args.uniform {
            let options = RenderOptions { spp, ..base.clone() };
            rows.push(Row { label: format!("uniform {spp}"), options, times: vec![], flip: 0.0, mean_spp: spp as f64 });
        }
        for spec in &args.adaptive {
            let options = adaptive_options(&base, spec)?;
            rows.push(Row { label: format!("adaptive {spec}"), options, times: vec![], flip: 0.0, mean_spp: 0.0 });
        }
        let pixels = (base.width as u64 * base.height as u64) as f64;
        for rep in 0..args.reps.max(1) {
            for row in rows.iter_mut() {
                let start = Instant::now();
                let (image, stats) = renderer.render(&row.options)?;
                row.times.push(start.elapsed().as_secs_f64() * 1e3);
                if rep == 0 {
                    row.flip = compare(&reference, &image).flip_mean;
                    row.mean_spp = stats.samples as f64 / pixels;
                }
            }
        }
        let _ = writeln!(
            detail,
            "\n{name} ({}x{}):\n\n| setting | ms | FLIP | mean spp |\n|---|---|---|---|",
            base.width, base.height
        );
        for r in &rows {
            let _ = writeln!(detail, "| {} | {:.1} | {:.4} | {:.2} |", r.label, r.median_ms(), r.flip, r.mean_spp);
            let _ = writeln!(csv, "{name},{},{:.3},{:.6},{:.4}", r.label, r.median_ms(), r.flip, r.mean_spp);
        }
        let equal = rows.iter().find(|r| r.label == format!("uniform {}", args.equal_spp));
        let best = equal.and_then(|u| {
            rows.iter()
                .filter(|r| r.options.sampling == Sampling::Adaptive && r.flip <= u.flip)
                .min_by(|a, b| a.median_ms().total_cmp(&b.median_ms()))
        });
        let size = format!("{}x{}", base.width, base.height);
        match (equal, best) {
            (Some(u), Some(a)) => {
                let _ = writeln!(
                    summary,
                    "| {name} | {size} | {:.1}, {:.4} | {} | {:.1}, {:.4}, {:.2} | {:.2}x |",
                    u.median_ms(),
                    u.flip,
                    a.label,
                    a.median_ms(),
                    a.flip,
                    a.mean_spp,
                    a.median_ms() / u.median_ms()
                );
            }
            (Some(u), None) => {
                let _ = writeln!(
                    summary,
                    "| {name} | {size} | {:.1}, {:.4} | none reaches it | | |",
                    u.median_ms(),
                    u.flip
                );
            }
            _ => {}
        }
        eprintln!("{name}: done");
    }
    md.push_str(&summary);
    md.push_str("\nEvery setting:\n");
    md.push_str(&detail);
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    std::fs::write(args.out.join("adaptive.md"), &md)?;
    std::fs::write(args.out.join("adaptive.csv"), &csv)?;
    print!("{md}");
    Ok(())
}
