//! Renders checked against closed-form radiance: a diffuse plane under a point light.

mod common;

use raywave::render::{RenderOptions, Renderer};
use raywave::scene::LightKind;

#[test]
fn diffuse_plane_under_point_light() {
    let ctx = common::context();
    let scene = common::scene("analytic_plane.toml");
    let mut renderer = Renderer::new(&ctx, &scene, Default::default()).unwrap();
    let (image, _) = renderer.render(&RenderOptions::from_scene(&scene)).unwrap();

    let LightKind::Point { position } = scene.lights[0].kind else { panic!("a point light") };
    let light = position.as_dvec3();
    let intensity = scene.lights[0].intensity.x as f64;
    let albedo = scene.materials[0].albedo.x as f64;
    let sphere = &scene.spheres[0];
    let (center, radius) = (sphere.center.as_dvec3(), sphere.radius as f64);
    let (mut lit, mut shadowed) = (0, 0);
    for y in (0..scene.camera.height).step_by(7) {
        for x in (0..scene.camera.width).step_by(7) {
            let (o, d) = common::pixel_ray(&scene, x, y);
            let t = -o.y / d.y; // the plane y = 0
            let p = o + t * d;
            // Pixels that see the sphere, or whose plane point is near the shadow's edge, are skipped.
            let oc = o - center;
            if oc.dot(d).powi(2) - (oc.length_squared() - radius * radius) > -1e-2 {
                continue;
            }
            let to_light = light - p;
            let dist = to_light.length();
            let w = to_light / dist;
            let pc = p - center;
            let b = pc.dot(w);
            let closest = (pc - b * w).length();
            let blocked = b < 0.0 && closest < radius;
            if (closest - radius).abs() < 0.02 && b < 0.0 {
                continue;
            }
            let got = image.get(x, y);
            if blocked {
                assert_eq!(got, [0.0; 3], "pixel ({x}, {y}) is in the sphere's shadow");
                shadowed += 1;
            } else {
                let cos = w.y;
                let expected = albedo / std::f64::consts::PI * intensity * cos / (dist * dist);
                for c in got {
                    let rel = ((c as f64) - expected).abs() / expected;
                    assert!(
                        rel < 1e-3,
                        "pixel ({x}, {y}): radiance {c}, expected {expected} (relative error {rel:.2e})"
                    );
                }
                lit += 1;
            }
        }
    }
    assert!(lit > 3000 && shadowed > 20, "checked {lit} lit and {shadowed} shadowed pixels");
    common::assert_no_validation_errors();
}
