//! The parts of a render cut into tiles (`raywave render --tile`, `raywave merge`): each
//! tile's linear radiance in an OpenEXR file (f32 RGB, ZIP, lossless) whose header says
//! where the tile belongs and what produced it, in four text attributes:
//!
//! - `raywave.tile`: the tile, `X,Y,W,H` (pixels, from the image's top left);
//! - `raywave.image`: the whole image, `WxH`;
//! - `raywave.key`: 16 hex digits, a hash of the scene, the settings that change pixels,
//!   the seed and raywave's version: parts of one render share it;
//! - `raywave.settings`: those settings in words, for messages.
//!
//! [`merge`] refuses parts that overlap, leave pixels uncovered or disagree on the image or
//! the key, naming the files at fault.

use crate::error::{Error, Result};
use crate::output::{Image, Region};
use std::path::{Path, PathBuf};

/// Where a part belongs and what produced it.
#[derive(Clone, Debug, PartialEq)]
pub struct PartInfo {
    pub tile: Region,
    pub width: u32,  // the whole image's width
    pub height: u32, // and height
    pub key: u64,    // hash of scene, settings, seed and version
    pub settings: String,
}

const ATTR_TILE: &str = "raywave.tile";
const ATTR_IMAGE: &str = "raywave.image";
const ATTR_KEY: &str = "raywave.key";
const ATTR_SETTINGS: &str = "raywave.settings";

/// The EXR file of a part (`image` holds the tile's pixels).
pub fn encode_part(image: &Image, info: &PartInfo) -> Result<Vec<u8>> {
    use exr::prelude::traits::*;
    use exr::prelude::{AttributeValue, Encoding, Layer, LayerAttributes, SpecificChannels, Text, Vec2};
    let w = image.width as usize;
    if (image.width, image.height) != (info.tile.width, info.tile.height)
        || image.pixels.len() as u64 != info.tile.pixels()
    {
        return Err(Error::Invalid(format!(
            "a {}x{} image ({} pixels) is not the tile {}",
            image.width,
            image.height,
            image.pixels.len(),
            info.tile
        )));
    }
    let channels = SpecificChannels::rgb(|p: Vec2<usize>| {
        let c = image.pixels[p.y() * w + p.x()];
        (c[0], c[1], c[2])
    });
    let mut attributes = LayerAttributes::default();
    let ascii =
        |s: &str| s.chars().map(|c| if c.is_ascii() && !c.is_ascii_control() { c } else { '?' }).collect::<String>();
    for (name, value) in [
        (ATTR_TILE, info.tile.to_string()),
        (ATTR_IMAGE, format!("{}x{}", info.width, info.height)),
        (ATTR_KEY, format!("{:016x}", info.key)),
        (ATTR_SETTINGS, ascii(&info.settings)),
    ] {
        attributes.other.insert(Text::from(name), AttributeValue::Text(Text::from(value.as_str())));
    }
    let layer = Layer::new((w, image.height as usize), attributes, Encoding::SMALL_LOSSLESS, channels);
    let exr_image = exr::image::Image::from_layer(layer);
    let mut bytes = std::io::Cursor::new(Vec::new());
    exr_image
        .write()
        .to_buffered(&mut bytes)
        .map_err(|e| Error::Invalid(format!("encoding the tile {} as OpenEXR: {e}", info.tile)))?;
    Ok(bytes.into_inner())
}

/// Write a part atomically (temporary file, then rename).
pub fn write_part(path: &Path, image: &Image, info: &PartInfo) -> Result<()> {
    let bytes = encode_part(image, info)?;
    crate::output::write_atomic(path, &bytes).map_err(|e| Error::io(path, e))
}

/// Read a part written by [`write_part`]: its header and pixels.
pub fn read_part(path: &Path) -> Result<(PartInfo, Image)> {
    let bytes = crate::files::read_input(path, "tile part")?;
    decode_part(&bytes, path)
}

/// [`read_part`] of a file's bytes; `path` names it in errors.
pub fn decode_part(bytes: &[u8], path: &Path) -> Result<(PartInfo, Image)> {
    use exr::prelude::traits::*;
    use exr::prelude::{AttributeValue, Text, Vec2};
    let bad = |msg: String| Error::Image { path: path.into(), msg };
    let exr_image = read()
        .no_deep_data()
        .largest_resolution_level()
        .rgb_channels(
            |size, _| (size.width(), vec![[0f32; 3]; size.area()]),
            |(w, px): &mut (usize, Vec<[f32; 3]>), p: Vec2<usize>, (r, g, b): (f32, f32, f32)| {
                px[p.y() * *w + p.x()] = [r, g, b]
            },
        )
        .first_valid_layer()
        .all_attributes()
        .from_buffered(std::io::Cursor::new(bytes))
        .map_err(|e| bad(format!("not a readable OpenEXR tile part: {e}")))?;
    let attr = |name: &str| -> Result<String> {
        let key = Text::from(name);
        match exr_image.layer_data.attributes.other.get(&key).or_else(|| exr_image.attributes.other.get(&key)) {
            Some(AttributeValue::Text(t)) => Ok(t.to_string()),
            _ => Err(bad(format!(
                "no {name} attribute: not a tile part of `raywave render --tile` (whole renders are not merged)"
            ))),
        }
    };
    let tile: Region = attr(ATTR_TILE)?.parse().map_err(|e| bad(format!("{ATTR_TILE}: {e}")))?;
    let image_size = attr(ATTR_IMAGE)?;
    let (width, height) = image_size
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)))
        .ok_or_else(|| bad(format!("{ATTR_IMAGE}: {image_size:?} is not WxH")))?;
    let key_text = attr(ATTR_KEY)?;
    let key = u64::from_str_radix(&key_text, 16).map_err(|_| bad(format!("{ATTR_KEY}: {key_text:?} is not hex")))?;
    let settings = attr(ATTR_SETTINGS)?;
    let size = exr_image.layer_data.size;
    if (size.width() as u64, size.height() as u64) != (tile.width as u64, tile.height as u64) {
        return Err(bad(format!("holds {}x{} pixels, but its tile is {tile}", size.width(), size.height())));
    }
    if !tile.fits(width, height) {
        return Err(bad(format!("its tile {tile} is not inside its {width}x{height} image")));
    }
    let (_, pixels) = exr_image.layer_data.channel_data.pixels;
    let image = Image { width: tile.width, height: tile.height, pixels };
    Ok((PartInfo { tile, width, height, key, settings }, image))
}

/// One part to merge: its file (for messages), header and pixels.
pub struct Part {
    pub path: PathBuf,
    pub info: PartInfo,
    pub image: Image,
}

/// The whole image from its parts, after checking that they belong to one render (same
/// image size and key), overlap nowhere and cover every pixel. Errors name the parts.
pub fn merge(parts: &[Part]) -> Result<Image> {
    let invalid = |msg: String| Err(Error::Invalid(msg));
    let Some(first) = parts.first() else { return invalid("no parts to merge".into()) };
    let (w, h, key) = (first.info.width, first.info.height, first.info.key);
    for p in parts {
        if (p.info.width, p.info.height) != (w, h) {
            return invalid(format!(
                "{} is a tile of a {}x{} image, {} of a {w}x{h} one: parts of different renders",
                p.path.display(),
                p.info.width,
                p.info.height,
                first.path.display()
            ));
        }
        if p.info.key != key {
            return invalid(format!(
                "{} and {} come from different scenes or settings (key {:016x}: {}; key {key:016x}: {}): \
                 render every part with the same scene, settings and seed",
                p.path.display(),
                first.path.display(),
                p.info.key,
                p.info.settings,
                first.info.settings
            ));
        }
    }
    let overlaps = |a: &Region, b: &Region| {
        let (ax, ay, bx, by) = (a.x as u64, a.y as u64, b.x as u64, b.y as u64);
        ax < bx + b.width as u64 && bx < ax + a.width as u64 && ay < by + b.height as u64 && by < ay + a.height as u64
    };
    // Sorted by row, then column: a tile can overlap only tiles that start above its end.
    let mut order: Vec<usize> = (0..parts.len()).collect();
    order.sort_by_key(|&i| (parts[i].info.tile.y, parts[i].info.tile.x));
    for (k, &i) in order.iter().enumerate() {
        let a = &parts[i].info.tile;
        for &j in &order[k + 1..] {
            let b = &parts[j].info.tile;
            if b.y as u64 >= a.y as u64 + a.height as u64 {
                break;
            }
            if overlaps(a, b) {
                return invalid(format!(
                    "{} (tile {a}) and {} (tile {b}) overlap: give each pixel once",
                    parts[i].path.display(),
                    parts[j].path.display()
                ));
            }
        }
    }
    let covered: u64 = parts.iter().map(|p| p.info.tile.pixels()).sum();
    let all = w as u64 * h as u64;
    if covered != all {
        // No overlaps, so some pixel is missing: find the first, row by row.
        let missing = (0..h)
            .find_map(|y| {
                let mut spans: Vec<(u32, u32)> = parts
                    .iter()
                    .map(|p| p.info.tile)
                    .filter(|t| t.y <= y && y - t.y < t.height)
                    .map(|t| (t.x, t.x + t.width))
                    .collect();
                spans.sort();
                let mut x = 0;
                for (a, b) in spans {
                    if a > x {
                        break;
                    }
                    x = x.max(b);
                }
                (x < w).then_some((x, y))
            })
            .unwrap_or((0, 0));
        return invalid(format!(
            "the parts cover {covered} of the {w}x{h} image's {all} pixels: pixel ({}, {}) is in none of them \
             (a part is missing)",
            missing.0, missing.1
        ));
    }
    let mut pixels = vec![[0f32; 3]; all as usize];
    for p in parts {
        let t = p.info.tile;
        for (row, src) in p.image.pixels.chunks(t.width as usize).enumerate() {
            let at = (t.y as usize + row) * w as usize + t.x as usize;
            pixels[at..at + t.width as usize].copy_from_slice(src);
        }
    }
    Ok(Image { width: w, height: h, pixels })
}
