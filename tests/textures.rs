//! Image textures and environment images: decoding, orientation, bilinear filtering.

mod common;

use raywave::render::{RenderOptions, Renderer};
use raywave::scene::load_scene;
use std::path::PathBuf;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("raywave-tex-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn render(path: &std::path::Path) -> raywave::output::Image {
    let scene = load_scene(path).unwrap();
    let ctx = common::context();
    let mut r = Renderer::new(&ctx, &scene, Default::default()).unwrap();
    let (image, _) = r.render(&RenderOptions::from_scene(&scene)).unwrap();
    common::assert_no_validation_errors();
    image
}

/// Writes t.png, a 2x2 texture (its texels returned, rows top to bottom), and quad.obj, a
/// unit quad facing +z with (u, v) from (0, 0) at its bottom left, into dir.
fn write_textured_quad(dir: &std::path::Path) -> [[u8; 3]; 4] {
    let texels: [[u8; 3]; 4] = [[200, 30, 30], [30, 200, 30], [30, 30, 200], [220, 220, 30]];
    image::RgbImage::from_raw(2, 2, texels.iter().flatten().copied().collect())
        .unwrap()
        .save(dir.join("t.png"))
        .unwrap();
    std::fs::write(
        dir.join("quad.obj"),
        "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n",
    )
    .unwrap();
    texels
}

fn srgb_to_linear(v: u8) -> f32 {
    let v = v as f32 / 255.0;
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

#[test]
fn textured_quad_shows_its_texels_under_a_directional_light() {
    // A unit quad facing +z with (u, v) from (0, 0) at the bottom left, a 2x2 texture, a
    // directional light of irradiance pi straight at it: radiance = texel (albedo/pi * E).
    let dir = temp_dir("quad");
    let texels = write_textured_quad(&dir);
    std::fs::write(
        dir.join("scene.toml"),
        "[camera]\neye = [0, 0, 2]\nlook_at = [0, 0, 0]\nfov = 53.13010235\nwidth = 8\nheight = 8\njitter = false\n\
         [[material]]\nname = \"t\"\ntexture = \"t.png\"\n\
         [[light]]\ntype = \"directional\"\ndirection = [0, 0, -1]\nintensity = 3.14159265\n\
         [[mesh]]\nfile = \"quad.obj\"\nmaterial = \"t\"\n",
    )
    .unwrap();
    let image = render(&dir.join("scene.toml"));
    // tan(fov/2) = 0.5 at distance 2: the quad fills the image; pixel (x, y) centre sits at
    // u = (x + 0.5) / 8, v = 1 - (y + 0.5) / 8. Pixels 1 and 6 are inside texel centres'
    // reach only partly: check pixels at exact texel centres (u, v = 0.25 or 0.75): none
    // fall there on an 8-pixel grid, so compare with bilinear interpolation in f64.
    let lin: Vec<[f32; 3]> = texels.iter().map(|t| t.map(srgb_to_linear)).collect();
    for y in 0..8 {
        for x in 0..8 {
            let (u, v) = ((x as f32 + 0.5) / 8.0, 1.0 - (y as f32 + 0.5) / 8.0);
            // Bilinear with repeat, texel centres at (i + 0.5) / 2.
            let px = u * 2.0 - 0.5;
            let py = (1.0 - v) * 2.0 - 0.5;
            let (x0, y0) = (px.floor(), py.floor());
            let (fx, fy) = (px - x0, py - y0);
            let at = |i: f32, j: f32| lin[((j as i32).rem_euclid(2) * 2 + (i as i32).rem_euclid(2)) as usize];
            for c in 0..3 {
                let top = at(x0, y0)[c] * (1.0 - fx) + at(x0 + 1.0, y0)[c] * fx;
                let bottom = at(x0, y0 + 1.0)[c] * (1.0 - fx) + at(x0 + 1.0, y0 + 1.0)[c] * fx;
                let expected = top * (1.0 - fy) + bottom * fy;
                let got = image.get(x, y)[c];
                assert!(
                    (got - expected).abs() < 2e-3 * expected.max(0.05),
                    "pixel ({x}, {y}) channel {c}: {got} vs {expected}"
                );
            }
        }
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn environment_images_are_linear_exr_or_srgb_png_and_oriented() {
    let dir = temp_dir("env");
    // EXR: linear; left half (u < 0.5) 2.0 red, right half 2.0 blue; scale 0.5.
    let (w, h) = (8, 4);
    let px: Vec<f32> = (0..w * h).flat_map(|i| if i % w < w / 2 { [2.0, 0.0, 0.0] } else { [0.0, 0.0, 2.0] }).collect();
    image::Rgb32FImage::from_raw(w, h, px).unwrap().save(dir.join("env.exr")).unwrap();
    let scene = |file: &str| {
        format!(
            "[camera]\neye = [0, 0, 0]\nlook_at = [0, 0, -1]\nfov = 60\nwidth = 16\nheight = 8\njitter = false\n\
             [render]\nenvironment = \"{file}\"\nenvironment_scale = 0.5\n"
        )
    };
    std::fs::write(dir.join("exr.toml"), scene("env.exr")).unwrap();
    let image = render(&dir.join("exr.toml"));
    // Looking along -z the image's centre column is straight ahead: left pixels see u < 0.5.
    for y in 0..8 {
        assert_eq!(image.get(2, y), [1.0, 0.0, 0.0], "left is red at full value (linear EXR, scale 0.5)");
        assert_eq!(image.get(13, y), [0.0, 0.0, 1.0], "right is blue");
    }
    // PNG: sRGB-decoded; one grey texel of 128 everywhere.
    image::RgbImage::from_pixel(4, 2, image::Rgb([128, 128, 128])).save(dir.join("env.png")).unwrap();
    std::fs::write(dir.join("png.toml"), scene("env.png")).unwrap();
    let image = render(&dir.join("png.toml"));
    let expected = 0.5 * srgb_to_linear(128);
    assert!(image.pixels.iter().flatten().all(|&c| (c - expected).abs() < 1e-6), "{:?} vs {expected}", image.pixels[0]);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn missing_and_bad_images_are_located_errors() {
    let dir = temp_dir("bad");
    let src = "[camera]\neye = [0, 0, 0]\nlook_at = [0, 0, -1]\nfov = 60\n[[material]]\nname = \"t\"\ntexture = \"nope.png\"\n";
    std::fs::write(dir.join("a.toml"), src).unwrap();
    let e = load_scene(&dir.join("a.toml")).unwrap_err().to_string();
    assert!(e.contains("a.toml:7:11: cannot read image") && e.contains("nope.png"), "{e}");
    std::fs::write(dir.join("junk.png"), b"not an image").unwrap();
    std::fs::write(dir.join("b.toml"), src.replace("nope.png", "junk.png")).unwrap();
    let e = load_scene(&dir.join("b.toml")).unwrap_err().to_string();
    assert!(e.contains("b.toml:7:11: cannot decode image"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn golden_textured() {
    common::assert_golden("textured", &common::render_example("textured.toml", 160, 120, 2), 0.02);
}

#[test]
fn instances_carry_their_meshs_texture_coordinates_mirrored_or_not() {
    // The textured quad of the test above, placed twice side by side, once mirrored in x and
    // once not: as instances it must look exactly as the same meshes baked into world space.
    let dir = temp_dir("inst");
    write_textured_quad(&dir);
    let scene = |kind: &str| {
        format!(
            "[camera]\neye = [0, 0, 4]\nlook_at = [0, 0, 0]\nfov = 35\nwidth = 48\nheight = 24\njitter = false\n\
             [[material]]\nname = \"t\"\ntexture = \"t.png\"\n\
             [[light]]\ntype = \"directional\"\ndirection = [0.2, -0.1, -1]\nintensity = 3\n\
             [[{kind}]]\nfile = \"quad.obj\"\nmaterial = \"t\"\ntransform = [{{ translate = [-1.1, 0, 0] }}]\n\
             [[{kind}]]\nfile = \"quad.obj\"\nmaterial = \"t\"\n\
             transform = [{{ scale = [-1, 1, 1] }}, {{ rotate = {{ axis = [0, 1, 0], degrees = 20 }} }}, {{ translate = [1.1, 0, 0] }}]\n"
        )
    };
    std::fs::write(dir.join("mesh.toml"), scene("mesh")).unwrap();
    std::fs::write(dir.join("inst.toml"), scene("instance")).unwrap();
    let (baked, inst) = (render(&dir.join("mesh.toml")), render(&dir.join("inst.toml")));
    let textured = baked.pixels.iter().filter(|p| p[0] != p[1] || p[1] != p[2]).count();
    assert!(textured > 400, "the quads cover the image with coloured texels ({textured} pixels)");
    for (k, (a, b)) in baked.pixels.iter().zip(&inst.pixels).enumerate() {
        for c in 0..3 {
            assert!((a[c] - b[c]).abs() < 1e-4, "pixel {k} channel {c}: baked {} instanced {}", a[c], b[c]);
        }
    }
    std::fs::remove_dir_all(dir).unwrap();
}
