//! `[[csg]]` tables: a CSG tree written as nested inline tables (format:
//! `docs/scene-format.md`). Every node is either a set operation (`op` with `left` and
//! `right`) or a closed shape (`shape`), and may carry a `transform` applied to its whole
//! subtree. Trees whose worst case needs more than [`CSG_MAX_SPANS`] ray-interval spans
//! in some node are an error at that node's `op`. Also `[[blob]]` tables (metaballs).

use super::geometry::{transform, TransformList};
use super::syntax::{number, vec3, Number, Source, Vector};
use super::{Ball, Blob, Csg, CsgNode, CsgOp, ShapeKind, CSG_MAX_SPANS};
use crate::error::Result;
use glam::{DAffine3, DQuat, DVec3};
use serde::Deserialize;
use toml::Spanned;

/// A node of a `[[csg]]` tree (the top-level table also names the `material`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct CsgTable {
    op: Option<Spanned<String>>,
    left: Option<Box<Spanned<CsgTable>>>,
    right: Option<Box<Spanned<CsgTable>>>,
    shape: Option<Spanned<String>>,
    center: Option<Vector>,       // sphere
    radius: Option<Number>,       // sphere
    min: Option<Vector>,          // box
    max: Option<Vector>,          // box
    major_radius: Option<Number>, // torus
    minor_radius: Option<Number>, // torus
    material: Option<Spanned<String>>,
    transform: Option<TransformList>,
}

/// Converts the `[[csg]]` tables; `material` resolves material names.
pub(super) fn csgs(
    tables: &[Spanned<CsgTable>],
    source: &Source,
    material: &dyn Fn(&Spanned<String>) -> Result<u32>,
) -> Result<Vec<Csg>> {
    tables
        .iter()
        .map(|t| {
            let Some(name) = &t.get_ref().material else {
                return Err(source.error(t.span(), "a [[csg]] table needs a `material`"));
            };
            let root = node(t, DAffine3::IDENTITY, source, true)?;
            Ok(Csg { root, material: material(name)? })
        })
        .collect()
}

fn node(table: &Spanned<CsgTable>, parent: DAffine3, source: &Source, top: bool) -> Result<CsgNode> {
    let t = table.get_ref();
    let span = table.span();
    if !top {
        if let Some(m) = &t.material {
            return Err(source.error(m.span(), "`material` goes on the top-level [[csg]] table only"));
        }
    }
    let m = parent * transform(t.transform.as_ref(), source)?;
    match (&t.op, &t.shape) {
        (Some(op), None) => {
            let kind = match op.get_ref().as_str() {
                "union" => CsgOp::Union,
                "intersection" => CsgOp::Intersection,
                "difference" => CsgOp::Difference,
                other => {
                    let msg = format!("unknown CSG op \"{other}\" (expected union, intersection or difference)");
                    return Err(source.error(op.span(), msg));
                }
            };
            for (name, v) in [("center", t.center.is_some()), ("radius", t.radius.is_some()), ("min", t.min.is_some())]
                .into_iter()
                .chain([("max", t.max.is_some()), ("major_radius", t.major_radius.is_some())])
                .chain([("minor_radius", t.minor_radius.is_some())])
            {
                if v {
                    return Err(source.error(op.span(), format!("`{name}` belongs to a shape, not to an op node")));
                }
            }
            let (Some(left), Some(right)) = (&t.left, &t.right) else {
                return Err(source.error(op.span(), "a CSG op needs both `left` and `right`"));
            };
            let n = CsgNode::Op {
                op: kind,
                left: Box::new(node(left, m, source, false)?),
                right: Box::new(node(right, m, source, false)?),
            };
            let spans = n.max_spans();
            if spans > CSG_MAX_SPANS {
                let msg = format!(
                    "this CSG node can need {spans} ray-interval spans, more than the {CSG_MAX_SPANS} the GPU keeps \
                     per node (a torus counts 2, other shapes 1; a union or difference adds its children's counts, \
                     an intersection adds them minus 1)"
                );
                return Err(source.error(op.span(), msg));
            }
            Ok(n)
        }
        (None, Some(shape)) => {
            if t.left.is_some() || t.right.is_some() {
                return Err(source.error(shape.span(), "a shape node takes no `left` or `right`"));
            }
            let only = |allowed: &[&str]| -> Result<()> {
                let present = [
                    ("center", t.center.as_ref().map(|v| v.span())),
                    ("radius", t.radius.as_ref().map(|v| v.span())),
                    ("min", t.min.as_ref().map(|v| v.span())),
                    ("max", t.max.as_ref().map(|v| v.span())),
                    ("major_radius", t.major_radius.as_ref().map(|v| v.span())),
                    ("minor_radius", t.minor_radius.as_ref().map(|v| v.span())),
                ];
                for (name, s) in present {
                    if let Some(s) = s {
                        if !allowed.contains(&name) {
                            return Err(source.error(s, format!("`{name}` does not apply to a {}", shape.get_ref())));
                        }
                    }
                }
                Ok(())
            };
            let (kind, placement) = match shape.get_ref().as_str() {
                "sphere" => {
                    only(&["center", "radius"])?;
                    let r = t.radius.as_ref().map_or(1.0, number);
                    if r <= 0.0 {
                        return Err(
                            source.error(t.radius.as_ref().unwrap().span(), format!("radius must be > 0, got {r}"))
                        );
                    }
                    let c = t.center.as_ref().map_or(glam::Vec3::ZERO, vec3).as_dvec3();
                    (
                        ShapeKind::Sphere,
                        DAffine3::from_scale_rotation_translation(DVec3::splat(r as f64), DQuat::IDENTITY, c),
                    )
                }
                "box" => {
                    only(&["min", "max"])?;
                    match (&t.min, &t.max) {
                        (None, None) => (ShapeKind::Box, DAffine3::IDENTITY),
                        (Some(min), Some(max)) => {
                            let (lo, hi) = (vec3(min).as_dvec3(), vec3(max).as_dvec3());
                            if !(hi.cmpgt(lo).all()) {
                                return Err(source.error(max.span(), "box max must exceed min in every component"));
                            }
                            (
                                ShapeKind::Box,
                                DAffine3::from_scale_rotation_translation(
                                    (hi - lo) * 0.5,
                                    DQuat::IDENTITY,
                                    (lo + hi) * 0.5,
                                ),
                            )
                        }
                        _ => return Err(source.error(shape.span(), "box needs both `min` and `max`, or neither")),
                    }
                }
                "cylinder" => {
                    only(&[])?;
                    (ShapeKind::Cylinder, DAffine3::IDENTITY)
                }
                "cone" => {
                    only(&[])?;
                    (ShapeKind::Cone, DAffine3::IDENTITY)
                }
                "torus" => {
                    only(&["major_radius", "minor_radius"])?;
                    let (Some(major), Some(minor)) = (&t.major_radius, &t.minor_radius) else {
                        return Err(source.error(shape.span(), "torus needs `major_radius` and `minor_radius`"));
                    };
                    let (a, b) = (number(major), number(minor));
                    if a <= 0.0 {
                        return Err(source.error(major.span(), format!("major_radius must be > 0, got {a}")));
                    }
                    if !(b > 0.0 && b < a) {
                        let msg = format!("minor_radius must be > 0 and < major_radius ({a}), got {b}");
                        return Err(source.error(minor.span(), msg));
                    }
                    (ShapeKind::Torus { major_radius: a, minor_radius: b }, DAffine3::IDENTITY)
                }
                other => {
                    let msg = format!(
                        "unknown CSG shape \"{other}\" (expected sphere, box, cylinder, cone or torus: closed shapes)"
                    );
                    return Err(source.error(shape.span(), msg));
                }
            };
            let transform = m * placement;
            super::geometry::check_transform(&transform, span, source)?;
            Ok(CsgNode::Shape { kind, transform })
        }
        (Some(op), Some(_)) => Err(source.error(op.span(), "a CSG node has either `op` or `shape`, not both")),
        (None, None) => Err(source.error(span, "a CSG node needs `op` (with `left` and `right`) or `shape`")),
    }
}

/// `[[blob]]`: metaballs.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct BlobTable {
    threshold: Number,
    balls: Spanned<Vec<BallTable>>,
    material: Spanned<String>,
    transform: Option<TransformList>,
}

/// One entry of `balls`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct BallTable {
    center: Vector,
    radius: Number,
    weight: Option<Number>, // default 1
}

/// Converts the `[[blob]]` tables.
pub(super) fn blobs(
    tables: &[BlobTable],
    source: &Source,
    material: &dyn Fn(&Spanned<String>) -> Result<u32>,
) -> Result<Vec<Blob>> {
    tables
        .iter()
        .map(|t| {
            let threshold = number(&t.threshold);
            if threshold <= 0.0 {
                return Err(source.error(t.threshold.span(), format!("threshold must be > 0, got {threshold}")));
            }
            if t.balls.get_ref().is_empty() {
                return Err(source.error(t.balls.span(), "a blob needs at least one ball"));
            }
            let mut balls = Vec::new();
            for b in t.balls.get_ref() {
                let radius = number(&b.radius);
                if radius <= 0.0 {
                    return Err(source.error(b.radius.span(), format!("radius must be > 0, got {radius}")));
                }
                let weight = b.weight.as_ref().map_or(1.0, number);
                if weight == 0.0 {
                    return Err(source.error(b.weight.as_ref().unwrap().span(), "weight must be non-zero"));
                }
                balls.push(Ball { center: vec3(&b.center), radius, weight });
            }
            let transform = transform(t.transform.as_ref(), source)?;
            Ok(Blob { balls, threshold, transform, material: material(&t.material)? })
        })
        .collect()
}
