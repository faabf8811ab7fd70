//! `raywave bench precision`: the f32 and f64 ray-primitive tests on the same rays, side
//! by side: throughput of each (repetitions alternate, so both see the same machine
//! load), hit/miss disagreements, and how far apart their hit points lie.

use super::workloads::{make_rays, measure, median, mesh_scene, print_table, uv_sphere, DeviceArgs, RaySet};
use crate::layout::Hit;
use crate::scene::{Plane, Precision, Scene, Sphere, TriangleTest};
use crate::Tracer;
use anyhow::Result;
use glam::Vec3;

#[derive(clap::Args, Debug)]
pub(super) struct PrecisionArgs {
    /// Rays per set, rounded to a square image as in `bench rays`.
    #[arg(long, default_value_t = 250_000)]
    rays: usize,
    /// Timed repetitions of each (scene, ray set, precision), alternating.
    #[arg(long, default_value_t = 5)]
    reps: usize,
    #[command(flatten)]
    gpu: DeviceArgs,
}

/// The scenes compared: a tessellated sphere by each triangle test, world spheres on a
/// plane, and the same spheres moved 10^4 away from the origin (with the rays), where f32
/// loses most digits of the quadratic's coefficients.
fn scenes() -> Vec<(String, Scene)> {
    let (positions, indices) = uv_sphere(100_000);
    let mut out = Vec::new();
    for (name, test) in [
        ("UV sphere, 100k triangles, watertight", TriangleTest::Watertight),
        ("UV sphere, 100k triangles, Moller-Trumbore", TriangleTest::MollerTrumbore),
    ] {
        let mut scene = mesh_scene(positions.clone(), indices.clone());
        scene.settings.triangle_test = test;
        out.push((name.to_string(), scene));
    }
    let mut spheres = mesh_scene(Vec::new(), Vec::new());
    spheres.meshes.clear();
    for i in 0..64 {
        let (x, y) = ((i % 8) as f32 - 3.5, (i / 8) as f32 - 3.5);
        spheres.spheres.push(Sphere { center: Vec3::new(x * 0.25, y * 0.25, 0.0), radius: 0.11, material: 0 });
    }
    spheres.planes.push(Plane {
        point: Vec3::new(0.0, 0.0, -0.2),
        normal: Vec3::new(0.1, 0.2, 1.0).normalize(),
        material: 0,
    });
    out.push(("64 spheres on a plane".to_string(), spheres));
    out
}

/// Hit points of the two modes: (rays where they disagree on hit or miss, distances
/// |p32 - p64| / |p64| over the rays both hit).
fn compare(a: &[Hit], b: &[Hit]) -> (usize, Vec<f64>) {
    let mut disagree = 0;
    let mut rel = Vec::new();
    for (x, y) in a.iter().zip(b) {
        match (x.is_hit(), y.is_hit()) {
            (true, true) => {
                let (p, q) = (Vec3::from(x.point).as_dvec3(), Vec3::from(y.point).as_dvec3());
                rel.push((p - q).length() / q.length().max(f64::MIN_POSITIVE));
            }
            (false, false) => {}
            _ => disagree += 1,
        }
    }
    rel.sort_by(f64::total_cmp);
    (disagree, rel)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

pub(super) fn precision(args: &PrecisionArgs) -> Result<()> {
    let ctx = args.gpu.context()?;
    println!(
        "f32 against f64 ray-primitive tests, {} rays per set, {} alternating reps, on {}",
        args.rays,
        args.reps,
        ctx.info().name
    );
    let side = (args.rays as f64).sqrt().round().max(1.0) as usize;
    let mut rows = Vec::new();
    for (name, scene) in scenes() {
        for (far, set) in [(false, RaySet::Coherent), (false, RaySet::Incoherent), (true, RaySet::Coherent)] {
            let (mut scene, mut rays) = (scene.clone(), make_rays(set, side, 7));
            let mut label = set.name().to_string();
            if far {
                // Everything, rays included, 10^4 away from the origin.
                let shift = Vec3::new(1.0e4, -6.0e3, 3.0e3);
                scene.spheres.iter_mut().for_each(|s| s.center += shift);
                scene.planes.iter_mut().for_each(|p| p.point += shift);
                scene.meshes.iter_mut().for_each(|m| m.positions.iter_mut().for_each(|v| *v += shift));
                rays.iter_mut().for_each(|r| r.origin = (Vec3::from(r.origin) + shift).to_array());
                label = format!("{label}, moved 1e4 away");
            }
            let tracers: Vec<Tracer> = [Precision::F32, Precision::F64]
                .into_iter()
                .map(|p| {
                    scene.settings.precision = p;
                    Tracer::new(&ctx, &scene, args.gpu.bvh)
                })
                .collect::<Result<_, _>>()?;
            let (mut times, mut hits) = ([Vec::new(), Vec::new()], [Vec::new(), Vec::new()]);
            for _ in 0..args.reps {
                for (k, tracer) in tracers.iter().enumerate() {
                    let t = measure(tracer, &rays, 1)?;
                    times[k].push(t.traced()[0]); // the host's reordering and the device time
                    hits[k] = t.hits;
                }
            }
            let (disagree, rel) = compare(&hits[0], &hits[1]);
            let mrays = |k: usize| rays.len() as f64 / median(&times[k]) / 1e6;
            rows.push(vec![
                name.clone(),
                label,
                format!("{:.2}", mrays(0)),
                format!("{:.2}", mrays(1)),
                format!("{:.2}", median(&times[1]) / median(&times[0])),
                format!("{disagree}"),
                format!("{:.1e}", percentile(&rel, 0.5)),
                format!("{:.1e}", percentile(&rel, 0.99)),
                format!("{:.1e}", rel.last().copied().unwrap_or(f64::NAN)),
            ]);
        }
    }
    print_table(
        &[
            "scene",
            "rays",
            "f32 Mrays/s",
            "f64 Mrays/s",
            "f64 / f32 time",
            "hit/miss differ",
            "|p32 - p64| / |p| median",
            "99th percentile",
            "max",
        ],
        &rows,
    );
    Ok(())
}
