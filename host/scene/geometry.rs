//! The geometry side of the scene file: `transform` lists and the analytic shape tables
//! (`[[disk]]`, `[[box]]`, `[[cylinder]]`, `[[cone]]`, `[[torus]]`), parsed with spans
//! and validated like the rest of [`super::file`] (format: `docs/scene-format.md`).
//!
//! Transforms are composed in f64 and checked there: a singular or nearly singular
//! linear part, a projective last row, or a matrix (or its inverse) beyond the range of
//! 32-bit floats is an error at the offending value.

use super::syntax::{number, vec3, Number, OneOrThree, Source, Vector};
use super::{Shape, ShapeKind};
use crate::error::Result;
use glam::{DAffine3, DMat3, DVec3, Vec3};
use serde::Deserialize;
use toml::Spanned;

/// A `transform` value: a list of steps applied in order (the first one first).
pub(super) type TransformList = Spanned<Vec<Spanned<TransformStep>>>;

/// One step of a `transform` list: an inline table with exactly one key.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "snake_case")]
pub(super) enum TransformStep {
    /// `{ translate = [x, y, z] }`
    Translate(Vector),
    /// `{ rotate = { axis = [x, y, z], degrees = a } }` or `{ rotate = { euler_degrees = [x, y, z] } }`
    Rotate(Spanned<RotateTable>),
    /// `{ scale = s }` or `{ scale = [x, y, z] }`
    Scale(Spanned<OneOrThree>), // uniform, or per axis
    /// `{ matrix = [[m00, m01, m02, m03], ..., [0, 0, 0, 1]] }`: row-major, acting on
    /// column vectors (p' = M p), so the translation is the last column. Boxed: it is
    /// much larger than the other steps.
    Matrix(Box<Spanned<[Spanned<[Number; 4]>; 4]>>),
}

/// The table of a `rotate` step: `axis` with `degrees` (right-handed: counter-clockwise
/// seen from the tip of the axis), or `euler_degrees` (about x, then y, then z, each
/// about the fixed world axes: R = Rz Ry Rx).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RotateTable {
    axis: Option<Vector>,
    degrees: Option<Number>,
    euler_degrees: Option<Vector>,
}

/// Columns of a linear map that are (nearly) linearly dependent: |det| below this times
/// the product of the column lengths (a scale-free test: any rotation and any per-axis
/// scale pass with 1, a shear of 1000 : 1 still passes).
const SINGULAR_RATIO: f64 = 1e-6;

fn is_singular(m: &DMat3) -> bool {
    let norms = m.x_axis.length() * m.y_axis.length() * m.z_axis.length();
    let det = m.determinant();
    !(det.is_finite() && norms.is_finite() && det.abs() > SINGULAR_RATIO * norms)
}

fn dvec3(v: &Vector) -> DVec3 {
    vec3(v).as_dvec3()
}

/// One step as an affine map, or an error at the offending value.
fn step(step: &Spanned<TransformStep>, source: &Source) -> Result<DAffine3> {
    Ok(match step.get_ref() {
        TransformStep::Translate(v) => DAffine3::from_translation(dvec3(v)),
        TransformStep::Rotate(rotate) => {
            let table = rotate.get_ref();
            match (&table.axis, &table.degrees, &table.euler_degrees) {
                (Some(axis), Some(degrees), None) => {
                    let unit = dvec3(axis).normalize_or_zero();
                    if unit == DVec3::ZERO {
                        return Err(source.error(axis.span(), "rotation axis must be non-zero"));
                    }
                    DAffine3::from_axis_angle(unit, (number(degrees) as f64).to_radians())
                }
                (None, None, Some(euler)) => {
                    let a = dvec3(euler) * (std::f64::consts::PI / 180.0);
                    let r = DMat3::from_rotation_z(a.z) * DMat3::from_rotation_y(a.y) * DMat3::from_rotation_x(a.x);
                    DAffine3::from_mat3(r)
                }
                (Some(_), None, None) => {
                    return Err(source.error(rotate.span(), "rotate with `axis` needs `degrees`"));
                }
                (None, Some(_), None) => {
                    return Err(source.error(rotate.span(), "rotate with `degrees` needs `axis`"));
                }
                (None, None, None) => {
                    let msg = "rotate needs `axis` and `degrees`, or `euler_degrees`";
                    return Err(source.error(rotate.span(), msg));
                }
                (_, _, Some(euler)) => {
                    let msg = "rotate takes either `axis` and `degrees` or `euler_degrees`, not both";
                    return Err(source.error(euler.span(), msg));
                }
            }
        }
        TransformStep::Scale(scale) => match scale.get_ref() {
            OneOrThree::One(s) => {
                if *s == 0.0 {
                    return Err(source.error(scale.span(), "scale must be non-zero, got 0"));
                }
                DAffine3::from_scale(DVec3::splat(*s as f64))
            }
            OneOrThree::Three(xyz) => {
                if let Some(zero) = xyz.iter().find(|c| number(c) == 0.0) {
                    return Err(source.error(zero.span(), "scale components must be non-zero, got 0"));
                }
                DAffine3::from_scale(DVec3::new(number(&xyz[0]) as f64, number(&xyz[1]) as f64, number(&xyz[2]) as f64))
            }
        },
        TransformStep::Matrix(rows) => {
            let m: Vec<[f64; 4]> =
                rows.get_ref().iter().map(|row| row.get_ref().each_ref().map(|c| number(c) as f64)).collect();
            let last = &rows.get_ref()[3];
            if m[3] != [0.0, 0.0, 0.0, 1.0] {
                let msg = "the last row of a matrix must be [0, 0, 0, 1] (projective transforms are not supported)";
                return Err(source.error(last.span(), msg));
            }
            let col = |j: usize| DVec3::new(m[0][j], m[1][j], m[2][j]);
            let linear = DMat3::from_cols(col(0), col(1), col(2));
            if is_singular(&linear) {
                let msg = format!("matrix is singular (determinant {:e})", linear.determinant());
                return Err(source.error(rows.span(), msg));
            }
            DAffine3 { matrix3: linear, translation: col(3) }
        }
    })
}

/// The object-to-world map of an optional `transform` list (identity without one),
/// validated: invertible, and both it and its inverse representable in f32.
pub(super) fn transform(list: Option<&TransformList>, source: &Source) -> Result<DAffine3> {
    let Some(list) = list else { return Ok(DAffine3::IDENTITY) };
    let mut m = DAffine3::IDENTITY;
    for s in list.get_ref() {
        m = step(s, source)? * m;
    }
    check_transform(&m, list.span(), source)?;
    Ok(m)
}

/// Whether every entry of `m` and of its inverse is finite as an f32.
pub(super) fn check_transform(m: &DAffine3, span: std::ops::Range<usize>, source: &Source) -> Result<()> {
    match transform_problem(m) {
        Some(msg) => Err(source.error(span, msg)),
        None => Ok(()),
    }
}

/// What is wrong with an object-to-world map, if anything: singular, or it or its
/// inverse beyond the range of 32-bit floats (the checks of `check_transform`).
pub(super) fn transform_problem(m: &DAffine3) -> Option<String> {
    if is_singular(&m.matrix3) {
        return Some(format!("transform is singular (determinant {:e} of its linear part)", m.matrix3.determinant()));
    }
    let fits = |a: &DAffine3| a.to_cols_array().iter().all(|&x| (x as f32).is_finite());
    if !fits(m) || !fits(&m.inverse()) {
        return Some("transform is outside the range of 32-bit floats".into());
    }
    None
}

/// Applies `m` to a point, or says that the result is beyond f32 range.
pub(super) fn point_in_range(m: &DAffine3, p: Vec3) -> Option<Vec3> {
    let q = m.transform_point3(p.as_dvec3()).as_vec3();
    q.is_finite().then_some(q)
}

/// `[[disk]]`, `[[cylinder]]`, `[[cone]]`: the canonical shape, placed by `transform`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ShapeTable {
    material: Spanned<String>,
    transform: Option<TransformList>,
}

/// `[[box]]`: [-1, 1]^3, or [min, max] when given (before `transform`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct BoxTable {
    min: Option<Vector>,
    max: Option<Vector>,
    material: Spanned<String>,
    transform: Option<TransformList>,
}

/// `[[torus]]`: around the y axis, before `transform`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct TorusTable {
    major_radius: Number,
    minor_radius: Number,
    material: Spanned<String>,
    transform: Option<TransformList>,
}

/// The scene file's analytic shape tables.
pub(super) struct ShapeTables<'a> {
    pub disk: &'a [ShapeTable],
    pub boxes: &'a [BoxTable],
    pub cylinder: &'a [ShapeTable],
    pub cone: &'a [ShapeTable],
    pub torus: &'a [TorusTable],
}

/// Converts the shape tables into `Shape`s, in the documented order (disks, boxes,
/// cylinders, cones, tori, each in file order); `material` resolves material names.
pub(super) fn shapes(
    tables: &ShapeTables,
    source: &Source,
    material: &dyn Fn(&Spanned<String>) -> Result<u32>,
) -> Result<Vec<Shape>> {
    let mut out = Vec::new();
    let simple = |kind: ShapeKind, t: &ShapeTable| -> Result<Shape> {
        Ok(Shape { kind, transform: transform(t.transform.as_ref(), source)?, material: material(&t.material)? })
    };
    for t in tables.disk {
        out.push(simple(ShapeKind::Disk, t)?);
    }
    for t in tables.boxes {
        let placement = match (&t.min, &t.max) {
            (None, None) => DAffine3::IDENTITY,
            (Some(min), Some(max)) => {
                let (lo, hi) = (min.get_ref(), max.get_ref());
                for k in 0..3 {
                    if number(&hi[k]) <= number(&lo[k]) {
                        let msg = format!(
                            "box max must exceed min in every component, got max {} <= min {}",
                            number(&hi[k]),
                            number(&lo[k])
                        );
                        return Err(source.error(hi[k].span(), msg));
                    }
                }
                let (lo, hi) = (dvec3(min), dvec3(max));
                DAffine3::from_scale_rotation_translation((hi - lo) * 0.5, glam::DQuat::IDENTITY, (lo + hi) * 0.5)
            }
            (Some(min), None) => return Err(source.error(min.span(), "box `min` needs `max`")),
            (None, Some(max)) => return Err(source.error(max.span(), "box `max` needs `min`")),
        };
        let m = transform(t.transform.as_ref(), source)? * placement;
        let span = t.transform.as_ref().map(|l| l.span()).or(t.min.as_ref().map(|v| v.span())).unwrap_or(0..0);
        check_transform(&m, span, source)?;
        out.push(Shape { kind: ShapeKind::Box, transform: m, material: material(&t.material)? });
    }
    for t in tables.cylinder {
        out.push(simple(ShapeKind::Cylinder, t)?);
    }
    for t in tables.cone {
        out.push(simple(ShapeKind::Cone, t)?);
    }
    for t in tables.torus {
        let (major, minor) = (number(&t.major_radius), number(&t.minor_radius));
        if major <= 0.0 {
            return Err(source.error(t.major_radius.span(), format!("major_radius must be > 0, got {major}")));
        }
        if !(minor > 0.0 && minor < major) {
            let msg = format!("minor_radius must be > 0 and < major_radius ({major}), got {minor}");
            return Err(source.error(t.minor_radius.span(), msg));
        }
        let kind = ShapeKind::Torus { major_radius: major, minor_radius: minor };
        out.push(Shape { kind, transform: transform(t.transform.as_ref(), source)?, material: material(&t.material)? });
    }
    Ok(out)
}

/// A `[[sphere]]` with a transform: the unit sphere placed by
/// `transform * translate(center) * scale(radius)`.
pub(super) fn transformed_sphere(sphere: &super::Sphere, list: &TransformList, source: &Source) -> Result<Shape> {
    let placement =
        DAffine3::from_translation(sphere.center.as_dvec3()) * DAffine3::from_scale(DVec3::splat(sphere.radius as f64));
    let m = transform(Some(list), source)? * placement;
    check_transform(&m, list.span(), source)?;
    Ok(Shape { kind: ShapeKind::Sphere, transform: m, material: sphere.material })
}

/// A plane with its transform baked in: the point moved by M, the normal by M^-T.
pub(super) fn transformed_plane(
    plane: super::Plane,
    list: &Option<TransformList>,
    source: &Source,
) -> Result<super::Plane> {
    let Some(l) = list else { return Ok(plane) };
    let m = transform(Some(l), source)?;
    let normal = (m.matrix3.inverse().transpose() * plane.normal.as_dvec3()).normalize().as_vec3();
    match point_in_range(&m, plane.point) {
        Some(point) if normal.is_finite() => Ok(super::Plane { point, normal, ..plane }),
        _ => Err(source.error(l.span(), "the transformed plane is outside the range of 32-bit floats")),
    }
}

/// A mesh with its transform baked into the vertices. A transform that mirrors
/// (negative determinant) also reverses each triangle's winding, so that the front
/// (counter-clockwise) side stays the same side of the surface.
pub(super) fn transformed_mesh(
    mut mesh: super::Mesh,
    list: &Option<TransformList>,
    source: &Source,
) -> Result<super::Mesh> {
    let Some(l) = list else { return Ok(mesh) };
    let m = transform(Some(l), source)?;
    for p in &mut mesh.positions {
        *p = point_in_range(&m, *p)
            .ok_or_else(|| source.error(l.span(), "the transformed mesh is outside the range of 32-bit floats"))?;
    }
    if m.matrix3.determinant() < 0.0 {
        for t in &mut mesh.indices {
            t.swap(1, 2);
        }
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use crate::error::Error;
    use crate::scene::{parse_scene, Scene, ShapeKind};
    use glam::{DVec3, Vec3};
    use std::path::Path;

    /// Lines 1-7: camera and a material "a"; the object under test starts on line 8.
    const HEAD: &str =
        "[camera]\neye = [0, 1, 5]\nlook_at = [0, 0, 0]\nfov = 45\n[[material]]\nname = \"a\"\nalbedo = [1, 1, 1]\n";

    fn parse(body: &str) -> crate::error::Result<Scene> {
        parse_scene(&format!("{HEAD}{body}"), Path::new("/scenes/test.toml"))
    }

    fn assert_error(body: &str, expected: &str) {
        match parse(body) {
            Err(Error::Scene { line, col, msg, .. }) => assert_eq!(format!("{line}:{col}: {msg}"), expected, "{body}"),
            other => panic!("expected a scene error for {body}, got {other:?}"),
        }
    }

    fn close(a: DVec3, b: DVec3) -> bool {
        (a - b).length() < 1e-9 * (1.0 + b.length())
    }

    #[test]
    fn transform_steps_apply_in_order() {
        let scene = parse(
            "[[box]]\nmaterial = \"a\"\ntransform = [{ scale = [1, 2, 3] }, \
             { rotate = { axis = [0, 0, 1], degrees = 90 } }, { translate = [10, 0, 0] }]\n",
        )
        .unwrap();
        let m = scene.shapes[0].transform;
        // x -> (1, 0, 0) -> rotated to (0, 1, 0) -> (10, 1, 0).
        assert!(close(m.transform_point3(DVec3::X), DVec3::new(10.0, 1.0, 0.0)));
        assert!(close(m.transform_point3(DVec3::Y), DVec3::new(8.0, 0.0, 0.0)));
        assert!(close(m.transform_point3(DVec3::Z), DVec3::new(10.0, 0.0, 3.0)));
        // Euler: x first, then y, then z (fixed axes): y -> (x 90) z -> (y 90) x.
        let scene =
            parse("[[disk]]\nmaterial = \"a\"\ntransform = [{ rotate = { euler_degrees = [90, 90, 0] } }]\n").unwrap();
        assert!(close(scene.shapes[0].transform.transform_vector3(DVec3::Y), DVec3::X));
        // A row-major matrix acting on column vectors; uniform scale.
        let scene = parse(
            "[[cylinder]]\nmaterial = \"a\"\ntransform = [{ matrix = [[0, -1, 0, 1], [1, 0, 0, 2], [0, 0, 1, 3], \
             [0, 0, 0, 1]] }, { scale = 2 }]\n",
        )
        .unwrap();
        assert!(close(scene.shapes[0].transform.transform_point3(DVec3::X), DVec3::new(2.0, 6.0, 6.0)));
    }

    #[test]
    fn box_min_max_and_torus_radii() {
        let scene = parse(
            "[[box]]\nmin = [0, 0, 0]\nmax = [2, 4, 6]\nmaterial = \"a\"\n\
             [[torus]]\nmajor_radius = 2\nminor_radius = 0.5\nmaterial = \"a\"\n",
        )
        .unwrap();
        let m = scene.shapes[0].transform;
        assert!(close(m.transform_point3(DVec3::splat(-1.0)), DVec3::ZERO));
        assert!(close(m.transform_point3(DVec3::ONE), DVec3::new(2.0, 4.0, 6.0)));
        assert_eq!(scene.shapes[1].kind, ShapeKind::Torus { major_radius: 2.0, minor_radius: 0.5 });
    }

    #[test]
    fn transformed_spheres_planes_and_meshes() {
        let scene = parse(
            "[[sphere]]\ncenter = [1, 0, 0]\nradius = 2\nmaterial = \"a\"\ntransform = [{ scale = [1, 3, 1] }]\n\
             [[sphere]]\ncenter = [0, 0, 0]\nradius = 1\nmaterial = \"a\"\n\
             [[plane]]\npoint = [0, 0, 0]\nnormal = [0, 1, 0]\nmaterial = \"a\"\n\
             transform = [{ rotate = { axis = [1, 0, 0], degrees = 90 } }, { translate = [0, 0, 5] }]\n\
             [[triangles]]\nvertices = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]\nmaterial = \"a\"\ntransform = [{ scale = [-1, 1, 1] }]\n\
             [[cone]]\nmaterial = \"a\"\n",
        )
        .unwrap();
        // The transformed sphere is the first shape (ids after the meshes), the plain one stays.
        assert_eq!(scene.spheres.len(), 1);
        assert_eq!(scene.shapes.len(), 2);
        assert_eq!((scene.shapes[0].kind, scene.shapes[1].kind), (ShapeKind::Sphere, ShapeKind::Cone));
        assert!(close(scene.shapes[0].transform.transform_point3(DVec3::Y), DVec3::new(1.0, 6.0, 0.0)));
        assert_eq!(scene.object_id(crate::scene::ObjectRef::Shape(0)), 3);
        let plane = &scene.planes[0];
        assert!((plane.normal - Vec3::Z).length() < 1e-6 && (plane.point - Vec3::new(0.0, 0.0, 5.0)).length() < 1e-6);
        // Mirrored: the vertices move and the winding flips, so the front stays in front.
        let mesh = &scene.meshes[0];
        assert_eq!(mesh.positions[1], Vec3::new(-1.0, 0.0, 0.0));
        assert_eq!(mesh.indices[0], [0, 2, 1]);
    }

    #[test]
    fn transform_errors() {
        let disk = |transform: &str| format!("[[disk]]\nmaterial = \"a\"\ntransform = {transform}\n");
        assert_error(&disk("[{ scale = 0 }]"), "10:24: scale must be non-zero, got 0");
        assert_error(&disk("[{ scale = [1, 0.0, 1] }]"), "10:28: scale components must be non-zero, got 0");
        assert_error(
            &disk("[{ rotate = { axis = [0, 0, 0], degrees = 5 } }]"),
            "10:34: rotation axis must be non-zero",
        );
        assert_error(&disk("[{ rotate = { axis = [0, 1, 0] } }]"), "10:25: rotate with `axis` needs `degrees`");
        assert_error(&disk("[{ rotate = { degrees = 5 } }]"), "10:25: rotate with `degrees` needs `axis`");
        assert_error(&disk("[{ rotate = {} }]"), "10:25: rotate needs `axis` and `degrees`, or `euler_degrees`");
        let both = "rotate takes either `axis` and `degrees` or `euler_degrees`, not both";
        assert_error(
            &disk("[{ rotate = { axis = [0, 1, 0], degrees = 5, euler_degrees = [1, 2, 3] } }]"),
            &format!("10:74: {both}"),
        );
        let singular = "[{ matrix = [[1, 0, 0, 0], [0, 1, 0, 0], [1, 1, 0, 0], [0, 0, 0, 1]] }]";
        assert_error(&disk(singular), "10:25: matrix is singular (determinant 0e0)");
        let projective = "[{ matrix = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]] }]";
        let msg = "the last row of a matrix must be [0, 0, 0, 1] (projective transforms are not supported)";
        assert_error(&disk(projective), &format!("10:68: {msg}"));
        assert_error(
            &disk("[{ matrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]] }]"),
            "10:26: invalid length 3, expected an array of length 4",
        );
        assert_error(&disk("[{ scale = nan }]"), "10:24: expected a finite number, found nan");
        assert_error(&disk("[{ translate = [0, inf, 0] }]"), "10:32: expected a finite number, found inf");
        // Each step alone is fine; together they leave f32's range (or collapse).
        assert_error(
            &disk("[{ scale = 1e30 }, { scale = 1e30 }]"),
            "10:13: transform is outside the range of 32-bit floats",
        );
        let collapse = "[{ scale = [1, 1e-30, 1] }, { scale = [1, 1e-30, 1] }]";
        assert!(matches!(parse(&disk(collapse)), Err(Error::Scene { line: 10, col: 13, .. })));
        assert!(parse(&disk("[{ shear = 1 }]")).is_err());
        assert!(parse(&disk("[{ scale = 1, translate = [0, 0, 0] }]")).is_err());
        assert!(parse(&disk("[]")).is_ok());
    }

    #[test]
    fn shape_table_errors() {
        let torus = |major: &str, minor: &str| {
            format!("[[torus]]\nmajor_radius = {major}\nminor_radius = {minor}\nmaterial = \"a\"\n")
        };
        assert_error(&torus("0", "0.5"), "9:16: major_radius must be > 0, got 0");
        assert_error(&torus("1", "1"), "10:16: minor_radius must be > 0 and < major_radius (1), got 1");
        assert_error(&torus("1", "-0.1"), "10:16: minor_radius must be > 0 and < major_radius (1), got -0.1");
        let bad_box = "[[box]]\nmin = [0, 0, 0]\nmax = [1, 0, 1]\nmaterial = \"a\"\n";
        assert_error(bad_box, "10:11: box max must exceed min in every component, got max 0 <= min 0");
        assert_error("[[box]]\nmin = [0, 0, 0]\nmaterial = \"a\"\n", "9:7: box `min` needs `max`");
        assert_error("[[cone]]\nmaterial = \"b\"\n", "9:12: unknown material \"b\" (defined: a)");
        let unknown = "[[cylinder]]\nmaterial = \"a\"\nradius = 2\n";
        assert_error(unknown, "10:1: unknown field `radius`, expected `material` or `transform`");
    }
}
