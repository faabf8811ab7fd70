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

fn counts(light: usize, full: usize) -> usize {
    if heavy() {
        full
    } else {
        light
    }
}

/// The families 1, 2, 4 and 5, with or without spawned rays (family 8).
fn far_spheres(spawn: bool) -> Family {
    Family { spawn, ..extremes::far_spheres(counts(8, 100), counts(16, 200), 11) }
}

fn tiny_spheres(spawn: bool) -> Vec<Family> {
    [false, true]
        .into_iter()
        .map(|at_one| Family { spawn, ..extremes::tiny_spheres(counts(8, 100), counts(16, 200), 12, at_one) })
        .collect()
}

fn far_shapes(spawn: bool) -> Vec<Family> {
    let kinds: [fn(DAffine3) -> Obj; 8] = [
        |m| Obj::Shape { kind: ShapeKind::Box, m },
        |m| Obj::Shape { kind: ShapeKind::Disk, m },
        |m| Obj::Shape { kind: ShapeKind::Cylinder, m },
        |m| Obj::Shape { kind: ShapeKind::Cone, m },
        |m| Obj::Shape { kind: ShapeKind::Torus { major_radius: 1.0, minor_radius: 0.375 }, m },
        |m| Obj::Shape { kind: ShapeKind::Sphere, m: m * DAffine3::from_scale(DVec3::new(1.0, 0.5, 2.0)) },
        |m| Obj::Csg { m },
        extremes::box_triangles,
    ];
    let mut out = Vec::new();
    for rotated in [false, true] {
        for (i, make) in kinds.iter().enumerate() {
            let fam = extremes::far_shape(make, counts(24, 2000), 40 + i as u64, rotated);
            // A mirror ray may meet a torus again: no self-hit count there.
            let convex = !matches!(fam.objs[0], Obj::Shape { kind: ShapeKind::Torus { .. }, .. });
            out.push(Family { spawn: spawn && convex, ..fam });
        }
    }
    out
}

fn far_planes(spawn: bool) -> Family {
    Family { spawn, ..extremes::far_planes(counts(2, 8), counts(32, 1000), 13) }
}

#[test]
fn family_1_far_spheres() {
    check("far-spheres", &[far_spheres(false)], false);
}

#[test]
fn family_2_tiny_spheres() {
    check("tiny-spheres", &tiny_spheres(false), false);
}

#[test]
fn family_3_direction_scale_for_every_kind() {
    let step = if heavy() { 10 } else { 20 };
    let ks: Vec<i32> = std::iter::once(0).chain((-100..=100).step_by(step).filter(|&k| k != 0)).collect();
    let m = DAffine3::from_translation(DVec3::new(0.25, -0.5, 0.125));
    let families: Vec<Family> = extremes::every_kind(m)
        .into_iter()
        .enumerate()
        .map(|(i, obj)| extremes::direction_scale(obj, counts(8, 100), &ks, 30 + i as u64))
        .collect();
    check("direction-scale", &families, false);
}

#[test]
fn family_4_unit_shapes_at_a_million() {
    check("far-shapes", &far_shapes(false), false);
}

#[test]
fn family_5_planes_seen_from_just_above() {
    check("planes", &[far_planes(false)], false);
}

#[test]
fn family_6_grazing_rays_on_every_face_kind() {
    check("grazing", &extremes::grazing(counts(16, 1000), 14), false);
}

#[test]
fn family_7_needle_and_sliver_triangles() {
    check("needles", &extremes::needles(counts(8, 100), counts(8, 100), 15), false);
}

#[test]
fn family_8_self_hits_at_the_extremes() {
    let mut families = vec![far_spheres(true)];
    families.extend(tiny_spheres(true));
    families.extend(far_shapes(true).into_iter().filter(|f| f.spawn));
    families.push(far_planes(true));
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
