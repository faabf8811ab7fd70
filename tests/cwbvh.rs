//! The compressed 8-wide BVH layout (`bvh_layout = "cwbvh"`, lib/cwbvh.wgsl) against the
//! BVH2 on the same triangles and rays: hit or miss the same, t within 1e-6 relative, the
//! same triangle unless two are hit at that same t; any-hit agrees with closest hit; and a
//! scene renders the same image in both layouts. About 100k rays per mesh
//! (RAYWAVE_HEAVY=1: 1M).

mod common;

use glam::{DVec3, Vec3};
use raywave::bvh::BvhPreset;
use raywave::scene::{default_scene::icosphere, BvhLayout, Mesh, Precision, Scene, TriangleTest};
use raywave::{Ray, Tracer};

fn ray_count() -> usize {
    if std::env::var("RAYWAVE_HEAVY").is_ok_and(|v| v == "1") {
        1_000_000
    } else {
        100_000
    }
}

fn mesh_scene(positions: Vec<Vec3>, indices: Vec<[u32; 3]>) -> Scene {
    let mut scene = common::empty_scene();
    scene.meshes.push(Mesh::new("test", positions, indices, 0));
    scene
}

fn bounds(scene: &Scene) -> (DVec3, DVec3) {
    let points = scene.meshes.iter().flat_map(|m| m.positions.iter().map(|p| p.as_dvec3()));
    points.fold((DVec3::INFINITY, DVec3::NEG_INFINITY), |(lo, hi), p| (lo.min(p), hi.max(p)))
}

/// Rays at the mesh's bounds: from a shell around them towards points inside, from points
/// inside in random directions, along the axes (zero direction components), and a quarter
/// with a finite tmax (any-hit must respect it).
fn rays(scene: &Scene, n: usize, seed: u64) -> Vec<Ray> {
    let (lo, hi) = bounds(scene);
    let (center, size) = ((lo + hi) * 0.5, (hi - lo).max(DVec3::splat(1e-3)));
    let radius = size.length();
    let mut rng = common::Rng(seed);
    let inside = |rng: &mut common::Rng| {
        center + size * DVec3::new(rng.range(-0.5, 0.5), rng.range(-0.5, 0.5), rng.range(-0.5, 0.5))
    };
    (0..n)
        .map(|i| {
            let (o, d) = match i % 4 {
                0 | 1 => {
                    let o = center + rng.unit() * radius * rng.range(1.0, 2.0);
                    (o, inside(&mut rng) - o)
                }
                2 => (inside(&mut rng), rng.unit()),
                _ => {
                    let mut d = DVec3::ZERO;
                    d[(i / 4) % 3] = if rng.next() < 0.5 { -1.0 } else { 1.0 };
                    (inside(&mut rng) - d * radius, d)
                }
            };
            let mut ray = common::to_ray(o, d);
            if i % 8 == 1 {
                ray.tmax = (rng.range(0.2, 1.5) * radius / d.length()) as f32;
            }
            ray
        })
        .collect()
}

#[derive(Debug, Default)]
struct Agreement {
    hits: usize,
    ties: usize, // both hit at the same t (within 1e-6), different triangles
}

/// Trace `rays` through `scene` in both layouts, closest and any hit, and compare.
fn agree(ctx: &raywave::gpu::Context, scene: &Scene, rays: &[Ray], preset: BvhPreset) -> Agreement {
    let tracer = |layout| {
        let mut s = scene.clone();
        s.settings.bvh_layout = layout;
        Tracer::new(ctx, &s, preset).unwrap()
    };
    let (bvh2, cw) = (tracer(BvhLayout::Bvh2), tracer(BvhLayout::Cwbvh));
    let (h2, hc) = (bvh2.trace(rays).unwrap(), cw.trace(rays).unwrap());
    let (o2, oc) = (bvh2.occluded(rays).unwrap(), cw.occluded(rays).unwrap());
    let mut a = Agreement::default();
    for (i, ray) in rays.iter().enumerate() {
        let (x, y) = (&h2[i], &hc[i]);
        assert_eq!(x.is_hit(), y.is_hit(), "ray {i} {ray:?}: bvh2 {x:?}, cwbvh {y:?}");
        assert_eq!(oc[i], y.is_hit(), "ray {i} {ray:?}: cwbvh any-hit {} but closest {y:?}", oc[i]);
        assert_eq!(o2[i], oc[i], "ray {i} {ray:?}: any-hit bvh2 {} cwbvh {}", o2[i], oc[i]);
        if !x.is_hit() {
            continue;
        }
        a.hits += 1;
        let close = (x.t - y.t).abs() <= 1e-6 * x.t.abs().max(y.t.abs());
        assert!(close, "ray {i} {ray:?}: t {} (bvh2) vs {} (cwbvh)", x.t, y.t);
        if (x.object, x.prim) != (y.object, y.prim) {
            a.ties += 1;
        }
    }
    a
}

fn check_mesh(name: &str, scene: &Scene, min_hits: usize) {
    let ctx = common::context();
    let a = agree(&ctx, scene, &rays(scene, ray_count(), 7), BvhPreset::MediumBuild);
    eprintln!("{name}: {a:?}");
    assert!(a.hits >= min_hits, "{name}: too few hits to mean anything: {a:?}");
    common::assert_no_validation_errors();
}

/// A BVH2 of more than `shaders::WHILE_WHILE_NODES` nodes is traversed by
/// lib/bvh_while.wgsl's loop: against the CWBVH's traversal on the same rays.
#[test]
fn large_mesh_agrees_in_the_while_while_loop() {
    let (positions, indices) = icosphere(6, Vec3::ZERO, 1.0); // 81 920 triangles
    let scene = mesh_scene(positions, indices);
    let renderer = raywave::render::Renderer::new(&common::context(), &scene, BvhPreset::MediumBuild).unwrap();
    let modules = renderer.modules();
    assert!(modules.iter().any(|(_, m)| m.iter().any(|n| n == "lib/bvh_while.wgsl[tri]")), "{modules:?}");
    check_mesh("icosphere(6)", &scene, ray_count() / 10);
}

#[test]
fn obj_scene_agrees() {
    let mut scene = common::scene("mesh.toml");
    scene.planes.clear(); // the triangles alone: the house OBJ and the inline meshes
    assert!(scene.meshes.iter().any(|m| m.source.is_some()), "an OBJ mesh");
    check_mesh("mesh.toml", &scene, ray_count() / 10);
}

#[test]
fn random_soup_agrees_for_every_preset_and_test() {
    let mut rng = common::Rng(3);
    let mut positions = vec![];
    for _ in 0..3000 {
        let c = DVec3::new(rng.range(-1.0, 1.0), rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
        for _ in 0..3 {
            positions.push((c + rng.in_ball(0.1)).as_vec3());
        }
    }
    let indices = (0..positions.len() as u32 / 3).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect();
    let mut scene = mesh_scene(positions, indices);
    check_mesh("soup", &scene, ray_count() / 4);
    let ctx = common::context();
    let rays = rays(&scene, ray_count() / 4, 11);
    for preset in [BvhPreset::FastestBuild, BvhPreset::VerySlowBuild] {
        let a = agree(&ctx, &scene, &rays, preset);
        assert!(a.hits > rays.len() / 4, "{preset:?}: {a:?}");
    }
    scene.settings.triangle_test = TriangleTest::MollerTrumbore;
    agree(&ctx, &scene, &rays, BvhPreset::MediumBuild);
    if ctx.info().shader_float64 {
        scene.settings.precision = Precision::F64;
        agree(&ctx, &scene, &rays, BvhPreset::MediumBuild);
    }
    common::assert_no_validation_errors();
}

#[test]
fn coincident_and_degenerate_triangles_agree() {
    let mut positions = vec![];
    let mut tri = |a: Vec3, b: Vec3, c: Vec3| positions.extend([a, b, c]);
    for _ in 0..40 {
        tri(Vec3::new(-1.0, -1.0, 0.0), Vec3::new(1.0, -1.0, 0.0), Vec3::new(0.0, 1.0, 0.0));
        // coincident
    }
    for k in 0..20 {
        let x = k as f32 * 0.1 - 1.0;
        tri(Vec3::new(x, 0.0, 0.5), Vec3::new(x + 0.1, 0.1, 0.5), Vec3::new(x + 0.2, 0.2, 0.5)); // collinear
        tri(Vec3::new(x, 0.3, -0.5), Vec3::new(x, 0.3, -0.5), Vec3::new(x, 0.3, -0.5)); // a point
        tri(Vec3::new(x, -0.5, -0.2), Vec3::new(x + 0.1, -0.5, 0.3), Vec3::new(x, 0.5, -0.2));
        // a real one
    }
    let indices = (0..positions.len() as u32 / 3).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect();
    check_mesh("coincident and degenerate", &mesh_scene(positions, indices), ray_count() / 20);
}

#[test]
fn one_triangle_agrees() {
    let positions = vec![Vec3::new(-1.0, -1.0, 0.2), Vec3::new(1.0, -0.5, 0.0), Vec3::new(0.0, 1.0, -0.3)];
    check_mesh("one triangle", &mesh_scene(positions, vec![[0, 1, 2]]), ray_count() / 20);
}

#[test]
fn cube_of_twelve_triangles_agrees() {
    // 12 triangles: more than one leaf's worth (a leaf holds at most 3).
    let p: Vec<Vec3> = (0..8).map(|i| Vec3::new((i & 1) as f32, ((i >> 1) & 1) as f32, (i >> 2) as f32)).collect();
    let faces = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]];
    let indices = faces.iter().flat_map(|&[a, b, c, d]| [[a, b, c], [a, c, d]]).collect();
    check_mesh("cube", &mesh_scene(p, indices), ray_count() / 4);
}

#[test]
fn many_levels_agree() {
    // 20,480 triangles of a sphere and 1,000 scattered small ones: several levels of nodes.
    let (mut positions, mut indices) = icosphere(5, Vec3::ZERO, 1.0);
    let mut rng = common::Rng(5);
    for _ in 0..1000 {
        let c = rng.in_ball(2.0);
        let base = positions.len() as u32;
        for _ in 0..3 {
            positions.push((c + rng.in_ball(0.02)).as_vec3());
        }
        indices.push([base, base + 1, base + 2]);
    }
    let scene = mesh_scene(positions, indices);
    let data = raywave::render::SceneData::new(
        &Scene {
            settings: raywave::scene::RenderSettings { bvh_layout: BvhLayout::Cwbvh, ..Default::default() },
            ..scene.clone()
        },
        BvhPreset::MediumBuild,
    );
    let cw = &data.tri_cwbvh.as_ref().unwrap().0;
    assert!(cw.depth >= 3, "depth {}", cw.depth);
    check_mesh("many levels", &scene, ray_count() / 10);
}

/// The same scene rendered with both layouts: the same image (pixel for pixel unless two
/// triangles tie, then FLIP mean < 1e-3).
#[test]
fn render_is_the_same_in_both_layouts() {
    use raywave::render::{RenderOptions, Renderer};
    let ctx = common::context();
    let render = |layout| {
        let mut scene = common::scene("mesh.toml");
        scene.settings.bvh_layout = layout;
        let mut renderer = Renderer::new(&ctx, &scene, BvhPreset::MediumBuild).unwrap();
        let options = RenderOptions { width: 160, height: 120, spp: 2, ..RenderOptions::from_scene(&scene) };
        renderer.render(&options).unwrap().0
    };
    let (a, b) = (render(BvhLayout::Bvh2), render(BvhLayout::Cwbvh));
    let differing = a.pixels.iter().zip(&b.pixels).filter(|(x, y)| x != y).count();
    eprintln!("{differing} of {} pixels differ", a.pixels.len());
    if differing > 0 {
        let (x, y) = (raywave::output::to_srgb8(&a), raywave::output::to_srgb8(&b));
        let flip = nv_flip::flip(
            nv_flip::FlipImageRgb8::with_data(a.width, a.height, &x),
            nv_flip::FlipImageRgb8::with_data(b.width, b.height, &y),
            nv_flip::DEFAULT_PIXELS_PER_DEGREE,
        );
        let mean = nv_flip::FlipPool::from_image(&flip).mean();
        assert!(mean < 1e-3, "{differing} pixels differ, FLIP mean {mean}");
    }
    common::assert_no_validation_errors();
}

/// `--bvh-layout` on the command line: cwbvh renders, an unknown layout is refused.
#[test]
fn command_line_takes_the_layout() {
    use std::process::Command;
    let out = std::env::temp_dir().join(format!("raywave-cwbvh-{}.png", std::process::id()));
    let run = |layout: &str| {
        Command::new(env!("CARGO_BIN_EXE_raywave"))
            .arg("render")
            .arg(common::root().join("scenes/mesh.toml"))
            .args(["--width", "32", "--height", "24", "--spp", "1", "--quiet", "--bvh-layout", layout, "-o"])
            .arg(&out)
            .output()
            .unwrap()
    };
    let ok = run("cwbvh");
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    assert!(out.exists());
    std::fs::remove_file(&out).unwrap();
    let bad = run("bvh4");
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("expected bvh2 or cwbvh"));
}
