//! The scene file's building blocks, shared by every table module: byte spans turned into
//! 1-based line:col errors ([`Source`]), numbers read as finite `f32` with their position
//! ([`Number`], [`Finite`]: NaN, infinities and values outside `f32` range are rejected where
//! they are read), 3-vectors ([`Vector`]) and one-or-three numbers ([`OneOrThree`]). It imports
//! nothing else of the scene module.

use crate::error::{Error, Result};
use glam::Vec3;
use serde::de::{self, Deserializer, IgnoredAny, SeqAccess, Visitor};
use serde::Deserialize;
use std::fmt;
use std::ops::Range;
use std::path::Path;
use toml::Spanned;

/// 1-based line and column (counted in characters) of byte `offset` in `text`. Offsets
/// past the end or inside a character are clamped back to the previous character.
pub(super) fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let line = before.matches('\n').count() + 1;
    let col = before[line_start..].chars().count() + 1;
    (line, col)
}

/// The scene text being parsed and its file, for turning byte spans into errors.
pub(super) struct Source<'a> {
    pub(super) text: &'a str,
    pub(super) path: &'a Path,
}

impl Source<'_> {
    /// An [`Error::Scene`] located at the start of `span`.
    pub(super) fn error(&self, span: Range<usize>, msg: impl Into<String>) -> Error {
        let (line, col) = line_col(self.text, span.start);
        Error::Scene { path: self.path.to_path_buf(), line, col, msg: msg.into() }
    }

    /// toml's own errors (syntax, unknown keys, wrong types, missing keys and our
    /// [`Finite`] checks); errors without a span are put at the start of the file.
    pub(super) fn toml_error(&self, error: &toml::de::Error) -> Error {
        self.error(error.span().unwrap_or(0..0), error.message().trim_end())
    }

    /// The directory relative mesh paths are resolved against.
    pub(super) fn base_dir(&self) -> &Path {
        self.path.parent().unwrap_or(Path::new(""))
    }

    /// The bytes of the `what` (a mesh file, an image) that `file` names, relative to the
    /// scene file, read only if it is a regular file (a FIFO would block, `/dev/zero` fill
    /// memory); failures are errors at the value at `span`.
    pub(super) fn read(&self, span: Range<usize>, file: &str, what: &str) -> Result<Vec<u8>> {
        let path = self.base_dir().join(file);
        crate::files::read_input(&path, what).map_err(|e| match e {
            Error::Io { error, .. } => self.error(span, format!("cannot read {what} {}: {error}", path.display())),
            other => self.error(span, other.to_string()),
        })
    }
}

/// A number from the file: an integer or a float, finite and within `f32` range.
#[derive(Clone, Copy, Debug)]
pub(super) struct Finite(pub(super) f32);

/// Converts a number read as `f64` to a finite `f32`, or says why it cannot.
fn finite<E: de::Error>(value: f64) -> Result<f32, E> {
    if value.is_nan() {
        return Err(E::custom("expected a finite number, found nan"));
    }
    if value.is_infinite() {
        let sign = if value < 0.0 { "-" } else { "" };
        return Err(E::custom(format!("expected a finite number, found {sign}inf")));
    }
    let single = value as f32;
    if single.is_finite() {
        Ok(single)
    } else {
        Err(E::custom(format!("number {value:e} is outside the range of a 32-bit float")))
    }
}

struct FiniteVisitor;

impl Visitor<'_> for FiniteVisitor {
    type Value = f32;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a number")
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<f32, E> {
        Ok(v as f32)
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<f32, E> {
        Ok(v as f32)
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<f32, E> {
        finite(v)
    }
}

impl<'de> Deserialize<'de> for Finite {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_f64(FiniteVisitor).map(Finite)
    }
}

/// A number together with its position in the file.
pub(super) type Number = Spanned<Finite>;
/// A 3-component array (`[x, y, z]` or `[r, g, b]`), each component with its position.
pub(super) type Vector = Spanned<[Number; 3]>;

pub(super) fn number(n: &Number) -> f32 {
    n.get_ref().0
}

pub(super) fn vec3(v: &Vector) -> Vec3 {
    let [x, y, z] = v.get_ref();
    Vec3::new(number(x), number(y), number(z))
}

/// Checks every component of `v` with `ok`; the error names the first failing one.
pub(super) fn check_components(source: &Source, v: &Vector, ok: impl Fn(f32) -> bool, requirement: &str) -> Result<()> {
    match v.get_ref().iter().find(|c| !ok(number(c))) {
        Some(c) => Err(source.error(c.span(), format!("{requirement}, got {}", number(c)))),
        None => Ok(()),
    }
}

/// One number for all three components, or an `[x, y, z]` / `[r, g, b]` array: a light's
/// intensity (grey or coloured), a `scale` (uniform or per axis).
#[derive(Debug)]
pub(super) enum OneOrThree {
    One(f32),
    Three([Number; 3]),
}

struct OneOrThreeVisitor;

impl<'de> Visitor<'de> for OneOrThreeVisitor {
    type Value = OneOrThree;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a number or an array of 3 numbers")
    }

    fn visit_i64<E: de::Error>(self, v: i64) -> Result<OneOrThree, E> {
        FiniteVisitor.visit_i64(v).map(OneOrThree::One)
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<OneOrThree, E> {
        FiniteVisitor.visit_u64(v).map(OneOrThree::One)
    }

    fn visit_f64<E: de::Error>(self, v: f64) -> Result<OneOrThree, E> {
        FiniteVisitor.visit_f64(v).map(OneOrThree::One)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<OneOrThree, A::Error> {
        let mut next = |i: usize| {
            seq.next_element::<Number>()?.ok_or_else(|| de::Error::invalid_length(i, &"an array of length 3"))
        };
        let three = [next(0)?, next(1)?, next(2)?];
        if seq.next_element::<IgnoredAny>()?.is_some() {
            return Err(de::Error::custom("expected an array of length 3, found more elements"));
        }
        Ok(OneOrThree::Three(three))
    }
}

impl<'de> Deserialize<'de> for OneOrThree {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_any(OneOrThreeVisitor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_col_counts_characters_from_one() {
        let text = "ab\ncé\u{1F600}x\n";
        assert_eq!(line_col(text, 0), (1, 1));
        assert_eq!(line_col(text, 2), (1, 3));
        assert_eq!(line_col(text, 3), (2, 1));
        assert_eq!(line_col(text, text.find('x').unwrap()), (2, 4));
        assert_eq!(line_col(text, text.find('x').unwrap() - 1), (2, 3)); // inside the emoji
        assert_eq!(line_col(text, 1000), (3, 1));
    }
}
