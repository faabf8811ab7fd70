//! The ray-query backend (`backend = "ray-query"`: the driver's acceleration structures
//! through VK_KHR_ray_query) against the compute backend: the golden images, the hits of
//! the same rays (camera rays and incoherent rays leaving surfaces) in every example
//! scene, any-hit queries, and a clear error where the device lacks the extension. Each
//! test says so and passes where the device has no ray queries (lavapipe before Mesa 24.1).
//! The closed-mesh escape test of the driver's triangles is in tests/robustness.rs.

mod common;

use common::Rng;
use glam::{DVec3, Vec3};
use raywave::bvh::BvhPreset;
use raywave::query::Tracer;
use raywave::render::{RenderOptions, Renderer};
use raywave::scene::{Backend, Scene};
use raywave::{Hit, Ray};

/// Whether the device has the ray-query backend; says so when it does not.
fn has_ray_query(ctx: &raywave::gpu::Context) -> bool {
    if !ctx.info().ray_query {
        eprintln!(
            "skipped: device \"{}\" has no VK_KHR_ray_query (lavapipe has it from Mesa 24.1; ci/setup.sh installs 25)",
            ctx.info().name
        );
    }
    ctx.info().ray_query
}

fn with_backend(mut scene: Scene, backend: Backend) -> Scene {
    scene.settings.backend = backend;
    scene
}

fn render(ctx: &raywave::gpu::Context, scene: &Scene, width: u32, height: u32, spp: u32) -> raywave::output::Image {
    let mut r = Renderer::new(ctx, scene, Default::default()).unwrap();
    let (image, _) = r.render(&RenderOptions { width, height, spp, ..RenderOptions::from_scene(scene) }).unwrap();
    image
}

#[test]
fn goldens_hold_on_the_ray_query_backend() {
    let ctx = common::context();
    if !has_ray_query(&ctx) {
        return;
    }
    if std::env::var("RAYWAVE_BLESS").is_ok_and(|v| v == "1") {
        eprintln!("skipped under RAYWAVE_BLESS=1: the goldens are the compute backend's");
        return;
    }
    // The golden tests' scenes, sizes, sample counts and depths (tests/golden.rs, csg.rs, ...).
    type Case = (&'static str, &'static str, u32, u32, u32, Option<u32>);
    let cases: [Case; 14] = [
        ("default", "default.toml", 320, 240, 4, None),
        ("spheres", "spheres.toml", 320, 240, 4, None),
        ("mesh", "mesh.toml", 320, 240, 4, None),
        ("shapes", "shapes.toml", 320, 240, 4, None),
        ("csg", "csg.toml", 160, 120, 2, None),
        ("blobs", "blobs.toml", 160, 120, 2, None),
        ("implicit", "implicit.toml", 160, 120, 2, None),
        ("instances", "instances.toml", 160, 120, 2, None),
        ("textured", "textured.toml", 160, 120, 2, None),
        ("whitted", "whitted.toml", 160, 120, 2, Some(5)),
        ("phong", "phong.toml", 160, 120, 2, Some(0)),
        ("mirror-depth3", "mirror_spheres.toml", 160, 120, 2, Some(3)),
        ("glass-depth3", "glass_spheres.toml", 160, 120, 2, Some(3)),
        ("glass-depth10", "glass_spheres.toml", 160, 120, 2, Some(10)),
    ];
    for (golden, file, width, height, spp, depth) in cases {
        let mut scene = with_backend(common::scene(file), Backend::RayQuery);
        if let Some(d) = depth {
            scene.settings.max_depth = d;
        }
        common::assert_golden(golden, &render(&ctx, &scene, width, height, spp), 0.02);
    }
    common::assert_no_validation_errors();
}

/// Camera rays over a grid of the image, and from the hits of those, rays in random
/// directions leaving the surface (as secondary rays would: from outside the error box).
fn scene_rays(scene: &Scene, tracer: &Tracer, rng: &mut Rng) -> Vec<Ray> {
    let (w, h) = (scene.camera.width.max(64), scene.camera.height.max(48));
    let mut scene = scene.clone();
    (scene.camera.width, scene.camera.height) = (w, h);
    let mut rays = Vec::new();
    for y in (0..h).step_by((h / 48).max(1) as usize) {
        for x in (0..w).step_by((w / 64).max(1) as usize) {
            let (o, d) = common::pixel_ray(&scene, x, y);
            rays.push(common::to_ray(o, d));
        }
    }
    let hits = tracer.trace(&rays).unwrap();
    let mut secondary = Vec::new();
    for hit in hits.iter().filter(|h| h.is_hit()) {
        let n = DVec3::from(Vec3::from(hit.normal));
        let mut d = rng.unit();
        if d.dot(n) < 0.0 {
            d = -d;
        }
        // Off the surface by the error box, on the side the ray leaves to.
        let err = Vec3::from(hit.error).as_dvec3();
        let o = Vec3::from(hit.point).as_dvec3() + n * (n.abs().dot(err) * 4.0 + 1e-6);
        secondary.push(common::to_ray(o, d));
    }
    rays.extend(secondary);
    rays
}

/// How far apart two hits of the same ray are, relative to the scale of the ray's origin
/// and the hit point (at least 1): the driver moves rays into a placed mesh's space by
/// its own arithmetic, so t differs in the last bits of the point, not of t itself.
fn point_difference(ray: &Ray, a: &Hit, b: &Hit) -> f32 {
    let scale = Vec3::from(ray.origin).abs().max_element().max(Vec3::from(a.point).abs().max_element()).max(1.0);
    (Vec3::from(a.point) - Vec3::from(b.point)).abs().max_element() / scale
}

/// How two hits of the same ray compare.
#[derive(PartialEq)]
enum Agreement {
    /// Both miss, or the same object and primitive at nearly the same point with nearly
    /// the same normal.
    Same,
    /// Other surfaces at the same point to a few ulps (coincident surfaces, such as a
    /// mesh's face lying in a ground plane, or an edge two triangles share): the two
    /// backends' arithmetic may break the tie either way.
    Tie,
    Differ,
}

fn compare(ray: &Ray, a: &Hit, b: &Hit) -> Agreement {
    if a.is_hit() != b.is_hit() {
        return Agreement::Differ;
    }
    if !a.is_hit() {
        return Agreement::Same;
    }
    let d = point_difference(ray, a, b);
    let close_n = Vec3::from(a.normal).dot(Vec3::from(b.normal)) > 0.999;
    if a.object == b.object && a.prim == b.prim && d <= 1e-5 && close_n {
        Agreement::Same
    } else if d <= 1e-6 {
        Agreement::Tie
    } else {
        Agreement::Differ
    }
}

#[test]
fn hits_agree_with_the_compute_backend_in_every_example_scene() {
    let ctx = common::context();
    if !has_ray_query(&ctx) {
        return;
    }
    let files = common::EXAMPLE_SCENES;
    let mut table = String::from(
        "| scene | rays | hits | closest hits differ | ties (another surface, same point) | any-hit differs | largest hit-point difference, relative |\n|---|---|---|---|---|---|---|\n",
    );
    let mut failures = Vec::new();
    for file in files {
        let scene = common::scene(file);
        let compute = Tracer::new(&ctx, &with_backend(scene.clone(), Backend::Compute), BvhPreset::default()).unwrap();
        let rq = Tracer::new(&ctx, &with_backend(scene.clone(), Backend::RayQuery), BvhPreset::default()).unwrap();
        let mut rng = Rng(file.len() as u64 * 7919);
        let rays = scene_rays(&scene, &compute, &mut rng);
        let (a, b) = (compute.trace(&rays).unwrap(), rq.trace(&rays).unwrap());
        assert!(b.iter().all(common::no_nan), "{file}: NaN in a ray-query hit");
        let verdicts: Vec<Agreement> = (0..rays.len()).map(|i| compare(&rays[i], &a[i], &b[i])).collect();
        let differ: Vec<usize> = (0..rays.len()).filter(|&i| verdicts[i] == Agreement::Differ).collect();
        let ties = verdicts.iter().filter(|v| **v == Agreement::Tie).count();
        let (oa, ob) = (compute.occluded(&rays).unwrap(), rq.occluded(&rays).unwrap());
        let any_differ = oa.iter().zip(&ob).filter(|(x, y)| x != y).count();
        let worst = (0..rays.len())
            .filter(|&i| a[i].is_hit() && b[i].is_hit() && a[i].object == b[i].object)
            .map(|i| point_difference(&rays[i], &a[i], &b[i]))
            .fold(0.0, f32::max);
        let hits = a.iter().filter(|h| h.is_hit()).count();
        table.push_str(&format!(
            "| {file} | {} | {hits} | {} | {ties} | {any_differ} | {worst:.1e} |\n",
            rays.len(),
            differ.len()
        ));
        // Rays on an edge shared by two triangles, or grazing a silhouette, may go either
        // way in two different tests: allow 1 in 1000 of them.
        let allowed = rays.len() / 1000;
        if differ.len() > allowed || any_differ > allowed {
            let i = differ.first().copied().unwrap_or(0);
            failures.push(format!(
                "{file}: {} closest and {any_differ} any-hit of {} differ; e.g. ray {:?}: {:?} vs {:?}",
                differ.len(),
                rays.len(),
                rays[i],
                a[i],
                b[i]
            ));
        }
        // A ray-query hit is where its ray says it is.
        for (ray, hit) in rays.iter().zip(&b).filter(|(_, h)| h.is_hit()) {
            let p = Vec3::from(ray.origin) + Vec3::from(ray.dir) * hit.t;
            let scale = Vec3::from(ray.origin).abs().max_element().max(Vec3::from(hit.point).abs().max_element());
            assert!(
                (p - Vec3::from(hit.point)).abs().max_element() <= 1e-3 * scale.max(1.0),
                "{file}: hit point {:?} is not origin + t dir {p:?}",
                hit.point
            );
        }
    }
    common::report("ray-query-agreement", &table);
    assert!(failures.is_empty(), "{failures:#?}");
    common::assert_no_validation_errors();
}

/// Rays from a sphere of radius 6 about the scenes' centre towards points near it, with
/// unnormalised directions, and for a fifth of them a tmin above 0 or a finite tmax (in
/// units of the direction's length), as the Python suite draws them.
fn query_rays(n: usize, rng: &mut Rng) -> Vec<Ray> {
    let c = DVec3::new(0.0, 0.8, 0.0);
    (0..n)
        .map(|_| {
            let o = c + rng.unit() * 6.0;
            let target = c + DVec3::new(rng.range(-2.5, 2.5), rng.range(-2.5, 2.5), rng.range(-2.5, 2.5));
            let d = (target - o) * rng.range(0.5, 2.0);
            let mut ray = common::to_ray(o, d);
            if rng.next() < 0.2 {
                ray.tmin = rng.range(0.0, 0.5) as f32;
            }
            if rng.next() < 0.2 {
                ray.tmax = rng.range(0.2, 1.5) as f32;
            }
            ray
        })
        .collect()
}

#[test]
fn rays_with_their_own_interval_and_length_agree() {
    let ctx = common::context();
    if !has_ray_query(&ctx) {
        return;
    }
    let mut failures = Vec::new();
    for file in ["default.toml", "spheres.toml", "mesh.toml", "shapes.toml", "csg.toml", "instances.toml"] {
        let scene = common::scene(file);
        let compute = Tracer::new(&ctx, &with_backend(scene.clone(), Backend::Compute), BvhPreset::default()).unwrap();
        let rq = Tracer::new(&ctx, &with_backend(scene.clone(), Backend::RayQuery), BvhPreset::default()).unwrap();
        let rays = query_rays(4000, &mut Rng(11));
        let (a, b) = (compute.trace(&rays).unwrap(), rq.trace(&rays).unwrap());
        let differ: Vec<usize> =
            (0..rays.len()).filter(|&i| compare(&rays[i], &a[i], &b[i]) == Agreement::Differ).collect();
        let (oa, ob) = (compute.occluded(&rays).unwrap(), rq.occluded(&rays).unwrap());
        let any_differ = oa.iter().zip(&ob).filter(|(x, y)| x != y).count();
        if differ.len() > rays.len() / 1000 || any_differ > rays.len() / 1000 {
            let show: Vec<String> =
                differ.iter().take(3).map(|&i| format!("{:?}: {:?} vs {:?}", rays[i], a[i], b[i])).collect();
            failures.push(format!("{file}: {} closest and {any_differ} any-hit differ: {show:#?}", differ.len()));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
    common::assert_no_validation_errors();
}

#[test]
fn the_command_line_takes_the_backend_and_says_which_ran() {
    let ctx = common::context();
    let dir = common::temp_dir("backend");
    let out = dir.join("rq.png");
    let run = common::raywave()
        .args(["render", "--width", "64", "--height", "48", "--backend", "ray-query", "-o"])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    let stdout = String::from_utf8_lossy(&run.stdout);
    if ctx.info().ray_query {
        assert!(run.status.success(), "{stderr}");
        assert!(out.exists());
        assert!(stdout.contains("ray-query"), "the summary names the backend: {stdout}");
    } else {
        // A clear error naming the device and what it lacks, and no image.
        assert!(!run.status.success());
        assert!(stderr.contains("VK_KHR_ray_query") && stderr.contains(&ctx.info().name), "{stderr}");
        assert!(!out.exists());
    }
    // A misspelt backend is refused by the command line and by the scene file.
    let bad = common::raywave().args(["render", "--backend", "rayquery", "-o"]).arg(&out).output().unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("expected compute or ray-query"));
    let file = dir.join("bad.toml");
    std::fs::write(
        &file,
        "[camera]\neye = [0, 0, 5]\nlook_at = [0, 0, 0]\nfov = 45\n\n[render]\nbackend = \"optix\"\n\n[[material]]\nname = \"grey\"\nalbedo = [0.5, 0.5, 0.5]\n\n[[sphere]]\ncenter = [0, 0, 0]\nradius = 1\nmaterial = \"grey\"\n",
    )
    .unwrap();
    let bad = common::raywave().arg("render").arg(&file).arg("-o").arg(&out).output().unwrap();
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(!bad.status.success() && stderr.contains("bad.toml:7:11"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
