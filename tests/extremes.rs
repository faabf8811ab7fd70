//! Exact at the extremes (issue 11): each family of `raywave::measure::extremes` traced in
//! f32 and in f64 and scored against its higher-precision reference, beside the textbook
//! formulas in f32 on the CPU. Each family is its own test; each asserts the issue's goal
//! for both tracer modes: 0 in every column except the rays the reference proves
//! ambiguous, no NaN, and no refusal (f64 must cover every shape kind). Default counts fit
//! CI; RAYWAVE_HEAVY=1 runs large counts. With RAYWAVE_REPORT=docs/robustness.md each test
//! rewrites its table in that file (between `<!-- extremes-NAME -->` and
//! `<!-- /extremes-NAME -->`, inside the `extremes` section):
//!
//! ```sh
//! RAYWAVE_NO_CACHE=1 RAYWAVE_REPORT=docs/robustness.md cargo test --test extremes
//! ```

mod common;

use common::{heavy, report};
use glam::{DAffine3, DVec3, Vec3};
use raywave::measure::extremes::{self, Family, Mode, Obj, Score};
use raywave::scene::ShapeKind;
use raywave::Ray;

/// Scores every family in every mode, writes the section `extremes-NAME`, and fails
/// (listing each family and mode that misses the goal, with example rays) unless both
/// tracer modes meet it on every family. With `self_hits_only`, only the self-hit count
/// (and NaN in spawned rays) is asserted.
fn check(name: &str, families: &[Family], self_hits_only: bool) {
    let ctx = common::context();
    let mut table = extremes::table_header();
    let mut failures = Vec::new();
    for fam in families {
        let scores: Vec<(Mode, Score)> = Mode::ALL.iter().map(|&m| (m, extremes::score(&ctx, fam, m))).collect();
        table.push_str(&extremes::table_rows(&fam.name, &scores));
        for (mode, s) in &scores {
            if *mode == Mode::Naive {
                continue;
            }
            let failed = if self_hits_only {
                s.refused.is_some() || s.self_hits.unwrap_or(0) + s.nan > 0
            } else {
                !extremes::meets_goal(s)
            };
            if failed {
                let why = s.refused.clone().unwrap_or_else(|| {
                    format!(
                        "{} wrong hit/miss, {} t off, {} wrong object, {} normals off, {} NaN, {:?} self-hits, {:?} differ from k = 0 (of {}, {} ambiguous)",
                        s.wrong_hit_miss, s.t_off, s.wrong_object, s.normal_off, s.nan, s.self_hits, s.scale_differs, s.rays, s.ambiguous
                    )
                });
                let ks =
                    if s.differing_ks.is_empty() { String::new() } else { format!(" (by k: {:?})", s.differing_ks) };
                failures.push(format!("{} in {}: {why}{ks}\n    {}", fam.name, mode.name(), s.examples.join("\n    ")));
            }
        }
    }
    report(&format!("extremes-{name}"), &table);
    common::assert_no_validation_errors();
    assert!(failures.is_empty(), "{} family/mode pairs miss the goal:\n{}", failures.len(), failures.join("\n"));
}

fn suite(spawn: bool) -> extremes::Suite {
    extremes::Suite::new(heavy(), spawn)
}

#[test]
fn family_1_far_spheres() {
    check("far-spheres", &[suite(false).far_spheres], false);
}

#[test]
fn family_2_tiny_spheres() {
    check("tiny-spheres", &suite(false).tiny_spheres, false);
}

#[test]
fn family_3_direction_scale_for_every_kind() {
    check("direction-scale", &suite(false).direction_scale, false);
}

#[test]
fn family_4_unit_shapes_at_a_million() {
    check("far-shapes", &suite(false).far_shapes, false);
}

#[test]
fn family_5_planes_seen_from_just_above() {
    check("planes", &[suite(false).planes], false);
}

#[test]
fn family_6_grazing_rays_on_every_face_kind() {
    check("grazing", &suite(false).grazing, false);
}

#[test]
fn family_7_needle_and_sliver_triangles() {
    check("needles", &suite(false).needles, false);
}

#[test]
fn family_8_self_hits_at_the_extremes() {
    let s = suite(true);
    let mut families = vec![s.far_spheres];
    families.extend(s.tiny_spheres);
    families.extend(s.far_shapes.into_iter().filter(|f| f.spawn));
    families.push(s.planes);
    check("self-hits", &families, true);
}

fn ray(o: DVec3, d: DVec3) -> Ray {
    common::to_ray(o, d)
}

/// The reference and the naive formulas on cases decided by hand (CPU only).
#[test]
fn the_reference_agrees_with_simple_cases() {
    let objs = [Obj::Sphere { c: Vec3::new(1e7, 0.0, 0.0), r: 1.0 }];
    let e = extremes::expected(&objs, 0, &ray(DVec3::new(1e7 - 3.0, 0.0, 0.0), DVec3::X), Mode::F32);
    assert!(!e.ambiguous);
    let h = e.hit.unwrap();
    assert_eq!((h.t, h.normal), (2.0, -DVec3::X));
    let b = [Obj::Shape { kind: ShapeKind::Box, m: DAffine3::from_translation(DVec3::new(1e6, 0.0, 0.0)) }];
    let h = extremes::expected(&b, 0, &ray(DVec3::new(1e6, 5.0, 0.5), -DVec3::Y), Mode::F32).hit.unwrap();
    assert_eq!((h.t, h.normal), (4.0, DVec3::Y));
    // Exactly through the box's edge: the reference cannot tell the faces apart.
    assert!(extremes::expected(&b, 0, &ray(DVec3::new(1e6 + 1.0, 5.0, 1.0), -DVec3::Y), Mode::F32).ambiguous);
    let n = extremes::naive(&b, &ray(DVec3::new(1e6, 5.0, 0.5), -DVec3::Y), 0.0).unwrap().unwrap();
    assert_eq!((n.2, n.3), (4.0, Vec3::Y));
    // A plane 1e-7 below the origin, straight down: t = 1e-7 exactly (as f32 inputs).
    let p = [Obj::Plane { p: Vec3::new(1e6, 0.0, 0.0), n: Vec3::Y }];
    let h = extremes::expected(&p, 0, &ray(DVec3::new(1e6, 1e-7, 0.0), -DVec3::Y), Mode::F32).hit.unwrap();
    assert_eq!(h.t, 1e-7f32 as f64);
}

/// Rays aimed at each kind's object hit it in the reference, with finite unit normals.
#[test]
fn aimed_rays_hit_every_kind_in_the_reference() {
    for obj in extremes::every_kind(DAffine3::IDENTITY) {
        let mut rng = extremes::Rng::new(3);
        let objs = std::slice::from_ref(&obj);
        let mut hits = 0;
        for _ in 0..50 {
            let o = rng.unit() * 4.0;
            let p = extremes::aim_at(&obj, &mut rng);
            if let Some(h) = extremes::expected(objs, 0, &ray(o, p - o), Mode::F32).hit {
                hits += 1;
                assert!(h.t.is_finite() && h.normal.is_normalized(), "{}: {h:?}", obj.kind_name());
            }
        }
        assert!(hits >= 40, "{}: {hits} of 50 aimed rays hit", obj.kind_name());
    }
}
