//! Images out: tone mapping, sRGB encoding, PNG (8-bit sRGB) or OpenEXR (linear f32),
//! written atomically so that a failed render never leaves a broken file.

use crate::error::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A linear-radiance image, rows top to bottom.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<[f32; 3]>, // linear RGB radiance
}

impl Image {
    pub fn get(&self, x: u32, y: u32) -> [f32; 3] {
        self.pixels[(y * self.width + x) as usize]
    }
}

/// The sRGB transfer function of a linear value, clamped to [0, 1].
pub fn linear_to_srgb(x: f32) -> f32 {
    let x = if x.is_nan() { 0.0 } else { x.clamp(0.0, 1.0) };
    if x <= 0.0031308 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// How linear radiance becomes display values in [0, 1] before sRGB encoding (PNG only;
/// EXR keeps linear radiance).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum ToneMap {
    /// Values above 1 are clipped.
    #[default]
    Clamp,
    /// The ACES filmic curve fitted by Narkowicz (2015): a soft shoulder instead of clipping.
    Filmic,
}

impl ToneMap {
    pub fn apply(self, x: f32) -> f32 {
        match self {
            ToneMap::Clamp => x,
            ToneMap::Filmic => {
                let x = x.max(0.0);
                (x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14)
            }
        }
    }
}

/// 8-bit sRGB RGB bytes of an image, clamp tone mapping.
pub fn to_srgb8(image: &Image) -> Vec<u8> {
    to_srgb8_with(image, ToneMap::Clamp)
}

/// 8-bit sRGB RGB bytes of an image with the given tone mapping.
pub fn to_srgb8_with(image: &Image, tone: ToneMap) -> Vec<u8> {
    image.pixels.iter().flat_map(|p| p.map(|c| (linear_to_srgb(tone.apply(c)) * 255.0 + 0.5) as u8)).collect()
}

/// Write `bytes` to `path` through a temporary file in the same directory and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = temp_path(path);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// The image file formats, chosen by extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Png,
    Exr,
}

impl Format {
    pub fn from_path(path: &Path) -> Result<Format> {
        match path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref() {
            Some("png") => Ok(Format::Png),
            Some("exr") => Ok(Format::Exr),
            _ => Err(Error::Image {
                path: path.into(),
                msg: "unknown image format: the output file must end in .png or .exr".into(),
            }),
        }
    }
}

/// Encode and write an image: PNG as sRGB 8-bit (clamped), EXR as linear f32 RGB.
pub fn save(image: &Image, path: &Path) -> Result<()> {
    save_with(image, path, ToneMap::Clamp)
}

/// `save` with a tone mapping for PNG output.
pub fn save_with(image: &Image, path: &Path, tone: ToneMap) -> Result<()> {
    let format = Format::from_path(path)?;
    let image_err = |e: image::ImageError| Error::Image { path: path.into(), msg: e.to_string() };
    let mut bytes = std::io::Cursor::new(Vec::new());
    match format {
        Format::Png => {
            let buf = image::RgbImage::from_raw(image.width, image.height, to_srgb8_with(image, tone))
                .expect("pixel count matches the size");
            buf.write_to(&mut bytes, image::ImageFormat::Png).map_err(image_err)?;
        }
        Format::Exr => {
            let flat: Vec<f32> = image.pixels.iter().flatten().copied().collect();
            let buf =
                image::Rgb32FImage::from_raw(image.width, image.height, flat).expect("pixel count matches the size");
            buf.write_to(&mut bytes, image::ImageFormat::OpenExr).map_err(image_err)?;
        }
    }
    write_atomic(path, bytes.get_ref()).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_curve_endpoints_and_midpoint() {
        assert_eq!(linear_to_srgb(0.0), 0.0);
        assert!((linear_to_srgb(1.0) - 1.0).abs() < 1e-6);
        assert!((linear_to_srgb(0.214) - 0.5).abs() < 1e-3);
        assert_eq!(linear_to_srgb(f32::NAN), 0.0);
        assert_eq!(linear_to_srgb(7.0), linear_to_srgb(1.0));
    }

    #[test]
    fn png_and_exr_round_trip() {
        let dir = std::env::temp_dir().join(format!("raywave-output-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let img = Image { width: 2, height: 1, pixels: vec![[0.25, 0.5, 2.0], [0.0, 1.0, 0.125]] };
        save(&img, &dir.join("a.png")).unwrap();
        let png = image::open(dir.join("a.png")).unwrap().to_rgb8();
        assert_eq!(png.as_raw(), &to_srgb8(&img));
        save(&img, &dir.join("a.exr")).unwrap();
        let exr = image::open(dir.join("a.exr")).unwrap().to_rgb32f();
        assert_eq!(exr.as_raw(), &img.pixels.iter().flatten().copied().collect::<Vec<_>>());
        assert!(save(&img, &dir.join("a.jpg")).is_err());
        let leftovers: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().contains(".tmp-"))
            .collect();
        assert!(leftovers.is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn filmic_curve_is_monotone_and_soft() {
        let f = |x| ToneMap::Filmic.apply(x);
        assert_eq!(f(0.0), 0.0);
        let mut last = 0.0;
        for i in 1..1000 {
            let y = f(i as f32 * 0.05);
            assert!(y > last && y < 1.05, "monotone, bounded: f({}) = {y}", i as f32 * 0.05);
            last = y;
        }
        assert!(f(1.0) < 1.0 && f(1.0) > 0.7, "no clipping at 1: {}", f(1.0));
    }

    #[test]
    fn a_failed_write_leaves_nothing() {
        let path = Path::new("/nonexistent-dir-raywave/out.png");
        let img = Image { width: 1, height: 1, pixels: vec![[0.0; 3]] };
        assert!(save(&img, path).is_err());
        assert!(!path.exists());
    }
}
