//! Whitted ray tracing checked against closed forms: mirrors, a glass slab at normal
//! incidence, total internal reflection; no ray lost when queues are split; golden
//! images of the recursion at several depths.

mod common;

use glam::DVec3;
use raywave::render::{RenderOptions, Renderer};
use raywave::scene::{parse_scene, Scene};
use std::path::Path;

fn scene(src: &str) -> Scene {
    parse_scene(src, Path::new("whitted-test.toml")).unwrap()
}

fn render(
    scene: &Scene,
    options: impl FnOnce(&mut RenderOptions),
) -> (raywave::output::Image, raywave::render::RenderStats) {
    let ctx = common::context();
    let mut renderer = Renderer::new(&ctx, scene, Default::default()).unwrap();
    let mut o = RenderOptions::from_scene(scene);
    options(&mut o);
    let out = renderer.render(&o).unwrap();
    common::assert_no_validation_errors();
    out
}

#[test]
fn mirror_shows_its_reflectance_times_the_lit_plane() {
    // A floor y = 0 (albedo 0.5) under a point light, and a mirror wall x = 2 of reflectance
    // (0.7, 0.5, 0.3) seen by a camera looking at it: each mirror pixel is R times the
    // radiance of the floor point its reflected ray reaches, albedo/pi I cos / r^2.
    let s = scene(
        "[camera]\neye = [-1, 1.5, 0]\nlook_at = [2, 0.6, 0]\nfov = 60\nwidth = 160\nheight = 120\njitter = false\n\
         [render]\nmax_depth = 1\nmin_weight = 0\n\
         [[material]]\nname = \"floor\"\nalbedo = [0.5, 0.5, 0.5]\n\
         [[material]]\nname = \"mirror\"\nmirror = [0.7, 0.5, 0.3]\n\
         [[light]]\nposition = [0, 4, 0]\nintensity = 10\n\
         [[plane]]\npoint = [0, 0, 0]\nnormal = [0, 1, 0]\nmaterial = \"floor\"\n\
         [[plane]]\npoint = [2, 0, 0]\nnormal = [-1, 0, 0]\nmaterial = \"mirror\"\n",
    );
    let (image, _) = render(&s, |_| {});
    let light = DVec3::new(0.0, 4.0, 0.0);
    let mut checked = 0;
    for y in 0..120 {
        for x in 0..160 {
            let (o, d) = common::pixel_ray(&s, x, y);
            let t_mirror = (2.0 - o.x) / d.x;
            let t_floor = -o.y / d.y;
            if !(t_mirror > 0.0 && (t_floor <= 0.0 || t_mirror < t_floor)) {
                continue; // this pixel sees the floor, not the mirror
            }
            let p = o + t_mirror * d;
            let r = DVec3::new(-d.x, d.y, d.z);
            let t2 = -p.y / r.y;
            if t2 <= 0.0 {
                continue; // the reflection shows the (black) sky
            }
            let q = p + t2 * r;
            let to_light = light - q;
            let floor =
                0.5 / std::f64::consts::PI * 10.0 * (to_light.y / to_light.length()) / to_light.length_squared();
            let got = image.get(x, y);
            for (c, reflectance) in got.iter().zip([0.7, 0.5, 0.3]) {
                let expected = reflectance * floor;
                let rel = ((*c as f64) - expected).abs() / expected;
                assert!(rel < 1e-3, "pixel ({x}, {y}): {c} vs {expected} ({rel:.1e})");
            }
            checked += 1;
        }
    }
    assert!(checked > 3000, "{checked} mirror pixels checked");
}

/// What the renderer's ray tree gives for a slab of glass at normal incidence with
/// Fresnel reflectance f, a background of 1 behind it and black in front, when rays at
/// depth `max_depth` spawn no children.
fn slab_transmission(f: f64, max_depth: u32) -> f64 {
    #[derive(Clone, Copy)]
    enum Ray {
        TowardSlab,
        InsideDown,
        InsideUp,
        Away,
        Escaped,
    }
    fn radiance(r: Ray, depth: u32, f: f64, max: u32) -> f64 {
        let spawn = depth < max;
        match r {
            Ray::Away => 0.0,
            Ray::Escaped => 1.0,
            _ if !spawn => 0.0,
            Ray::TowardSlab => {
                f * radiance(Ray::Away, depth + 1, f, max) + (1.0 - f) * radiance(Ray::InsideDown, depth + 1, f, max)
            }
            Ray::InsideDown => {
                f * radiance(Ray::InsideUp, depth + 1, f, max) + (1.0 - f) * radiance(Ray::Escaped, depth + 1, f, max)
            }
            Ray::InsideUp => {
                f * radiance(Ray::InsideDown, depth + 1, f, max) + (1.0 - f) * radiance(Ray::Away, depth + 1, f, max)
            }
        }
    }
    radiance(Ray::TowardSlab, 0, f, max_depth)
}

#[test]
fn glass_slab_transmits_one_minus_fresnel_squared() {
    // Two glass planes z = 0 and z = -1 (normals outward) make a slab of IOR 1.5; one pixel
    // looks through it along -z at a background of 1; a black wall behind the camera takes
    // the reflections.
    let src = |depth: u32| {
        format!(
            "[camera]\neye = [0, 0, 5]\nlook_at = [0, 0, 0]\nfov = 10\nwidth = 1\nheight = 1\njitter = false\n\
             [render]\nmax_depth = {depth}\nmin_weight = 0\nbackground = [1, 1, 1]\n\
             [[material]]\nname = \"glass\"\nior = 1.5\n\
             [[material]]\nname = \"black\"\nalbedo = [0, 0, 0]\n\
             [[plane]]\npoint = [0, 0, 0]\nnormal = [0, 0, 1]\nmaterial = \"glass\"\n\
             [[plane]]\npoint = [0, 0, -1]\nnormal = [0, 0, -1]\nmaterial = \"glass\"\n\
             [[plane]]\npoint = [0, 0, 10]\nnormal = [0, 0, -1]\nmaterial = \"black\"\n"
        )
    };
    let f = ((1.5f64 - 1.0) / (1.5 + 1.0)).powi(2);
    for depth in [1, 2, 3, 4, 10] {
        let (image, _) = render(&scene(&src(depth)), |_| {});
        let expected = slab_transmission(f, depth);
        let got = image.pixels[0][0] as f64;
        assert!((got - expected).abs() <= 1e-5 * expected.max(1e-3), "depth {depth}: {got} vs {expected}");
        if depth == 2 {
            assert!((got - (1.0 - f).powi(2)).abs() < 1e-6, "one pass through the slab: (1 - F)^2");
        }
    }
    // Deep enough, the internal bounces add up to (1 - F)^2 / (1 - F^2).
    let (image, _) = render(&scene(&src(40)), |_| {});
    let limit = (1.0 - f).powi(2) / (1.0 - f * f);
    assert!((image.pixels[0][0] as f64 - limit).abs() < 1e-6);
}

#[test]
fn total_internal_reflection_inside_a_glass_sphere() {
    // A camera inside a glass sphere (R = 1, IOR 1.5) near its surface, looking along the
    // surface: a ray whose line passes farther than R / n from the centre meets the surface
    // beyond the critical angle, and keeps that angle at every reflection, so no light from
    // the bright background ever comes back: radiance exactly 0. Steeper rays see it.
    let s = scene(
        "[camera]\neye = [0, 0, 0.75]\nlook_at = [1, 0, 0.75]\nfov = 90\nwidth = 64\nheight = 64\njitter = false\n\
         [render]\nmax_depth = 12\nmin_weight = 0\nbackground = [1, 1, 1]\n\
         [[material]]\nname = \"glass\"\nior = 1.5\n\
         [[sphere]]\ncenter = [0, 0, 0]\nradius = 1\nmaterial = \"glass\"\n",
    );
    let (image, _) = render(&s, |_| {});
    let (mut dark, mut bright) = (0, 0);
    for y in 0..64 {
        for x in 0..64 {
            let (o, d) = common::pixel_ray(&s, x, y);
            let b = o.cross(d).length(); // distance of the ray's line from the centre
            let got = image.get(x, y)[0];
            if b > 1.0 / 1.5 + 1e-3 {
                assert_eq!(got, 0.0, "pixel ({x}, {y}) at b = {b} is totally reflected");
                dark += 1;
            } else if b < 1.0 / 1.5 - 1e-3 {
                assert!(got > 0.05, "pixel ({x}, {y}) at b = {b} sees out: {got}");
                bright += 1;
            }
        }
    }
    assert!(dark > 500 && bright > 500, "{dark} dark, {bright} bright pixels");
}

#[test]
fn nested_glass_at_depth_10_loses_no_ray_when_queues_are_split() {
    // Three nested glass spheres: every hit spawns two rays, so the tree is wide and deep.
    // With tiles of 64 pixels every level's queue is split many times; the rays traced and
    // the image must match the unsplit render, bit for bit (each level's sums run on
    // across chunks: see tests/tiles.rs).
    let s = scene(
        "[camera]\neye = [0, 0, 4]\nlook_at = [0, 0, 0]\nfov = 40\nwidth = 48\nheight = 40\n\
         [render]\nmax_depth = 10\nmin_weight = 0\nbackground = { top = [1, 1, 1], bottom = [0.2, 0.3, 0.5] }\n\
         [[material]]\nname = \"glass\"\nior = 1.5\n\
         [[material]]\nname = \"dense\"\nior = 1.9\n\
         [[sphere]]\ncenter = [0, 0, 0]\nradius = 1.2\nmaterial = \"glass\"\n\
         [[sphere]]\ncenter = [0, 0, 0]\nradius = 0.8\nmaterial = \"dense\"\n\
         [[sphere]]\ncenter = [0, 0, 0]\nradius = 0.4\nmaterial = \"glass\"\n",
    );
    let (whole, a) = render(&s, |_| {});
    let (split, b) = render(&s, |o| o.tile_pixels = 64);
    assert_eq!(a.deepest, 10);
    assert_eq!(a.rays, b.rays, "rays traced, whole vs split queues");
    assert!(a.secondary_rays > 20 * 48 * 40, "a wide tree: {} secondary rays", a.secondary_rays);
    assert!(whole.pixels == split.pixels, "the image, whole vs split queues");
}

/// Render an example scene small, with `depth` bounces.
fn example(name: &str, depth: u32) -> raywave::output::Image {
    let s = common::scene(name);
    render(&s, |o| {
        o.width = 160;
        o.height = 120;
        o.spp = 2;
        o.max_depth = depth;
    })
    .0
}

#[test]
fn golden_mirror_depths() {
    for depth in [1, 2, 3, 10] {
        common::assert_golden(&format!("mirror-depth{depth}"), &example("mirror_spheres.toml", depth), 0.02);
    }
}

#[test]
fn golden_glass_depths() {
    for depth in [1, 2, 3, 10] {
        common::assert_golden(&format!("glass-depth{depth}"), &example("glass_spheres.toml", depth), 0.02);
    }
}

#[test]
fn golden_whitted_and_phong() {
    common::assert_golden("whitted", &example("whitted.toml", 5), 0.02);
    common::assert_golden("phong", &example("phong.toml", 0), 0.02);
}

#[test]
fn depth_changes_the_mirror_image() {
    // Each generation of reflections adds light: depth 1 and depth 3 must differ.
    let a = example("mirror_spheres.toml", 1);
    let b = example("mirror_spheres.toml", 3);
    let diff: f32 = a.pixels.iter().zip(&b.pixels).map(|(p, q)| (p[0] - q[0]).abs()).sum();
    assert!(diff > 10.0, "total difference {diff}");
}

#[test]
fn glass_shadows_opaque_or_transmitted() {
    // A floor point straight below a glass sphere (R = 0.5, IOR 1.5, absorbing red) lit by a
    // directional light from straight above: Whitted's opaque glass shadow is black; the
    // transmit option lets through (1 - F)^2 at normal incidence, times exp(-sigma 2R).
    let src = |mode: &str| {
        format!(
            "[camera]\neye = [4, 0.5, 0]\nlook_at = [0, 0, 0]\nfov = 1\nwidth = 1\nheight = 1\njitter = false\n\
             [render]\nglass_shadows = \"{mode}\"\n\
             [[material]]\nname = \"floor\"\nalbedo = [0.5, 0.5, 0.5]\n\
             [[material]]\nname = \"glass\"\nior = 1.5\nabsorption = [0.5, 0, 0]\n\
             [[light]]\ntype = \"directional\"\ndirection = [0, -1, 0]\nintensity = 2\n\
             [[plane]]\npoint = [0, 0, 0]\nnormal = [0, 1, 0]\nmaterial = \"floor\"\n\
             [[sphere]]\ncenter = [0, 2, 0]\nradius = 0.5\nmaterial = \"glass\"\n"
        )
    };
    let (opaque, _) = render(&scene(&src("opaque")), |_| {});
    assert_eq!(opaque.pixels[0], [0.0; 3]);
    let (through, _) = render(&scene(&src("transmit")), |_| {});
    let f = ((1.5f64 - 1.0) / 2.5).powi(2);
    let lit = 0.5 / std::f64::consts::PI * 2.0;
    let expected = [lit * (1.0 - f).powi(2) * (-0.5f64).exp(), lit * (1.0 - f).powi(2), lit * (1.0 - f).powi(2)];
    for (got, want) in through.pixels[0].iter().zip(expected) {
        assert!(((*got as f64) - want).abs() < 1e-4 * want, "{got} vs {want}");
    }
    assert!(parse_scene(&src("frosted"), Path::new("s.toml")).is_err());
}
