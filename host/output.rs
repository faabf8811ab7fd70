//! Images out: tone mapping, sRGB encoding, PNG (8-bit sRGB) or OpenEXR (linear f32),
//! written atomically so that a failed render never leaves a broken file.
//!
//! Every file raywave writes goes through a temporary file beside it,
//! `.NAME.raywave-tmp-PID`, renamed over NAME when whole. An interrupt (SIGINT, SIGTERM;
//! see [`remove_temp_files_on_signals`]) removes the temporary file; one left by a killed
//! process (SIGKILL cannot be caught) is removed by the next write of the same file once
//! its process is gone.

use crate::error::{Error, Result};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// A linear-radiance image, rows top to bottom.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<[f32; 3]>, // linear RGB radiance
}

impl Image {
    pub fn get(&self, x: u32, y: u32) -> [f32; 3] {
        self.pixels[y as usize * self.width as usize + x as usize]
    }
}

/// A rectangle of pixels of an image: columns x..x + width, rows y..y + height.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Region {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

impl Region {
    /// The whole of a width x height image.
    pub fn whole(width: u32, height: u32) -> Region {
        Region { x: 0, y: 0, width, height }
    }

    pub fn pixels(&self) -> u64 {
        self.width as u64 * self.height as u64
    }

    /// Whether it lies inside a width x height image and has pixels.
    pub fn fits(&self, width: u32, height: u32) -> bool {
        self.width > 0
            && self.height > 0
            && self.x as u64 + self.width as u64 <= width as u64
            && self.y as u64 + self.height as u64 <= height as u64
    }
}

impl std::fmt::Display for Region {
    /// "X,Y,W,H", as `raywave render --tile` takes it.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{},{},{},{}", self.x, self.y, self.width, self.height)
    }
}

impl std::str::FromStr for Region {
    type Err = String;
    /// "X,Y,W,H": four unsigned integers.
    fn from_str(s: &str) -> std::result::Result<Region, String> {
        let parts: Vec<&str> = s.split(',').map(str::trim).collect();
        let n =
            |p: &str| p.parse::<u32>().map_err(|_| format!("not an unsigned integer: {p:?} in {s:?} (give X,Y,W,H)"));
        match parts.as_slice() {
            [x, y, w, h] => Ok(Region { x: n(x)?, y: n(y)?, width: n(w)?, height: n(h)? }),
            _ => Err(format!("{s:?} is not X,Y,W,H (four numbers, e.g. 0,0,256,256)")),
        }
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
/// Temporary files of `path` left by processes that are gone are removed first.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    remove_stale_temps(path);
    let tmp = temp_path(path);
    let _writing = Writing::register(&tmp);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        // Under the lock: an interrupt either sees the rename done or removes the file.
        let active = active();
        std::fs::rename(&tmp, path)?;
        drop(active);
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// What temporary files are named with: `.NAME` + this + the writer's PID.
const TEMP_MARK: &str = ".raywave-tmp-";

fn temp_prefix(path: &Path) -> String {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    format!(".{name}{TEMP_MARK}")
}

fn temp_path(path: &Path) -> PathBuf {
    path.with_file_name(format!("{}{}", temp_prefix(path), std::process::id()))
}

/// The directory a file is written in ("." for a bare name).
fn parent_dir(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Remove the temporary files of `path` whose writer is no longer running (best effort;
/// where /proc is missing, nothing is known to be gone and nothing is removed).
fn remove_stale_temps(path: &Path) {
    if !Path::new("/proc/self").exists() {
        return;
    }
    let prefix = temp_prefix(path);
    let Ok(entries) = std::fs::read_dir(parent_dir(path)) else { return };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = name.to_str().and_then(|n| n.strip_prefix(&prefix)).and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if pid != std::process::id() && !Path::new("/proc").join(pid.to_string()).exists() {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// The temporary files this process is writing now.
static ACTIVE: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

fn active() -> std::sync::MutexGuard<'static, Vec<PathBuf>> {
    ACTIVE.lock().unwrap_or_else(|e| e.into_inner())
}

/// A temporary file listed in ACTIVE while it lives.
struct Writing(PathBuf);

impl Writing {
    fn register(tmp: &Path) -> Writing {
        active().push(tmp.to_path_buf());
        Writing(tmp.to_path_buf())
    }
}

impl Drop for Writing {
    fn drop(&mut self) {
        let mut active = active();
        if let Some(i) = active.iter().position(|p| *p == self.0) {
            active.swap_remove(i);
        }
    }
}

/// From now on, SIGINT and SIGTERM remove the temporary file being written (if any) and
/// end the process with 128 + the signal's number (130 for SIGINT, 143 for SIGTERM)
/// instead of leaving the file behind. For programs (the command line), not libraries.
pub fn remove_temp_files_on_signals() -> std::io::Result<()> {
    use signal_hook::consts::{SIGINT, SIGTERM};
    let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM])?;
    std::thread::Builder::new().name("signals".into()).spawn(move || {
        if let Some(signal) = signals.forever().next() {
            // Held until the process ends: no write starts or finishes its rename now.
            let active = active();
            for tmp in active.iter() {
                if std::fs::remove_file(tmp).is_ok() {
                    eprintln!("removed the unfinished {}", tmp.display());
                }
            }
            let name = if signal == SIGINT { "SIGINT" } else { "SIGTERM" };
            eprintln!("error: interrupted by {name}");
            // _exit, not exit: the main thread may be inside the driver or the validation
            // layer, whose exit-time teardown must not run under it (it did: spurious
            // validation errors from freed state). stderr is unbuffered.
            signal_hook::low_level::exit(128 + signal);
        }
    })?;
    Ok(())
}

/// Check, before any work, that `path` can be written: not a directory, in a directory
/// that exists and takes a new file (a temporary file is created and removed again).
/// Stale temporary files of `path` are removed on the way.
pub fn check_writable(path: &Path) -> Result<()> {
    let fail = |msg: String| Err(Error::Invalid(format!("{}: {msg}", path.display())));
    if path.is_dir() {
        return fail("is a directory: give the name of a file to write".into());
    }
    let dir = parent_dir(path);
    if !dir.is_dir() {
        return match dir.exists() {
            true => fail(format!("{} is not a directory", dir.display())),
            false => fail(format!("the directory {} does not exist: create it first", dir.display())),
        };
    }
    remove_stale_temps(path);
    let tmp = temp_path(path);
    let _writing = Writing::register(&tmp);
    match std::fs::OpenOptions::new().write(true).create(true).truncate(true).open(&tmp) {
        Ok(_) => {
            let _ = std::fs::remove_file(&tmp);
            Ok(())
        }
        Err(e) => fail(format!("cannot be written: {e}")),
    }
}

/// The format of an image output path, checked writable before any work (see
/// [`check_writable`]).
pub fn check_image_path(path: &Path) -> Result<Format> {
    let format = Format::from_path(path)?;
    check_writable(path)?;
    Ok(format)
}

/// Host memory, in bytes, that encoding a `width` x `height` image as `format` takes on
/// top of the image itself (the converted pixels and the encoded file), an estimate from
/// above.
pub fn encode_bytes(width: u32, height: u32, format: Format) -> u64 {
    let pixels = width as u64 * height as u64;
    match format {
        Format::Png => pixels * 7,  // 8-bit RGB, the PNG (at worst stored) and its filter rows
        Format::Exr => pixels * 26, // f32 RGB copy, the EXR (uncompressed at worst) and blocks
    }
}

/// The image file formats, chosen by extension.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Png,
    Exr,
}

impl Format {
    /// "PNG" or "EXR".
    pub fn name(self) -> &'static str {
        match self {
            Format::Png => "PNG",
            Format::Exr => "EXR",
        }
    }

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
    let size_err = || Error::Image {
        path: path.into(),
        msg: format!("{} pixels do not make a {}x{} image", image.pixels.len(), image.width, image.height),
    };
    if image.pixels.len() as u64 != image.width as u64 * image.height as u64 {
        return Err(size_err());
    }
    let mut bytes = std::io::Cursor::new(Vec::new());
    match format {
        Format::Png => {
            let buf = image::RgbImage::from_raw(image.width, image.height, to_srgb8_with(image, tone))
                .ok_or_else(size_err)?;
            buf.write_to(&mut bytes, image::ImageFormat::Png).map_err(image_err)?;
        }
        Format::Exr => {
            let flat: Vec<f32> = image.pixels.iter().flatten().copied().collect();
            let buf = image::Rgb32FImage::from_raw(image.width, image.height, flat).ok_or_else(size_err)?;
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
            .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().contains(TEMP_MARK))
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

    #[test]
    fn temporary_files_of_dead_writers_are_removed_and_live_ones_kept() {
        let dir = std::env::temp_dir().join(format!("raywave-output-stale-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("out.png");
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let live = std::os::unix::process::parent_id();
        let stale = dir.join(format!(".out.png.raywave-tmp-{dead}"));
        let running = dir.join(format!(".out.png.raywave-tmp-{live}"));
        let other = dir.join(format!(".other.png.raywave-tmp-{dead}"));
        for f in [&stale, &running, &other] {
            std::fs::write(f, b"partial").unwrap();
        }
        let img = Image { width: 1, height: 1, pixels: vec![[0.5; 3]] };
        save(&img, &out).unwrap();
        assert!(out.exists() && !stale.exists(), "the dead writer's file is removed");
        assert!(running.exists() && other.exists(), "a live writer's file, and another file's, are kept");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unwritable_outputs_are_found_before_any_work() {
        let dir = std::env::temp_dir().join(format!("raywave-output-probe-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let e = check_image_path(&dir.join("missing/out.png")).unwrap_err().to_string();
        let missing = dir.join("missing");
        assert_eq!(
            e,
            format!(
                "{}/out.png: the directory {} does not exist: create it first",
                missing.display(),
                missing.display()
            )
        );
        std::fs::create_dir_all(dir.join("d.png")).unwrap();
        let e = check_image_path(&dir.join("d.png")).unwrap_err().to_string();
        assert!(e.ends_with("d.png: is a directory: give the name of a file to write"), "{e}");
        let e = check_image_path(&dir.join("out.jpg")).unwrap_err().to_string();
        assert!(e.contains(".png or .exr"), "{e}");
        assert_eq!(check_image_path(&dir.join("out.exr")).unwrap(), Format::Exr);
        let left: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(left, ["d.png"], "the probe leaves nothing");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn an_image_whose_pixels_do_not_fill_its_size_is_an_error() {
        let img = Image { width: 65536, height: 65536, pixels: vec![] };
        let path = std::env::temp_dir().join("raywave-output-never-written.png");
        let e = save(&img, &path).unwrap_err().to_string();
        assert!(e.ends_with("0 pixels do not make a 65536x65536 image"), "{e}");
        assert!(!path.exists());
    }
}
