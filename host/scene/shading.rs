//! The shading part of the scene file: `[render]`, `[[material]]` and `[[light]]`
//! tables, validated into [`RenderSettings`], [`Material`] and [`Light`] with errors at
//! the offending value (see `file.rs` for the machinery: spans, [`Finite`] numbers).

use super::syntax::{check_components, line_col, number, vec3, Number, OneOrThree, Source, Vector};
use super::{
    Background, Checker, Glass, Light, LightKind, Material, RayOrigin, RenderSettings, Sampling, Texture, TextureSpace,
};
use crate::error::Result;
use glam::Vec3;
use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde::Deserialize;
use std::collections::HashMap;
use std::fmt;
use toml::Spanned;

/// Threads per workgroup of every kernel unless the scene sets `workgroup_size`.
pub const DEFAULT_WORKGROUP_SIZE: u32 = 64;

/// The largest workgroup a scene may ask for: Vulkan's guaranteed minimum of
/// maxComputeWorkGroupInvocations is 128, lavapipe's and most GPUs' limit is 1024; a device
/// below the request is an error when the kernels are made.
pub const MAX_WORKGROUP_SIZE: u32 = 1024;

/// `n` if it is a workgroup size a scene may ask for, else why not.
pub fn check_workgroup_size(n: u32) -> std::result::Result<u32, String> {
    if n.is_power_of_two() && n <= MAX_WORKGROUP_SIZE {
        Ok(n)
    } else {
        Err(format!("workgroup_size must be a power of two from 1 to {MAX_WORKGROUP_SIZE}, got {n}"))
    }
}

/// `e` if it is a target error adaptive sampling can meet (finite, > 0), else why not.
pub fn check_target_error(e: f32) -> std::result::Result<f32, String> {
    if e.is_finite() && e > 0.0 {
        Ok(e)
    } else {
        Err(format!("target_error must be a finite number > 0, got {e}"))
    }
}

/// `max_spp` if adaptive sampling with a first pass of `spp` samples can reach it, else why not.
pub fn check_max_spp(spp: u32, max_spp: u32) -> std::result::Result<u32, String> {
    if max_spp >= spp {
        Ok(max_spp)
    } else {
        Err(format!("max_spp must be at least spp (the first pass, {spp}), got {max_spp}"))
    }
}

/// A target error from the command line's text (clap's value parser).
pub fn parse_target_error(s: &str) -> std::result::Result<f32, String> {
    check_target_error(s.trim().parse().map_err(|_| format!("target_error: not a number: {s:?}"))?)
}

/// A workgroup size from the command line's text (clap's value parser).
pub fn parse_workgroup_size(s: &str) -> std::result::Result<u32, String> {
    check_workgroup_size(s.parse().map_err(|_| format!("workgroup_size: not a whole number: {s:?}"))?)
}

/// `[render]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RenderTable {
    spp: Option<Spanned<u32>>,                    // samples per pixel, default 1
    seed: Option<u32>,                            // default 0
    background: Option<Spanned<BackgroundValue>>, // radiance of escaping rays, default black
    ambient: Option<Vector>,                      // ambient radiance, default black
    max_depth: Option<Spanned<u32>>,              // mirror/glass bounces, default 5
    min_weight: Option<Number>,                   // ray weight cut-off, default 1e-4
    environment: Option<Spanned<String>>,         // equirectangular image (PNG or EXR) for escaping rays
    environment_scale: Option<Number>,
    glass_shadows: Option<Spanned<String>>, // "opaque" (default) or "transmit"
    triangle_test: Option<Spanned<String>>, // "watertight" (default) or "moller-trumbore"
    ray_origin: Option<Spanned<RayOriginValue>>, // "error-bounds" (default), "epsilon" or { epsilon = d }
    precision: Option<Spanned<String>>,     // "f32" (default) or "f64"
    bvh_layout: Option<Spanned<String>>,    // "bvh2" (default) or "cwbvh"
    backend: Option<Spanned<String>>,       // "compute" (default) or "ray-query"
    workgroup_size: Option<Spanned<u32>>,   // threads per workgroup, a power of two, default 64
    sampling: Option<Spanned<String>>,      // "uniform" (default) or "adaptive"
    target_error: Option<Number>,           // adaptive: > 0, default DEFAULT_TARGET_ERROR
    max_spp: Option<Spanned<u32>>,          // adaptive: >= spp, default DEFAULT_MAX_SPP
}

/// `ray_origin = "error-bounds"`, `"epsilon"` or `{ epsilon = d }`.
#[derive(Debug)]
pub(super) enum RayOriginValue {
    Name(String),
    Epsilon(Number),
}

struct RayOriginVisitor;

impl<'de> Visitor<'de> for RayOriginVisitor {
    type Value = RayOriginValue;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("\"error-bounds\", \"epsilon\" or a table { epsilon = d }")
    }

    fn visit_str<E: de::Error>(self, v: &str) -> Result<RayOriginValue, E> {
        Ok(RayOriginValue::Name(v.to_string()))
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<RayOriginValue, A::Error> {
        let mut epsilon = None;
        while let Some(key) = map.next_key::<String>()? {
            match key.as_str() {
                "epsilon" => epsilon = Some(map.next_value::<Number>()?),
                other => return Err(de::Error::unknown_field(other, &["epsilon"])),
            }
        }
        Ok(RayOriginValue::Epsilon(epsilon.ok_or_else(|| de::Error::missing_field("epsilon"))?))
    }
}

impl<'de> Deserialize<'de> for RayOriginValue {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_any(RayOriginVisitor)
    }
}

/// `background = [r, g, b]` or `background = { top = [r, g, b], bottom = [r, g, b] }`.
#[derive(Debug)]
pub(super) enum BackgroundValue {
    Constant([Number; 3]),
    Gradient { top: [Number; 3], bottom: [Number; 3] },
}

struct BackgroundVisitor;

impl<'de> Visitor<'de> for BackgroundVisitor {
    type Value = BackgroundValue;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an [r, g, b] array or a table { top = [r, g, b], bottom = [r, g, b] }")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, seq: A) -> Result<BackgroundValue, A::Error> {
        <[Number; 3]>::deserialize(de::value::SeqAccessDeserializer::new(seq)).map(BackgroundValue::Constant)
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<BackgroundValue, A::Error> {
        let (mut top, mut bottom) = (None, None);
        while let Some(key) = map.next_key::<String>()? {
            match key.as_str() {
                "top" => top = Some(map.next_value::<[Number; 3]>()?),
                "bottom" => bottom = Some(map.next_value::<[Number; 3]>()?),
                other => return Err(de::Error::unknown_field(other, &["top", "bottom"])),
            }
        }
        Ok(BackgroundValue::Gradient {
            top: top.ok_or_else(|| de::Error::missing_field("top"))?,
            bottom: bottom.ok_or_else(|| de::Error::missing_field("bottom"))?,
        })
    }
}

impl<'de> Deserialize<'de> for BackgroundValue {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_any(BackgroundVisitor)
    }
}

/// `[[material]]`: every component optional, at least one given.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct MaterialTable {
    name: Spanned<String>,
    albedo: Option<Vector>,     // Lambertian reflectance in [0, 1]
    ambient: Option<Vector>,    // Phong ambient coefficient >= 0
    specular: Option<Vector>,   // Phong specular coefficient >= 0
    exponent: Option<Number>,   // Phong exponent >= 0, default 32
    mirror: Option<Vector>,     // mirror reflectance in [0, 1]
    ior: Option<Number>,        // index of refraction > 0: a glass (dielectric) material
    absorption: Option<Vector>, // Beer-Lambert coefficient >= 0, glass only
    checker: Option<CheckerTable>,
    texture: Option<Spanned<String>>, // PNG or EXR image multiplying the albedo, by (u, v)
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CheckerTable {
    color: Vector,                  // the other squares' albedo, in [0, 1]
    scale: Option<Number>,          // squares per unit, > 0, default 1
    space: Option<Spanned<String>>, // "world" (default) or "uv"
}

/// `[[light]]`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct LightTable {
    #[serde(rename = "type")]
    kind: Option<Spanned<String>>, // "point" (default), "directional" or "spot"
    position: Option<Vector>,       // point and spot
    direction: Option<Vector>,      // directional and spot: where the light travels
    intensity: Spanned<OneOrThree>, // grey or [r, g, b]; W/sr (point, spot) or W/m^2 (directional)
    inner_angle: Option<Number>,    // spot: full intensity within, degrees
    outer_angle: Option<Number>,    // spot: no light beyond, degrees
}

fn non_negative(source: &Source, v: &Vector, what: &str) -> Result<Vec3> {
    check_components(source, v, |c| c >= 0.0, &format!("{what} components must be >= 0"))?;
    Ok(vec3(v))
}

fn unit_interval(source: &Source, v: &Vector, what: &str) -> Result<Vec3> {
    check_components(source, v, |c| (0.0..=1.0).contains(&c), &format!("{what} components must be in [0, 1]"))?;
    Ok(vec3(v))
}

fn spanned_rgb(span: std::ops::Range<usize>, rgb: &[Number; 3]) -> Vector {
    Spanned::new(span, rgb.clone())
}

/// The textures a scene file names, each loaded once, in order of first mention.
#[derive(Default)]
pub(super) struct TextureSet {
    textures: Vec<Texture>,
    by_path: HashMap<std::path::PathBuf, u32>,
}

impl TextureSet {
    pub(super) fn into_vec(self) -> Vec<Texture> {
        self.textures
    }

    /// Load the image `file` names (relative to the scene file) and return its index.
    fn load(&mut self, file: &Spanned<String>, source: &Source) -> Result<u32> {
        let path = source.path.parent().unwrap_or(std::path::Path::new("")).join(file.get_ref());
        self.load_path(&path, file.span(), source)
    }

    /// Load the image at `path` (an OBJ's `map_Kd`, say); errors are located at `span`.
    pub(super) fn load_path(
        &mut self,
        path: &std::path::Path,
        span: std::ops::Range<usize>,
        source: &Source,
    ) -> Result<u32> {
        let path = path.to_path_buf();
        if let Some(&i) = self.by_path.get(&path) {
            return Ok(i);
        }
        let fail = |msg: String| source.error(span.clone(), msg);
        let bytes = crate::files::read_input(&path, "image").map_err(|e| match e {
            crate::error::Error::Io { error, .. } => fail(format!("cannot read image {}: {error}", path.display())),
            other => fail(other.to_string()),
        })?;
        let decoded = image::load_from_memory(&bytes)
            .map_err(|e| fail(format!("cannot decode image {}: {e} (PNG and EXR are supported)", path.display())))?;
        let (width, height) = (decoded.width(), decoded.height());
        // 8-bit and 16-bit images are sRGB-encoded: decode to linear; float images are linear.
        let linear = matches!(decoded.color(), image::ColorType::Rgb32F | image::ColorType::Rgba32F);
        let texels = decoded
            .to_rgba32f()
            .pixels()
            .map(|p| {
                let c = |v: f32| if linear { v } else { srgb_to_linear(v) };
                [c(p[0]), c(p[1]), c(p[2]), p[3]]
            })
            .collect::<Vec<_>>();
        if texels.iter().flatten().any(|v| !v.is_finite()) {
            return Err(fail(format!("image {} has non-finite texels", path.display())));
        }
        let index = self.textures.len() as u32;
        self.textures.push(Texture { path: path.clone(), width, height, texels });
        self.by_path.insert(path, index);
        Ok(index)
    }
}

/// The inverse of the sRGB transfer function.
pub fn srgb_to_linear(v: f32) -> f32 {
    if v <= 0.04045 {
        v / 12.92
    } else {
        ((v + 0.055) / 1.055).powf(2.4)
    }
}

/// A setting written as one of its enum's spellings (`spelled!`), or `default` when absent;
/// the error names the setting and lists the spellings, at the value.
fn spelled<T: std::str::FromStr<Err = String>>(
    value: &Option<Spanned<String>>,
    name: &str,
    default: T,
    source: &Source,
) -> Result<T> {
    match value {
        None => Ok(default),
        Some(v) => v.get_ref().parse().map_err(|e| source.error(v.span(), format!("{name}: {e}"))),
    }
}

pub(super) fn render_settings(
    render: &RenderTable,
    source: &Source,
    textures: &mut TextureSet,
) -> Result<RenderSettings> {
    let defaults = RenderSettings::default();
    let spp = match &render.spp {
        Some(spp) if *spp.get_ref() == 0 => return Err(source.error(spp.span(), "spp must be at least 1")),
        Some(spp) => *spp.get_ref(),
        None => defaults.spp,
    };
    let background = match &render.background {
        Some(b) => match b.get_ref() {
            BackgroundValue::Constant(rgb) => {
                Background::Constant(non_negative(source, &spanned_rgb(b.span(), rgb), "background")?)
            }
            BackgroundValue::Gradient { top, bottom } => Background::Gradient {
                top: non_negative(source, &spanned_rgb(b.span(), top), "background")?,
                bottom: non_negative(source, &spanned_rgb(b.span(), bottom), "background")?,
            },
        },
        None => defaults.background,
    };
    let background = match (&render.environment, &render.environment_scale) {
        (Some(file), scale) => {
            if let Some(b) = &render.background {
                return Err(source.error(b.span(), "give either background or environment, not both"));
            }
            let scale = match scale {
                Some(s) if number(s) < 0.0 => {
                    return Err(source.error(s.span(), format!("environment_scale must be >= 0, got {}", number(s))));
                }
                Some(s) => number(s),
                None => 1.0,
            };
            Background::Environment { texture: textures.load(file, source)?, scale }
        }
        (None, Some(s)) => return Err(source.error(s.span(), "environment_scale needs environment")),
        (None, None) => background,
    };
    let ambient = match &render.ambient {
        Some(a) => non_negative(source, a, "ambient")?,
        None => defaults.ambient,
    };
    let max_depth = match &render.max_depth {
        Some(d) if *d.get_ref() > MAX_RAY_DEPTH => {
            return Err(source.error(d.span(), format!("max_depth must be at most {MAX_RAY_DEPTH}")));
        }
        Some(d) => *d.get_ref(),
        None => defaults.max_depth,
    };
    let min_weight = match &render.min_weight {
        Some(w) if !(0.0..1.0).contains(&number(w)) => {
            return Err(source.error(w.span(), format!("min_weight must be in [0, 1), got {}", number(w))));
        }
        Some(w) => number(w),
        None => defaults.min_weight,
    };
    let glass_shadows = spelled(&render.glass_shadows, "glass_shadows", defaults.glass_shadows, source)?;
    let triangle_test = spelled(&render.triangle_test, "triangle_test", defaults.triangle_test, source)?;
    let ray_origin = match render.ray_origin.as_ref().map(|v| (v.get_ref(), v.span())) {
        None => defaults.ray_origin,
        Some((RayOriginValue::Name(name), span)) => match name.as_str() {
            "error-bounds" => RayOrigin::ErrorBounds,
            "epsilon" => RayOrigin::Epsilon(super::DEFAULT_RAY_EPSILON),
            other => {
                let msg =
                    format!("ray_origin must be \"error-bounds\", \"epsilon\" or {{ epsilon = d }}, got \"{other}\"");
                return Err(source.error(span, msg));
            }
        },
        Some((RayOriginValue::Epsilon(e), _)) if number(e) > 0.0 => RayOrigin::Epsilon(number(e)),
        Some((RayOriginValue::Epsilon(e), _)) => {
            return Err(source.error(e.span(), format!("epsilon must be > 0, got {}", number(e))));
        }
    };
    let precision = spelled(&render.precision, "precision", defaults.precision, source)?;
    let bvh_layout = spelled(&render.bvh_layout, "bvh_layout", defaults.bvh_layout, source)?;
    let backend = spelled(&render.backend, "backend", defaults.backend, source)?;
    let workgroup_size = match &render.workgroup_size {
        None => defaults.workgroup_size,
        Some(w) => check_workgroup_size(*w.get_ref()).map_err(|e| source.error(w.span(), e))?,
    };
    let sampling = spelled(&render.sampling, "sampling", defaults.sampling, source)?;
    if sampling != Sampling::Adaptive {
        let given = render.target_error.as_ref().map(|e| ("target_error", e.span()));
        if let Some((name, span)) = given.or(render.max_spp.as_ref().map(|m| ("max_spp", m.span()))) {
            return Err(source.error(span, format!("{name} needs sampling = \"adaptive\"")));
        }
    }
    let target_error = match &render.target_error {
        Some(e) => check_target_error(number(e)).map_err(|m| source.error(e.span(), m))?,
        None => defaults.target_error,
    };
    let max_spp = match &render.max_spp {
        Some(m) => check_max_spp(spp, *m.get_ref()).map_err(|e| source.error(m.span(), e))?,
        None => defaults.max_spp.max(spp),
    };
    Ok(RenderSettings {
        sampling,
        target_error,
        max_spp,
        precision,
        bvh_layout,
        backend,
        workgroup_size,
        glass_shadows,
        triangle_test,
        ray_origin,
        spp,
        seed: render.seed.unwrap_or(defaults.seed),
        background,
        ambient,
        max_depth,
        min_weight,
    })
}

/// The deepest ray tree a render follows (`max_depth`): in a scene file, on the command
/// line and in `render::RenderOptions` alike.
pub const MAX_RAY_DEPTH: u32 = 64;

/// Material names mapped to their index in `Scene::materials`.
pub(super) struct MaterialNames<'a>(HashMap<&'a str, u32>);

impl MaterialNames<'_> {
    pub(super) fn resolve(&self, name: &Spanned<String>, source: &Source) -> Result<u32> {
        if let Some(&index) = self.0.get(name.get_ref().as_str()) {
            return Ok(index);
        }
        let mut known: Vec<&str> = self.0.keys().copied().collect();
        known.sort_unstable();
        let msg = if known.is_empty() {
            format!("unknown material \"{}\" (no [[material]] is defined)", name.get_ref())
        } else {
            format!("unknown material \"{}\" (defined: {})", name.get_ref(), known.join(", "))
        };
        Err(source.error(name.span(), msg))
    }
}

fn material(table: &MaterialTable, source: &Source, textures: &mut TextureSet) -> Result<Material> {
    let name = table.name.get_ref();
    if table.albedo.is_none()
        && table.specular.is_none()
        && table.mirror.is_none()
        && table.ior.is_none()
        && table.ambient.is_none()
        && table.checker.is_none()
        && table.texture.is_none()
    {
        let msg = format!(
            "material \"{name}\" needs at least one of albedo, ambient, specular, mirror, ior, checker, texture"
        );
        return Err(source.error(table.name.span(), msg));
    }
    let mut m = Material::diffuse(name, Vec3::ZERO);
    if let Some(v) = &table.albedo {
        m.albedo = unit_interval(source, v, "albedo")?;
    }
    if let Some(v) = &table.ambient {
        m.ambient = non_negative(source, v, "ambient")?;
    }
    if let Some(v) = &table.specular {
        m.specular = non_negative(source, v, "specular")?;
    }
    if let Some(file) = &table.texture {
        m.texture = Some(textures.load(file, source)?);
        if table.albedo.is_none() {
            m.albedo = Vec3::ONE; // the image alone gives the colour
        }
    }
    if let Some(e) = &table.exponent {
        if number(e) < 0.0 {
            return Err(source.error(e.span(), format!("exponent must be >= 0, got {}", number(e))));
        }
        m.exponent = number(e);
    }
    if let Some(v) = &table.mirror {
        m.mirror = unit_interval(source, v, "mirror")?;
    }
    match (&table.ior, &table.absorption) {
        (Some(ior), absorption) => {
            if let Some(mirror) = &table.mirror {
                return Err(
                    source.error(mirror.span(), "a glass material (ior) takes no mirror: its reflection is Fresnel's")
                );
            }
            if number(ior) <= 0.0 {
                return Err(source.error(ior.span(), format!("ior must be > 0, got {}", number(ior))));
            }
            let absorption = match absorption {
                Some(a) => non_negative(source, a, "absorption")?,
                None => Vec3::ZERO,
            };
            m.glass = Some(Glass { ior: number(ior), absorption });
        }
        (None, Some(a)) => return Err(source.error(a.span(), "absorption needs ior (it applies inside glass)")),
        (None, None) => {}
    }
    if let Some(c) = &table.checker {
        let scale = match &c.scale {
            Some(s) if number(s) <= 0.0 => {
                return Err(source.error(s.span(), format!("checker scale must be > 0, got {}", number(s))));
            }
            Some(s) => number(s),
            None => 1.0,
        };
        let space = match c.space.as_ref().map(|s| (s.get_ref().as_str(), s.span())) {
            None | Some(("world", _)) => TextureSpace::World,
            Some(("uv", _)) => TextureSpace::Uv,
            Some((other, span)) => {
                return Err(source.error(span, format!("checker space must be \"world\" or \"uv\", got \"{other}\"")));
            }
        };
        m.checker = Some(Checker { color: unit_interval(source, &c.color, "checker color")?, scale, space });
    }
    Ok(m)
}

pub(super) fn materials<'a>(
    tables: &'a [MaterialTable],
    source: &Source,
    textures: &mut TextureSet,
) -> Result<(Vec<Material>, MaterialNames<'a>)> {
    let mut materials = Vec::with_capacity(tables.len());
    let mut by_name: HashMap<&str, u32> = HashMap::with_capacity(tables.len());
    for (index, table) in tables.iter().enumerate() {
        let name = table.name.get_ref();
        if let Some(&first) = by_name.get(name.as_str()) {
            let (line, _) = line_col(source.text, tables[first as usize].name.span().start);
            let msg = format!("duplicate material name \"{name}\" (first defined on line {line})");
            return Err(source.error(table.name.span(), msg));
        }
        by_name.insert(name, index as u32);
        materials.push(material(table, source, textures)?);
    }
    Ok((materials, MaterialNames(by_name)))
}

fn intensity(light: &LightTable, source: &Source) -> Result<Vec3> {
    match light.intensity.get_ref() {
        OneOrThree::One(grey) => {
            if *grey < 0.0 {
                return Err(source.error(light.intensity.span(), format!("intensity must be >= 0, got {grey}")));
            }
            Ok(Vec3::splat(*grey))
        }
        OneOrThree::Three(rgb) => non_negative(source, &spanned_rgb(light.intensity.span(), rgb), "intensity"),
    }
}

pub(super) fn light(table: &LightTable, source: &Source) -> Result<Light> {
    let intensity = intensity(table, source)?;
    let (kind, kind_span) = match &table.kind {
        Some(k) => (k.get_ref().as_str(), k.span()),
        None => ("point", table.intensity.span()),
    };
    let required = |v: &Option<Vector>, key: &str| -> Result<Vec3> {
        v.as_ref().map(vec3).ok_or_else(|| source.error(kind_span.clone(), format!("a {kind} light needs `{key}`")))
    };
    let direction = |v: &Option<Vector>| -> Result<Vec3> {
        // Normalised in f64, where no f32 vector's length overflows or underflows.
        match required(v, "direction")?.as_dvec3().try_normalize() {
            Some(d) => Ok(d.as_vec3()),
            None => Err(source.error(v.as_ref().expect("checked").span(), "direction must be non-zero")),
        }
    };
    let forbidden = |present: bool, key: &str, span: Option<std::ops::Range<usize>>| -> Result<()> {
        match (present, span) {
            (true, Some(span)) => Err(source.error(span, format!("a {kind} light takes no `{key}`"))),
            _ => Ok(()),
        }
    };
    let angle_spans = [&table.inner_angle, &table.outer_angle].map(|a| a.as_ref().map(|n| n.span()));
    let kind = match kind {
        "point" => {
            forbidden(table.direction.is_some(), "direction", table.direction.as_ref().map(|d| d.span()))?;
            forbidden(table.inner_angle.is_some(), "inner_angle", angle_spans[0].clone())?;
            forbidden(table.outer_angle.is_some(), "outer_angle", angle_spans[1].clone())?;
            LightKind::Point { position: required(&table.position, "position")? }
        }
        "directional" => {
            forbidden(table.position.is_some(), "position", table.position.as_ref().map(|d| d.span()))?;
            forbidden(table.inner_angle.is_some(), "inner_angle", angle_spans[0].clone())?;
            forbidden(table.outer_angle.is_some(), "outer_angle", angle_spans[1].clone())?;
            LightKind::Directional { direction: direction(&table.direction)? }
        }
        "spot" => {
            let angle = |a: &Option<Number>, key: &str| -> Result<f32> {
                let a =
                    a.as_ref().ok_or_else(|| source.error(kind_span.clone(), format!("a spot light needs `{key}`")))?;
                let v = number(a);
                if !(0.0..=90.0).contains(&v) {
                    return Err(source.error(a.span(), format!("{key} must be in [0, 90] degrees, got {v}")));
                }
                Ok(v)
            };
            let inner = angle(&table.inner_angle, "inner_angle")?;
            let outer = angle(&table.outer_angle, "outer_angle")?;
            if outer < inner || outer == 0.0 {
                let span = table.outer_angle.as_ref().expect("checked").span();
                return Err(source.error(span, format!("outer_angle must be > 0 and >= inner_angle ({inner})")));
            }
            LightKind::Spot {
                position: required(&table.position, "position")?,
                direction: direction(&table.direction)?,
                inner_degrees: inner,
                outer_degrees: outer,
            }
        }
        other => {
            let msg = format!("light type must be \"point\", \"directional\" or \"spot\", got \"{other}\"");
            return Err(source.error(kind_span, msg));
        }
    };
    Ok(Light { kind, intensity })
}

#[cfg(test)]
mod tests {
    use crate::scene::{parse_scene, Background, LightKind, RayOrigin, TextureSpace};
    use glam::Vec3;
    use std::path::Path;

    const CAMERA: &str = "[camera]\neye = [0, 1, 5]\nlook_at = [0, 0, 0]\nfov = 45\n";

    fn error(src: &str) -> String {
        parse_scene(src, Path::new("s.toml")).unwrap_err().to_string()
    }

    #[test]
    fn whitted_materials_parse() {
        let src = format!(
            "{CAMERA}[[material]]\nname = \"glass\"\nior = 1.5\nabsorption = [0.1, 0, 0]\n\
             [[material]]\nname = \"chrome\"\nmirror = [0.9, 0.9, 0.9]\n\
             [[material]]\nname = \"phong\"\nalbedo = [0.5, 0.5, 0.5]\nspecular = [0.5, 0.5, 0.5]\nexponent = 50\nambient = [0.1, 0.1, 0.1]\n\
             [[material]]\nname = \"floor\"\nalbedo = [1, 0, 0]\nchecker = {{ color = [1, 1, 0], scale = 2, space = \"uv\" }}\n"
        );
        let s = parse_scene(&src, Path::new("s.toml")).unwrap();
        assert_eq!(s.materials[0].glass.as_ref().unwrap().ior, 1.5);
        assert!(!s.materials[0].is_lit() && !s.materials[1].is_lit());
        assert_eq!(s.materials[1].mirror, Vec3::splat(0.9));
        assert_eq!(s.materials[2].exponent, 50.0);
        let checker = s.materials[3].checker.as_ref().unwrap();
        assert_eq!((checker.scale, checker.space), (2.0, TextureSpace::Uv));
    }

    #[test]
    fn material_errors_are_located() {
        let m = |body: &str| format!("{CAMERA}[[material]]\nname = \"a\"\n{body}\n");
        assert_eq!(
            error(&m("")),
            "s.toml:6:8: material \"a\" needs at least one of albedo, ambient, specular, mirror, ior, checker, texture"
        );
        assert_eq!(error(&m("ior = -1")), "s.toml:7:7: ior must be > 0, got -1");
        assert_eq!(error(&m("mirror = [0, 2, 0]")), "s.toml:7:14: mirror components must be in [0, 1], got 2");
        assert_eq!(
            error(&m("albedo = [1, 1, 1]\nabsorption = [1, 1, 1]")),
            "s.toml:8:14: absorption needs ior (it applies inside glass)"
        );
        assert_eq!(
            error(&m("albedo = [1,1,1]\nchecker = { color = [0,0,0], space = \"polar\" }")),
            "s.toml:8:38: checker space must be \"world\" or \"uv\", got \"polar\""
        );
    }

    #[test]
    fn lights_of_every_kind() {
        let src = format!(
            "{CAMERA}[[light]]\ntype = \"directional\"\ndirection = [0, -2, 0]\nintensity = 3\n\
             [[light]]\ntype = \"spot\"\nposition = [0, 5, 0]\ndirection = [0, -1, 0]\nintensity = [1, 2, 3]\ninner_angle = 10\nouter_angle = 20\n"
        );
        let s = parse_scene(&src, Path::new("s.toml")).unwrap();
        assert_eq!(s.lights[0].kind, LightKind::Directional { direction: -Vec3::Y });
        assert!(matches!(s.lights[1].kind, LightKind::Spot { inner_degrees: 10.0, outer_degrees: 20.0, .. }));
        let l = |body: &str| format!("{CAMERA}[[light]]\nintensity = 1\n{body}\n");
        assert_eq!(
            error(&l("type = \"area\"")),
            "s.toml:7:8: light type must be \"point\", \"directional\" or \"spot\", got \"area\""
        );
        assert_eq!(error(&l("type = \"directional\"")), "s.toml:7:8: a directional light needs `direction`");
        assert_eq!(
            error(&l("position = [0, 1, 0]\ndirection = [0, 1, 0]")),
            "s.toml:8:13: a point light takes no `direction`"
        );
        assert_eq!(
            error(&l("type = \"spot\"\nposition = [0,1,0]\ndirection = [0,-1,0]\ninner_angle = 30\nouter_angle = 20")),
            "s.toml:11:15: outer_angle must be > 0 and >= inner_angle (30)"
        );
    }

    #[test]
    fn light_directions_normalise_at_any_magnitude() {
        let diagonal = Vec3::new(1.0, 1.0, 0.0).normalize();
        for (direction, expected) in
            [("[1e-30, 1e-30, 0]", diagonal), ("[3e38, 3e38, 0]", diagonal), ("[0, -1e-45, 0]", -Vec3::Y)]
        {
            for kind in ["directional", "spot"] {
                let src = format!(
                    "{CAMERA}[[light]]\ntype = \"{kind}\"\nposition = [0, 5, 0]\ndirection = {direction}\nintensity = 1\n{}",
                    if kind == "spot" { "inner_angle = 10\nouter_angle = 20\n" } else { "" }
                );
                let src = if kind == "directional" { src.replace("position = [0, 5, 0]\n", "") } else { src };
                let light =
                    parse_scene(&src, Path::new("s.toml")).unwrap_or_else(|e| panic!("{kind} {direction}: {e}"));
                let d = match light.lights[0].kind {
                    LightKind::Directional { direction } | LightKind::Spot { direction, .. } => direction,
                    _ => unreachable!(),
                };
                assert!((d - expected).abs().max_element() < 1e-6, "{kind} {direction}: {d}");
            }
        }
        let src = format!("{CAMERA}[[light]]\ntype = \"directional\"\ndirection = [0, 0, 0]\nintensity = 1\n");
        assert_eq!(error(&src), "s.toml:7:13: direction must be non-zero");
    }

    #[test]
    fn render_settings_for_recursion_and_background() {
        let src = format!(
            "{CAMERA}[render]\nmax_depth = 10\nmin_weight = 0.01\nambient = [0.1, 0.1, 0.1]\n\
             background = {{ top = [0, 0, 1], bottom = [1, 1, 1] }}\n"
        );
        let s = parse_scene(&src, Path::new("s.toml")).unwrap();
        assert_eq!((s.settings.max_depth, s.settings.min_weight), (10, 0.01));
        assert_eq!(s.settings.background, Background::Gradient { top: Vec3::Z, bottom: Vec3::ONE });
        assert_eq!(error(&format!("{CAMERA}[render]\nmax_depth = 65\n")), "s.toml:6:13: max_depth must be at most 64");
        assert!(error(&format!("{CAMERA}[render]\nbackground = {{ top = [0, 0, 1] }}\n"))
            .contains("missing field `bottom`"));
    }

    #[test]
    fn ray_origin_strategies() {
        let origin = |v: &str| parse_scene(&format!("{CAMERA}[render]\nray_origin = {v}\n"), Path::new("s.toml"));
        assert_eq!(parse_scene(CAMERA, Path::new("s.toml")).unwrap().settings.ray_origin, RayOrigin::ErrorBounds);
        assert_eq!(origin("\"error-bounds\"").unwrap().settings.ray_origin, RayOrigin::ErrorBounds);
        assert_eq!(origin("\"epsilon\"").unwrap().settings.ray_origin, RayOrigin::Epsilon(1e-4));
        assert_eq!(origin("{ epsilon = 0.01 }").unwrap().settings.ray_origin, RayOrigin::Epsilon(0.01));
        let e = |v: &str| error(&format!("{CAMERA}[render]\nray_origin = {v}\n"));
        assert_eq!(
            e("\"offset\""),
            "s.toml:6:14: ray_origin must be \"error-bounds\", \"epsilon\" or { epsilon = d }, got \"offset\""
        );
        assert_eq!(e("{ epsilon = 0 }"), "s.toml:6:26: epsilon must be > 0, got 0");
        assert!(e("{ eps = 1 }").contains("unknown field `eps`"), "{}", e("{ eps = 1 }"));
        // The command line's spelling round-trips.
        for o in [RayOrigin::ErrorBounds, RayOrigin::Epsilon(1e-4), RayOrigin::Epsilon(2.5e-7)] {
            assert_eq!(o.to_string().parse::<RayOrigin>(), Ok(o));
        }
        assert_eq!("epsilon".parse::<RayOrigin>(), Ok(RayOrigin::Epsilon(1e-4)));
        assert!("epsilon=-1".parse::<RayOrigin>().is_err() && "bounds".parse::<RayOrigin>().is_err());
    }
}
