//! A seeded mutation fuzzer of the scene loader and the implicit-expression compiler, on
//! the CPU only (docs/reliability.md, "Fuzzing the scene loader"). Each case mutates one of `scenes/*.toml` and
//! `bench/scenes/*.toml` (byte flips, token-aware number and expression mutations, line
//! edits, truncation), loads it with `parse_scene`, and composes and validates (naga) the
//! intersect kernel of the implicit surfaces of each scene that loads. Every case must end
//! in a scene or in `Error::Scene` at a line and column >= 1; a panic, a rejection of
//! another kind, a loaded scene that breaks an invariant or does not compile is a finding,
//! its input saved under `target/tmp/fuzz/`.
//!
//! `cargo test --test fuzz` runs a bounded number of cases from a fixed seed;
//! `cargo test --release --test fuzz -- --ignored` runs for RAYWAVE_FUZZ_SECONDS (default
//! 600) from a seed of the clock. RAYWAVE_FUZZ_CASES, RAYWAVE_FUZZ_SECONDS and
//! RAYWAVE_FUZZ_SEED override either; case k of a run from seed s is the single case of a
//! run from seed s + k, so `RAYWAVE_FUZZ_SEED=<case seed> RAYWAVE_FUZZ_CASES=1` replays it.

mod common;

use common::Rng;
use raywave::render::camera_params;
use raywave::scene::{parse_scene, LightKind, Scene};
use raywave::shaders::{compile, compose, BvhShape, Features, ImplicitSurface, Stage};
use raywave::Error;
use std::collections::HashSet;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The scene files mutated: (path, text).
fn corpus() -> Vec<(PathBuf, String)> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for dir in ["scenes", "bench/scenes"] {
        for entry in std::fs::read_dir(root.join(dir)).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&path).unwrap();
                files.push((path, text));
            }
        }
    }
    files.sort();
    assert!(files.len() >= 10, "{} scene files", files.len());
    files
}

fn below(rng: &mut Rng, n: usize) -> usize {
    ((rng.next() * n as f64) as usize).min(n.saturating_sub(1))
}

fn pick<'a>(rng: &mut Rng, items: &[&'a str]) -> &'a str {
    items[below(rng, items.len())]
}

/// Numbers a mutation writes in place of one in the file: extremes of f32 and beyond,
/// zeros, subnormals, non-finite and negative values, integers beyond u32.
const NUMBERS: &[&str] = &[
    "0",
    "-0",
    "0.0",
    "-1",
    "1e-30",
    "-1e-30",
    "1e-45",
    "1e-46",
    "1e20",
    "-1e20",
    "3.4e38",
    "-3.4e38",
    "3.5e38",
    "1e39",
    "1e308",
    "1e309",
    "nan",
    "-nan",
    "inf",
    "-inf",
    "+inf",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "18446744073709551616",
    "-9223372036854775808",
    "0x10",
    "1_000",
    "1e",
    ".5",
    "5.",
];

/// Pieces spliced into the text at random.
const JUNK: &[&str] = &[
    "[",
    "]",
    "[[",
    "]]",
    "{",
    "}",
    "\"",
    "'",
    "'''",
    "\"\"\"",
    "=",
    ",",
    "\n",
    "#",
    "\\",
    "\\u0000",
    "x",
    "-",
    ".",
    "\u{e9}",
    "\u{1F600}",
    "\0",
    "\r\n",
    " = [",
    "[0, 0, 0]",
    "true",
    "\"s\"",
    "[]",
    "{}",
    "nan",
];

/// Sub-expressions spliced into an implicit surface's `f`.
const EXPR_JUNK: &[&str] = &[
    "0/0",
    "1/0",
    "-1/0",
    "(1e30*1e30)",
    "1e39",
    "1e-45",
    "0^-1",
    "x^65",
    "x^-64",
    "x^0.5",
    "x^1e30",
    "x^(0/0)",
    "min(x, 0/0)",
    "max(x)",
    "sin()",
    "pi(x)",
    "sqrt(-1)",
    "(",
    ")",
    ",",
    "^",
    "w",
    "x x",
    "2^2^2^2^2",
    "1e38^9",
    "abs",
];

/// The byte ranges of the numbers in `text` (a digit run with its sign, point and
/// exponent).
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if b[i].is_ascii_digit() && (i == 0 || !b[i - 1].is_ascii_alphanumeric() && b[i - 1] != b'_') {
            let start = if i > 0 && (b[i - 1] == b'-' || b[i - 1] == b'+') { i - 1 } else { i };
            let mut end = i;
            while end < b.len() && (b[end].is_ascii_digit() || b".eE_".contains(&b[end])) {
                end += 1;
                if end < b.len() && (b[end] == b'-' || b[end] == b'+') && (b[end - 1] == b'e' || b[end - 1] == b'E') {
                    end += 1;
                }
            }
            out.push((start, end));
            i = end;
        } else {
            i += 1;
        }
    }
    out
}

/// The byte ranges of the implicit surfaces' expressions (`f = "..."`).
fn expressions(text: &str) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut from = 0;
    while let Some(k) = text[from..].find("f = \"") {
        let start = from + k + 5;
        match text[start..].find('"') {
            Some(len) => out.push((start, start + len)),
            None => break,
        }
        from = start;
    }
    out
}

/// `text` with `range` replaced by `with`.
fn splice(text: &str, (start, end): (usize, usize), with: &str) -> String {
    format!("{}{with}{}", &text[..start], &text[end..])
}

/// A char boundary at or before byte `at`.
fn boundary(text: &str, mut at: usize) -> usize {
    at = at.min(text.len());
    while !text.is_char_boundary(at) {
        at -= 1;
    }
    at
}

/// One mutation of `text`.
fn mutate(text: &str, rng: &mut Rng) -> String {
    let len = text.len().max(1);
    match below(rng, 12) {
        // A byte replaced by any byte (the text read back lossily, as a file would be).
        0 => {
            let mut bytes = text.as_bytes().to_vec();
            if !bytes.is_empty() {
                let at = below(rng, bytes.len());
                bytes[at] = below(rng, 256) as u8;
            }
            String::from_utf8_lossy(&bytes).into_owned()
        }
        // A bit flipped.
        1 => {
            let mut bytes = text.as_bytes().to_vec();
            if !bytes.is_empty() {
                let at = below(rng, bytes.len());
                bytes[at] ^= 1 << below(rng, 8);
            }
            String::from_utf8_lossy(&bytes).into_owned()
        }
        // Junk inserted, or a character deleted.
        2 => {
            let at = boundary(text, below(rng, len));
            splice(text, (at, at), pick(rng, JUNK))
        }
        3 => {
            let at = boundary(text, below(rng, len));
            let end = boundary(text, at + 1 + below(rng, 4)).max(at);
            splice(text, (at, end), "")
        }
        // A number replaced by an extreme one (twice as likely: most values are numbers).
        4 | 5 => {
            let found = numbers(text);
            if found.is_empty() {
                return text.to_string();
            }
            let at = found[below(rng, found.len())];
            splice(text, at, pick(rng, NUMBERS))
        }
        // A line deleted, duplicated or moved; a block of lines duplicated.
        6 => {
            let mut lines: Vec<&str> = text.lines().collect();
            if lines.is_empty() {
                return text.to_string();
            }
            let at = below(rng, lines.len());
            match below(rng, 4) {
                0 => {
                    lines.remove(at);
                }
                1 => lines.insert(at, lines[at]),
                2 => {
                    let line = lines.remove(at);
                    let to = below(rng, lines.len() + 1);
                    lines.insert(to, line);
                }
                _ => {
                    let end = (at + 1 + below(rng, 8)).min(lines.len());
                    let block: Vec<&str> = lines[at..end].to_vec();
                    for (k, line) in block.into_iter().enumerate() {
                        lines.insert(end + k, line);
                    }
                }
            }
            lines.join("\n")
        }
        // Truncated.
        7 => text[..boundary(text, below(rng, len))].to_string(),
        // An implicit surface's expression nested deep, chained long, or spliced.
        8..=10 => {
            let found = expressions(text);
            if found.is_empty() {
                // Not an implicit scene: add a surface to mutate next time.
                return format!("{text}\n[[implicit]]\nf = \"x^2 + y^2 + z^2 - 1\"\nbounds = [[-1, -1, -1], [1, 1, 1]]\nmaterial = \"m\"\n[[material]]\nname = \"m\"\nalbedo = [0.5, 0.5, 0.5]\n");
            }
            let (start, end) = found[below(rng, found.len())];
            let expr = &text[start..end];
            let depth = [8, 60, 126, 127, 128, 129, 200, 1000, 9000][below(rng, 9)];
            let mutated = match below(rng, 7) {
                0 => format!("{}{expr}{}", "(".repeat(depth), ")".repeat(depth)),
                1 => format!("{}{expr}{}", "sin(".repeat(depth), ")".repeat(depth)),
                2 => format!("{expr}{}", " + x".repeat(depth)),
                3 => format!("{}{expr}", "-".repeat(depth)),
                4 => format!("{}{expr}{}", "min(1, ".repeat(depth), ")".repeat(depth)),
                5 => {
                    let at = boundary(expr, below(rng, expr.len() + 1));
                    format!("{}{}{}", &expr[..at], pick(rng, EXPR_JUNK), &expr[at..])
                }
                _ => {
                    let found = numbers(expr);
                    if found.is_empty() {
                        expr.to_string()
                    } else {
                        let at = found[below(rng, found.len())];
                        splice(expr, at, pick(rng, EXPR_JUNK))
                    }
                }
            };
            splice(text, (start, end), &mutated)
        }
        // A value's text moved to another key's place.
        _ => {
            let values: Vec<(usize, usize)> = text
                .match_indices(" = ")
                .map(|(k, _)| {
                    let start = k + 3;
                    (start, start + text[start..].find('\n').unwrap_or(text.len() - start))
                })
                .collect();
            if values.len() < 2 {
                return text.to_string();
            }
            let (a, b) = (values[below(rng, values.len())], values[below(rng, values.len())]);
            let value = text[b.0..b.1].to_string();
            splice(text, a, &value)
        }
    }
}

/// What went wrong in a case.
#[derive(Debug)]
struct Finding {
    seed: u64,
    what: String,
    input: PathBuf,
}

/// The checks on a scene that loaded: what the renderer normalises is finite and unit,
/// and the implicit surfaces' kernel composes and validates.
fn check_scene(scene: &Scene, compiled: &mut HashSet<String>) -> Result<(), String> {
    let unit = |v: glam::Vec3| v.is_finite() && (v.length() - 1.0).abs() < 1e-5;
    let c = camera_params(scene, 16, 9);
    let basis = [c.forward, c.right, c.up];
    if !basis.iter().flatten().all(|x| x.is_finite()) || !unit(glam::Vec3::from(c.forward)) {
        return Err(format!("camera basis not finite and unit: {basis:?}"));
    }
    for (k, p) in scene.planes.iter().enumerate() {
        if !unit(p.normal) || !p.point.is_finite() {
            return Err(format!("plane {k}: normal {} point {}", p.normal, p.point));
        }
    }
    for (k, l) in scene.lights.iter().enumerate() {
        if let LightKind::Directional { direction } | LightKind::Spot { direction, .. } = l.kind {
            if !unit(direction) {
                return Err(format!("light {k}: direction {direction}"));
            }
        }
    }
    if scene.implicits.is_empty() {
        return Ok(());
    }
    let surfaces: Vec<ImplicitSurface> = scene.implicits.iter().map(ImplicitSurface::from).collect();
    // Compiling dominates the cost of a case: once per distinct set of surfaces.
    if !compiled.insert(format!("{surfaces:?}")) {
        return Ok(());
    }
    let features = Features {
        shapes: Some(BvhShape { root: raywave::layout::LEAF_BIT, depth: 0 }),
        shape_kinds: 1 << raywave::layout::SHAPE_IMPLICIT,
        implicits: surfaces,
        ..Default::default()
    };
    let composition = compose(Stage::Intersect, &features).map_err(|e| format!("compose: {e}"))?;
    compile(&composition).map_err(|e| format!("naga: {e}"))?;
    Ok(())
}

/// One case: whether the scene was rejected, or the finding's description.
fn run_case(path: &Path, text: &str, compiled: &mut HashSet<String>) -> Result<bool, String> {
    let loaded = catch_unwind(AssertUnwindSafe(|| parse_scene(text, path)));
    match loaded {
        Err(panic) => Err(format!("parse_scene panicked: {}", panic_message(&panic))),
        Ok(Err(Error::Scene { path: reported, line, col, msg })) => {
            let lines = text.lines().count() + 1;
            if reported != path || line < 1 || col < 1 || line > lines || msg.is_empty() {
                Err(format!("a scene error out of place: {}:{line}:{col}: {msg}", reported.display()))
            } else {
                Ok(true)
            }
        }
        Ok(Err(other)) => Err(format!("a rejection that is not a located scene error: {other}")),
        Ok(Ok(scene)) => match catch_unwind(AssertUnwindSafe(|| check_scene(&scene, compiled))) {
            Err(panic) => Err(format!("checking the loaded scene panicked: {}", panic_message(&panic))),
            Ok(Err(e)) => Err(format!("a scene that loaded: {e}")),
            Ok(Ok(())) => Ok(false),
        },
    }
}

fn panic_message(panic: &Box<dyn std::any::Any + Send>) -> String {
    panic
        .downcast_ref::<String>()
        .cloned()
        .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "(no message)".into())
}

fn env<T: std::str::FromStr>(name: &str) -> Option<T> {
    std::env::var(name).ok().map(|v| v.parse().unwrap_or_else(|_| panic!("{name}={v} is not a number")))
}

/// Runs `cases` cases (or until `seconds`) from `seed`; panics listing the findings.
fn fuzz(seed: u64, cases: u64, seconds: Option<f64>) {
    let files = corpus();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz");
    std::fs::create_dir_all(&dir).unwrap();
    // The input of the case running now, for one that aborts (a stack overflow).
    let current = dir.join(format!("current-{}.toml", std::process::id()));
    let deadline = seconds.map(|s| Instant::now() + Duration::from_secs_f64(s));
    let (start, mut run, mut rejected) = (Instant::now(), 0u64, 0u64);
    let mut compiled = HashSet::new();
    let mut findings: Vec<Finding> = Vec::new();
    // Panics are caught and reported with their seed: keep the default hook quiet.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    for k in 0..cases {
        if deadline.is_some_and(|d| Instant::now() >= d) {
            break;
        }
        let case_seed = seed.wrapping_add(k);
        let mut rng = Rng(case_seed);
        let (path, original) = &files[below(&mut rng, files.len())];
        let mut text = original.clone();
        for _ in 0..1 + below(&mut rng, 4) {
            text = mutate(&text, &mut rng);
        }
        let _ = std::fs::write(&current, format!("# seed {case_seed}, from {}\n{text}", path.display()));
        run += 1;
        match run_case(path, &text, &mut compiled) {
            Ok(was_rejected) => rejected += was_rejected as u64,
            Err(what) => {
                let input = dir.join(format!("finding-{case_seed}.toml"));
                std::fs::write(&input, &text).unwrap();
                findings.push(Finding { seed: case_seed, what, input });
            }
        }
    }
    std::panic::set_hook(hook);
    let elapsed = start.elapsed().as_secs_f64();
    println!(
        "fuzz: seed {seed}, {run} cases in {elapsed:.1} s ({:.0} cases/s), {rejected} rejected, {} kernels compiled, {} findings",
        run as f64 / elapsed,
        compiled.len(),
        findings.len()
    );
    let _ = std::fs::remove_file(&current);
    for f in &findings {
        println!("seed {}: {} (input {})", f.seed, f.what, f.input.display());
    }
    assert!(findings.is_empty(), "{} findings, the first: {:?}", findings.len(), findings[0]);
}

/// About a minute in a debug build on 2 cores.
#[test]
fn mutated_scenes_load_or_fail_with_a_located_error() {
    let seed = env("RAYWAVE_FUZZ_SEED").unwrap_or(1);
    fuzz(seed, env("RAYWAVE_FUZZ_CASES").unwrap_or(15_000), env("RAYWAVE_FUZZ_SECONDS"));
}

/// The long run: `cargo test --release --test fuzz -- --ignored --nocapture`.
#[test]
#[ignore]
fn fuzz_long() {
    let clock = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs();
    let seed = env("RAYWAVE_FUZZ_SEED").unwrap_or(clock.wrapping_mul(1 << 20));
    fuzz(seed, env("RAYWAVE_FUZZ_CASES").unwrap_or(u64::MAX), Some(env("RAYWAVE_FUZZ_SECONDS").unwrap_or(600.0)));
}
