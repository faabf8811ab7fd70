//! Golden images: example scenes compared with references in tests/golden by FLIP, and
//! bit-for-bit reproducibility of a render with the same seed.

mod common;

use common::render_example as render;
use raywave::render::{RenderOptions, Renderer};

#[test]
fn golden_default() {
    common::assert_golden("default", &render("default.toml", 320, 240, 4), 0.02);
}

#[test]
fn golden_spheres() {
    common::assert_golden("spheres", &render("spheres.toml", 320, 240, 4), 0.02);
}

#[test]
fn golden_mesh() {
    common::assert_golden("mesh", &render("mesh.toml", 320, 240, 4), 0.02);
}

#[test]
fn golden_shapes() {
    common::assert_golden("shapes", &render("shapes.toml", 320, 240, 4), 0.02);
}

#[test]
fn same_seed_same_bytes() {
    let a = render("default.toml", 160, 120, 2);
    let b = render("default.toml", 160, 120, 2);
    let bits = |i: &raywave::output::Image| i.pixels.iter().flatten().map(|c| c.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a), bits(&b));
    // and a different seed gives a different (jittered) image
    let ctx = common::context();
    let scene = common::scene("default.toml");
    let mut r = Renderer::new(&ctx, &scene, Default::default()).unwrap();
    let options = RenderOptions { width: 160, height: 120, spp: 2, seed: 7, ..RenderOptions::from_scene(&scene) };
    let (c, _) = r.render(&options).unwrap();
    assert_ne!(bits(&a), bits(&c));
}

#[test]
fn large_image_is_split_into_tiles() {
    // 1100 x 1000 pixels is more than one 2^20-pixel tile: the tiles must join seamlessly.
    let ctx = common::context();
    let scene = common::scene("spheres.toml");
    let mut r = Renderer::new(&ctx, &scene, Default::default()).unwrap();
    let (big, _) =
        r.render(&RenderOptions { width: 1100, height: 1000, spp: 1, ..RenderOptions::from_scene(&scene) }).unwrap();
    assert_eq!(big.pixels.len(), 1100 * 1000);
    // The last tile's pixels are lit like the first's: the image bottom shows the floor.
    let lit_bottom = (0..1100).filter(|&x| big.get(x, 999).iter().any(|&c| c > 0.0)).count();
    assert!(lit_bottom > 500, "{lit_bottom} lit pixels in the last row");
    common::assert_no_validation_errors();
}
