//! The accuracy trade on the robustness axis: for each precision, ray-origin strategy and
//! triangle test, the device time of tracing every family of the extremes suite
//! (`super::extremes`, default counts, mirror rays spawned from families 1, 2, 4 and 5)
//! against the wrong answers it gives there (every column of the suite's table: wrong
//! hit or miss, t outside tolerance, wrong object, normal off, NaN, self-hits, scale
//! differences; rays the reference proves ambiguous excused). `raywave bench robustness`
//! prints the table and writes its Pareto panel; `raywave tradeoff --robustness` draws the
//! panel beside the image-error one.

use super::extremes::{score_with, Knobs, Mode, Suite};
use super::workloads::{encode_plot, print_table, register_font, DeviceArgs};
use crate::gpu::Context;
use crate::scene::{RayOrigin, TriangleTest, DEFAULT_RAY_EPSILON};
use anyhow::{anyhow, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::PathBuf;

/// One setting's figures over the whole suite.
#[derive(Clone, Debug)]
pub struct Point {
    pub label: String,
    pub seconds: f64,
    pub rays: usize,
    pub wrong: usize,
    pub self_hits: usize,
    pub nan: usize,
    pub refused: usize, // families the setting could not trace
    pub pareto: bool,   // no other setting is at once as fast and gives no more wrong answers
}

/// Every family in every setting: f32 and (where the device has shaderFloat64) f64, by
/// error-bound and epsilon ray origins, by the watertight and the Moller-Trumbore test.
pub fn measure(ctx: &Context, quiet: bool) -> Result<Vec<Point>> {
    let families = Suite::new(false, true).all();
    let mut modes = vec![Mode::F32];
    if ctx.info().shader_float64 {
        modes.push(Mode::F64);
    }
    let mut points = Vec::new();
    for &mode in &modes {
        for ray_origin in [RayOrigin::ErrorBounds, RayOrigin::Epsilon(DEFAULT_RAY_EPSILON)] {
            for triangle_test in [TriangleTest::Watertight, TriangleTest::MollerTrumbore] {
                let knobs = Knobs { ray_origin, triangle_test };
                let label = format!(
                    "{} {} {}",
                    if mode == Mode::F64 { "f64" } else { "f32" },
                    match ray_origin {
                        RayOrigin::ErrorBounds => "error-bounds".to_string(),
                        RayOrigin::Epsilon(e) => format!("epsilon={e}"),
                    },
                    triangle_test
                );
                if !quiet {
                    eprintln!("robustness: {label} ({} families)", families.len());
                }
                let mut p =
                    Point { label, seconds: 0.0, rays: 0, wrong: 0, self_hits: 0, nan: 0, refused: 0, pareto: false };
                for fam in &families {
                    let s = score_with(ctx, fam, mode, &knobs);
                    p.seconds += s.seconds;
                    p.rays += s.rays + s.spawned;
                    p.wrong += s.failures();
                    p.self_hits += s.self_hits.unwrap_or(0);
                    p.nan += s.nan;
                    p.refused += s.refused.is_some() as usize;
                }
                points.push(p);
            }
        }
    }
    mark_pareto(&mut points);
    Ok(points)
}

fn mark_pareto(points: &mut [Point]) {
    let at: Vec<(f64, usize)> = points.iter().map(|p| (p.seconds, p.wrong)).collect();
    for (i, p) in points.iter_mut().enumerate() {
        let (t, w) = at[i];
        p.pareto = !at.iter().enumerate().any(|(j, &(tj, wj))| j != i && tj <= t && wj <= w && (tj < t || wj < w));
    }
}

/// The table (markdown).
pub fn markdown(points: &[Point]) -> String {
    let mut out = String::from(
        "| setting | rays (with spawned) | device ms | wrong answers | of them self-hits | NaN | families refused | Pareto |\n|---|---|---|---|---|---|---|---|\n",
    );
    for p in points {
        out.push_str(&format!(
            "| {} | {} | {:.1} | {} | {} | {} | {} | {} |\n",
            p.label,
            p.rays,
            p.seconds * 1e3,
            p.wrong,
            p.self_hits,
            p.nan,
            p.refused,
            if p.pareto { "yes" } else { "" }
        ));
    }
    out
}

/// Draws the panel: device time against wrong answers (+1, log scales), the Pareto front.
pub fn draw<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, points: &[Point], title: &str) -> Result<()> {
    let err = |e: &dyn std::fmt::Display| anyhow!("drawing the robustness panel: {e}");
    let xy: Vec<(f64, f64)> = points.iter().map(|p| (p.seconds.max(1e-6), p.wrong as f64 + 1.0)).collect();
    let (xlo, xhi) = xy.iter().fold((f64::INFINITY, 0f64), |(lo, hi), p| (lo.min(p.0), hi.max(p.0)));
    let yhi = xy.iter().fold(1f64, |hi, p| hi.max(p.1));
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 22))
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d((xlo / 1.3..xhi * 1.6).log_scale(), (0.8..yhi * 2.0).log_scale())
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("device time, s (every family's rays and spawned rays)")
        .y_desc("wrong answers + 1 on the extremes suite")
        .x_label_formatter(&|v| format!("{v:.2}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .draw()
        .map_err(|e| err(&e))?;
    let mut front: Vec<(f64, f64)> = xy.iter().zip(points).filter(|(_, p)| p.pareto).map(|(&q, _)| q).collect();
    front.sort_by(|a, b| a.0.total_cmp(&b.0));
    chart.draw_series(LineSeries::new(front, RED.stroke_width(2))).map_err(|e| err(&e))?;
    let font = ("sans-serif", 13).into_font();
    chart
        .draw_series(xy.iter().zip(points).enumerate().map(|(i, (&(x, y), p))| {
            let style = if p.pareto { RED.filled() } else { BLUE.mix(0.8).filled() };
            // Alternate the labels above and below their points: settings often share a time.
            let offset = if i % 2 == 0 { (7, -16) } else { (7, 4) };
            EmptyElement::at((x, y))
                + Circle::new((0, 0), if p.pareto { 5 } else { 4 }, style)
                + Text::new(p.label.clone(), offset, font.clone())
        }))
        .map_err(|e| err(&e))?;
    Ok(())
}

/// The panel alone as a PNG.
pub fn plot(points: &[Point], title: &str) -> Result<Vec<u8>> {
    register_font();
    let (w, h) = (1200u32, 800u32);
    let mut buffer = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("drawing the robustness panel: {e}"))?;
        draw(&root, points, title)?;
        root.present().map_err(|e| anyhow!("drawing the robustness panel: {e}"))?;
    }
    encode_plot(w, h, buffer)
}

/// Arguments of `raywave bench robustness`.
#[derive(clap::Args, Debug)]
pub(crate) struct RobustnessArgs {
    /// Folder for robustness.md and robustness.png.
    #[arg(short, long, default_value = "bench-out/robustness")]
    out: PathBuf,
    /// No progress lines on stderr.
    #[arg(short, long)]
    quiet: bool,
    #[command(flatten)]
    gpu: DeviceArgs,
}

/// `raywave bench robustness`.
pub(crate) fn run(args: &RobustnessArgs) -> Result<()> {
    let ctx = args.gpu.context()?;
    let points = measure(&ctx, args.quiet)?;
    let rows: Vec<Vec<String>> = points
        .iter()
        .map(|p| {
            vec![
                p.label.clone(),
                p.rays.to_string(),
                format!("{:.1}", p.seconds * 1e3),
                p.wrong.to_string(),
                p.self_hits.to_string(),
                p.nan.to_string(),
                p.refused.to_string(),
                if p.pareto { "yes".into() } else { String::new() },
            ]
        })
        .collect();
    println!("The extremes suite (default counts) in every setting, on {}", ctx.info().name);
    print_table(
        &["setting", "rays (with spawned)", "device ms", "wrong answers", "self-hits", "NaN", "refused", "Pareto"],
        &rows,
    );
    std::fs::create_dir_all(&args.out)?;
    let title = format!("wrong answers at the extremes against time, {}", ctx.info().name);
    crate::output::write_atomic(&args.out.join("robustness.md"), markdown(&points).as_bytes())?;
    crate::output::write_atomic(&args.out.join("robustness.png"), &plot(&points, &title)?)?;
    println!("wrote {} and {}", args.out.join("robustness.md").display(), args.out.join("robustness.png").display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(label: &str, seconds: f64, wrong: usize) -> Point {
        Point { label: label.into(), seconds, rays: 10, wrong, self_hits: 0, nan: 0, refused: 0, pareto: false }
    }

    #[test]
    fn the_front_holds_the_settings_nothing_beats_on_both_axes() {
        let mut points = vec![point("fast, wrong", 1.0, 9), point("slow, right", 3.0, 0), point("dominated", 4.0, 9)];
        points.push(point("both better than dominated", 2.0, 5));
        mark_pareto(&mut points);
        let front: Vec<bool> = points.iter().map(|p| p.pareto).collect();
        assert_eq!(front, [true, true, false, true]);
        let md = markdown(&points);
        assert!(md.contains("| slow, right | 10 | 3000.0 | 0 | 0 | 0 | 0 | yes |"), "{md}");
        let png = plot(&points, "test").unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
}
