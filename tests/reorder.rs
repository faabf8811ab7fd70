//! Ray reordering of batch queries (host/reorder.rs): traced sorted or in the given
//! order, every ray gets the same closest hit and the same occlusion answer, bit for bit,
//! in the caller's order. Over the example scenes, on both backends, with rays of every
//! sort: incoherent ones, camera rows (left in their order), empty and reversed
//! intervals, rays that miss the scene's box, zero and non-finite directions.

mod common;

use common::Rng;
use glam::DVec3;
use raywave::bvh::BvhPreset;
use raywave::scene::{Plane, Scene};
use raywave::{Hit, Ray, Tracer};

/// Rays from a shell around the scene's camera target towards random points near it,
/// some of them odd.
fn incoherent_rays(scene: &Scene, n: usize, rng: &mut Rng) -> Vec<Ray> {
    let centre = scene.camera.look_at.as_dvec3();
    let reach = (scene.camera.eye.as_dvec3() - centre).length().max(1.0);
    (0..n)
        .map(|i| {
            let o = centre + rng.unit() * reach * (0.5 + rng.next());
            let d = centre + rng.in_ball(reach) - o;
            let mut ray = common::to_ray(o, d);
            match i % 97 {
                0 => ray.tmax = ray.tmin, // empty interval
                1 => (ray.tmin, ray.tmax) = (2.0, 1.0),
                2 => ray.dir = [0.0; 3],
                3 => ray.origin[1] = f32::NAN,
                4 => ray.dir[0] = f32::INFINITY,
                5 => ray.origin = [1e30, -1e30, 1e30], // far outside the box
                6 => ray.tmax = 0.25 * reach as f32,   // stops short
                _ => {}
            }
            ray
        })
        .collect()
}

/// The scene's camera rays in row order: coherent already.
fn camera_rows(scene: &Scene) -> Vec<Ray> {
    let mut scene = scene.clone();
    (scene.camera.width, scene.camera.height) = (160, 120);
    (0..120)
        .flat_map(|y| (0..160).map(move |x| (x, y)))
        .map(|(x, y)| common::pixel_ray(&scene, x, y))
        .map(|(o, d)| common::to_ray(o, d))
        .collect()
}

fn bytes(hits: &[Hit]) -> &[u8] {
    bytemuck::cast_slice(hits)
}

/// Hits and occlusion of `rays` with reordering on and off; returns whether the sorted
/// tracer reordered them.
fn same_either_way(ctx: &raywave::gpu::Context, scene: &Scene, rays: &[Ray], what: &str) -> bool {
    let mut sorted = Tracer::new(ctx, scene, BvhPreset::default()).unwrap();
    sorted.reorder = true;
    let mut given = Tracer::new(ctx, scene, BvhPreset::default()).unwrap();
    given.reorder = false;
    let a = sorted.trace(rays).unwrap();
    let reordered = sorted.reordered();
    let b = given.trace(rays).unwrap();
    assert!(!given.reordered());
    assert!(bytes(&a) == bytes(&b), "{what}: closest hits differ between the sorted and the given order");
    let oa = sorted.occluded(rays).unwrap();
    assert_eq!(sorted.reordered(), reordered, "{what}: both queries sort alike");
    assert_eq!(oa, given.occluded(rays).unwrap(), "{what}: occlusion differs between the orders");
    assert!(a.iter().any(|h| h.is_hit()), "{what}: something is hit");
    reordered
}

#[test]
fn sorted_and_given_orders_give_the_same_answers() {
    let ctx = common::context();
    let files = common::EXAMPLE_SCENES;
    let mut rng = Rng(11);
    for file in files {
        let mut scene = common::scene(file);
        common::on_each_backend(&ctx, &mut scene, |ctx, scene| {
            let what = format!("{file} ({})", scene.settings.backend);
            let rays = incoherent_rays(scene, 20_000, &mut Rng(rng.0));
            assert!(same_either_way(ctx, scene, &rays, &what), "{what}: incoherent rays are sorted");
            assert!(!same_either_way(ctx, scene, &camera_rows(scene), &what), "{what}: camera rows keep their order");
        });
        rng.next();
    }
}

#[test]
fn a_scene_of_planes_only_is_traced_in_the_given_order() {
    let ctx = common::context();
    let mut scene = common::empty_scene();
    scene.planes.push(Plane { point: glam::Vec3::ZERO, normal: glam::Vec3::Y, material: 0 });
    let mut rng = Rng(5);
    let rays: Vec<Ray> =
        (0..5000).map(|_| common::to_ray(DVec3::new(0.0, 2.0, 0.0) + rng.in_ball(1.0), rng.unit())).collect();
    let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
    let hits = tracer.trace(&rays).unwrap();
    assert!(!tracer.reordered(), "no box to sort by");
    for (r, h) in rays.iter().zip(&hits) {
        assert_eq!(h.is_hit(), r.dir[1] < 0.0, "{r:?}");
    }
    common::assert_no_validation_errors();
}

#[test]
fn sorted_batches_of_every_size_keep_the_callers_order() {
    let ctx = common::context();
    let scene = common::scene("spheres.toml");
    let tracer = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
    let mut given = Tracer::new(&ctx, &scene, BvhPreset::default()).unwrap();
    given.reorder = false;
    let mut rng = Rng(9);
    for n in [1, 2, 7, 255, 256, 257, 4099, 70_001] {
        let rays = incoherent_rays(&scene, n, &mut rng);
        let a = tracer.trace(&rays).unwrap();
        assert!(bytes(&a) == bytes(&given.trace(&rays).unwrap()), "{n} rays");
        // The hit of each ray, traced alone, is the one it got in the batch.
        for k in [0, n / 2, n - 1] {
            let alone = given.trace(&rays[k..k + 1]).unwrap();
            assert!(bytes(&alone) == bytes(&a[k..k + 1]), "{n} rays: ray {k}");
        }
    }
    common::assert_no_validation_errors();
}

#[test]
fn the_command_line_writes_the_same_hits_in_either_order() {
    let dir = common::temp_dir("reorder-cli");
    let scene = common::scene("shapes.toml");
    let rays = dir.join("rays.csv");
    let mut csv = String::from("ox,oy,oz,dx,dy,dz\n");
    for r in incoherent_rays(&scene, 3000, &mut Rng(21))
        .iter()
        .filter(|r| r.origin.iter().chain(&r.dir).all(|x| x.is_finite()) && r.tmin == 0.0 && r.tmax.is_infinite())
    {
        let [ox, oy, oz] = r.origin;
        let [dx, dy, dz] = r.dir;
        csv.push_str(&format!("{ox:e},{oy:e},{oz:e},{dx:e},{dy:e},{dz:e}\n"));
    }
    std::fs::write(&rays, csv).unwrap();
    let file = common::root().join("scenes/shapes.toml");
    let out = |order: &str| {
        let path = dir.join(format!("hits-{order}.csv"));
        let r = common::raywave()
            .args(["query", "--ray-order", order, "--rays"])
            .arg(&rays)
            .arg("--out")
            .arg(&path)
            .arg(&file)
            .output()
            .unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        std::fs::read_to_string(path).unwrap()
    };
    let (sorted, given) = (out("sorted"), out("given"));
    assert_eq!(sorted.lines().count(), given.lines().count());
    assert!(sorted == given, "the orders' outputs differ");
    let r = common::raywave()
        .args(["query", "--ray-order", "shuffled", "--rays"])
        .arg(&rays)
        .arg("--out")
        .arg(dir.join("x.csv"))
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(2), "clap refuses an unknown order");
    assert!(String::from_utf8_lossy(&r.stderr).contains("sorted"));
    std::fs::remove_dir_all(dir).unwrap();
}
