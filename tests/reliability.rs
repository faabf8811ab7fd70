//! No crash on any input: each fault a hostile but fair user found, driven through the
//! binary as that user would (see docs/reliability.md, "Fault tests"). Bad input exits 2
//! with a message saying what, where and how to fix it; an interrupt exits 130; nothing
//! panics, nothing is left behind, and no output is written.

mod common;

use common::{raywave, temp_dir};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// The output of a finished command, with stderr as text.
struct Run {
    code: Option<i32>,
    stdout: String,
    stderr: String,
}

fn run(cmd: &mut Command) -> Run {
    let Output { status, stdout, stderr } = cmd.output().unwrap();
    Run {
        code: status.code(),
        stdout: String::from_utf8_lossy(&stdout).into_owned(),
        stderr: String::from_utf8_lossy(&stderr).into_owned(),
    }
}

/// Run with a deadline (a FIFO input once blocked for ever): killed and failed past it.
fn run_within(cmd: &mut Command, limit: Duration) -> Run {
    let mut child = cmd.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            child.kill().unwrap();
            panic!("still running after {limit:?}: {cmd:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let Output { status, stdout, stderr } = child.wait_with_output().unwrap();
    Run {
        code: status.code(),
        stdout: String::from_utf8_lossy(&stdout).into_owned(),
        stderr: String::from_utf8_lossy(&stderr).into_owned(),
    }
}

/// A clean failure: the exit code, every needle in stderr, no panic, no Rust backtrace
/// hint, no validation error.
fn assert_fails(r: &Run, code: i32, needles: &[&str], what: &str) {
    assert_eq!(r.code, Some(code), "{what}: exit code; stderr:\n{}", r.stderr);
    for n in needles {
        assert!(r.stderr.contains(n), "{what}: stderr lacks {n:?}:\n{}", r.stderr);
    }
    for bad in ["panicked", "RUST_BACKTRACE", "vulkan validation error"] {
        assert!(!r.stderr.contains(bad), "{what}: stderr has {bad:?}:\n{}", r.stderr);
    }
}

/// The names in a directory (hidden ones too).
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    v.sort();
    v
}

/// A render of the default scene, small, to `out`.
fn render(out: &Path, args: &[&str]) -> Command {
    let mut cmd = raywave();
    cmd.args(["render", "--quiet"]).args(args).arg("-o").arg(out);
    cmd
}

fn analytic_plane() -> PathBuf {
    common::root().join("scenes/analytic_plane.toml")
}

#[test]
fn bad_device_choices_list_the_devices_and_exit_2() {
    let listing = run(raywave().arg("devices"));
    assert_eq!(listing.code, Some(0), "{}", listing.stderr);
    let first = listing.stdout.lines().next().expect("a device").to_string();
    let name = first.split(" (").next().unwrap().to_string(); // "0: llvmpipe"
    let count = listing.stdout.lines().count();
    let dir = temp_dir("devices");
    let (rays, out) = (dir.join("rays.csv"), dir.join("hits.csv"));
    std::fs::write(&rays, "0,2,0,0,-1,0\n").unwrap();
    for validation in ["0", "1"] {
        for device in [count.to_string(), "99".to_string(), "nosuchgpu".to_string()] {
            let mut r = render(&dir.join("out.png"), &["--width", "8", "--height", "8", "--device", &device]);
            let rendered = run(r.env("RAYWAVE_VALIDATION", validation));
            let mut q = raywave();
            q.arg("query").arg(analytic_plane()).arg("--rays").arg(&rays).arg("--out").arg(&out);
            let queried = run(q.args(["--device", &device]).env("RAYWAVE_VALIDATION", validation));
            for (what, r) in [("render", rendered), ("query", queried)] {
                let what = format!("{what} --device {device}, validation {validation}");
                let no = if device == "nosuchgpu" {
                    "no device's name contains \"nosuchgpu\"".to_string()
                } else {
                    format!("there is no device {device}")
                };
                assert_fails(&r, 2, &[&no, "choose one of the devices here", &name], &what);
            }
        }
    }
    assert_eq!(names(&dir), ["rays.csv"], "no output written");
    std::fs::remove_dir_all(dir).unwrap();
}

/// Every file of the SPIR-V cache in `cache` with its bytes.
fn spirv_files(cache: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let dir = cache.join("raywave").join("spirv");
    let mut files: Vec<_> =
        names(&dir).into_iter().map(|n| dir.join(n)).map(|p| (p.clone(), std::fs::read(p).unwrap())).collect();
    files.sort();
    files
}

#[test]
fn corrupt_spirv_cache_entries_are_rejected_and_rewritten() {
    let dir = temp_dir("spirv-cache");
    let cache = dir.join("cache");
    let out = dir.join("out.png");
    let go = |what: &str| {
        let mut cmd = render(&out, &["--width", "16", "--height", "12"]);
        let r = run(cmd.env("XDG_CACHE_HOME", &cache).env_remove("RAYWAVE_NO_CACHE"));
        assert_fails(&r, 0, &[], what);
        assert!(out.exists(), "{what}: rendered");
        std::fs::remove_file(&out).unwrap();
    };
    go("the first render, filling the cache");
    let good = spirv_files(&cache);
    assert!(good.len() >= 2, "one file per stage: {good:?}");
    type Corrupt = fn(&[(PathBuf, Vec<u8>)]);
    let faults: [(&str, Corrupt); 5] = [
        ("same-size garbage", |files| {
            for (p, b) in files {
                std::fs::write(p, (0..b.len()).map(|i| (i * 7 + 3) as u8).collect::<Vec<_>>()).unwrap();
            }
        }),
        ("half-truncated", |files| {
            for (p, b) in files {
                std::fs::write(p, &b[..b.len() / 2]).unwrap();
            }
        }),
        ("two valid files swapped between keys", |files| {
            std::fs::write(&files[0].0, &files[1].1).unwrap();
            std::fs::write(&files[1].0, &files[0].1).unwrap();
        }),
        ("bytes beyond the stated length", |files| {
            for (p, b) in files {
                std::fs::write(p, [&b[..], &[0u8; 8]].concat()).unwrap();
            }
        }),
        ("a wrong length field", |files| {
            for (p, b) in files {
                let mut b = b.clone();
                b[8] ^= 4;
                std::fs::write(p, b).unwrap();
            }
        }),
    ];
    for (what, corrupt) in faults {
        corrupt(&good);
        go(what);
        assert_eq!(spirv_files(&cache), good, "{what}: every entry rewritten whole");
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn huge_images_are_refused_before_any_work() {
    let dir = temp_dir("sizes");
    let out = dir.join("out.exr");
    let too_large = |w: &str, h: &str, needles: &[&str]| {
        let start = Instant::now();
        let r = run(&mut render(&out, &["--width", w, "--height", h]));
        assert_fails(&r, 2, needles, &format!("{w}x{h}"));
        assert!(start.elapsed() < Duration::from_secs(10), "{w}x{h}: refused at once, not after work");
    };
    too_large("65536", "65536", &["a 65536x65536 image is too large: 4294967296 pixels, more than the 4294967295"]);
    too_large("4294967295", "1", &["a 4294967295x1 image is too large: a side may be at most 2147483647 pixels"]);
    // Within the limits, but no machine here has the 152 GiB it needs.
    let need = 65535u64 * 65535 * (12 + 26);
    if raywave::render::host_memory_available().is_some_and(|a| a < need) {
        too_large(
            "65535",
            "65535",
            &["rendering and writing a 65535x65535 EXR image needs 152.00 GiB of host memory, but", "MemAvailable"],
        );
    }
    // The scene file's size is checked too; flags override it first.
    let scene = dir.join("huge.toml");
    let plane = std::fs::read_to_string(analytic_plane()).unwrap();
    std::fs::write(&scene, plane.replace("width = 640\nheight = 480", "width = 100000\nheight = 100000")).unwrap();
    let mut cmd = render(&out, &[]);
    let r = run(cmd.arg(&scene));
    assert_fails(&r, 2, &["a 100000x100000 image is too large: 10000000000 pixels"], "the scene file's size");
    let mut cmd = render(&out, &["--width", "16", "--height", "12"]);
    let r = run(cmd.arg(&scene));
    assert_fails(&r, 0, &[], "the file's size overridden by flags");
    std::fs::remove_file(&out).unwrap();
    assert!(names(&dir) == ["huge.toml"], "nothing else written: {:?}", names(&dir));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn the_library_checks_sizes_before_rendering() {
    use raywave::render::{RenderOptions, Renderer};
    let ctx = common::context();
    let scene = raywave::scene::default_scene();
    let mut renderer = Renderer::new(&ctx, &scene, Default::default()).unwrap();
    let before = ctx.allocated_bytes();
    for (w, h) in [(65536, 65536), (u32::MAX, 1), (0, 4)] {
        let options = RenderOptions { width: w, height: h, ..RenderOptions::from_scene(&scene) };
        let e = renderer.render(&options).map(|_| ()).unwrap_err();
        assert!(matches!(e, raywave::Error::Invalid(_)) && e.is_bad_input(), "{w}x{h}: {e}");
    }
    let options = RenderOptions { max_depth: 65, ..RenderOptions::from_scene(&scene) };
    assert_eq!(renderer.render(&options).map(|_| ()).unwrap_err().to_string(), "max_depth must be at most 64, got 65");
    let huge = RenderOptions { width: 65535, height: 65535, ..RenderOptions::from_scene(&scene) };
    if raywave::render::host_memory_available().is_some_and(|a| a < huge.image_bytes()) {
        let e = renderer.render(&huge).map(|_| ()).unwrap_err().to_string();
        assert!(e.starts_with("a 65535x65535 image needs ") && e.contains(" GiB of host memory, but "), "{e}");
    }
    assert_eq!(ctx.allocated_bytes(), before, "nothing allocated");
    drop(renderer);
    common::assert_no_validation_errors();
}

#[test]
fn render_settings_out_of_range_exit_2() {
    let dir = temp_dir("flags");
    let out = dir.join("out.png");
    let cases: &[(&[&str], &str)] = &[
        (&["--max-depth", "65"], "65 is not in 0..=64"),
        (&["--max-depth", "1000"], "1000 is not in 0..=64"),
        (&["--max-depth", "4294967295"], "4294967295 is not in 0..=64"),
        (&["--spp", "0"], "0 is not in 1.."),
        (&["--width", "0"], "0 is not in 1.."),
        (&["--height", "0"], "0 is not in 1.."),
        (&["--min-weight", "NaN"], "must be in [0, 1), got NaN"),
        (&["--min-weight", "-1"], "must be in [0, 1), got -1"),
        (&["--min-weight", "1"], "must be in [0, 1), got 1"),
        (&["--min-weight", "inf"], "must be in [0, 1), got inf"),
    ];
    for (args, needle) in cases {
        let r = run_within(&mut render(&out, args), Duration::from_secs(30));
        assert_fails(&r, 2, &[needle], &format!("{args:?}"));
    }
    // The scene file's limit is the same one.
    let scene = dir.join("deep.toml");
    std::fs::write(&scene, "[camera]\neye = [0, 1, 5]\nlook_at = [0, 0, 0]\nfov = 45\n[render]\nmax_depth = 65\n")
        .unwrap();
    let r = run(render(&out, &[]).arg(&scene));
    assert_fails(&r, 2, &["deep.toml:6:13: max_depth must be at most 64"], "the file's max_depth");
    assert_eq!(names(&dir), ["deep.toml"]);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn query_rays_a_nan_first_line_is_a_bad_ray_not_a_header() {
    let dir = temp_dir("nan");
    let (rays, out) = (dir.join("rays.csv"), dir.join("hits.csv"));
    std::fs::write(&rays, "nan,0,5,0,0,-1\n").unwrap();
    let r = run(raywave().arg("query").arg(analytic_plane()).arg("--rays").arg(&rays).arg("--out").arg(&out));
    assert_fails(&r, 2, &["rays.csv:1:1: 'nan' is NaN: give a number (inf is allowed)"], "a NaN first line");
    assert!(!out.exists());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn fifo_and_device_inputs_are_refused_at_once() {
    let dir = temp_dir("fifo");
    let fifo = dir.join("rays.csv");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let good = dir.join("good.csv");
    std::fs::write(&good, "0,2,0,0,-1,0\n").unwrap();
    let out = dir.join("hits.csv");
    let query = |flag: &str, path: &Path| {
        let mut cmd = raywave();
        cmd.arg("query").arg(analytic_plane()).arg("--rays").arg(if flag == "--rays" { path } else { &good });
        if flag == "--spawn" {
            cmd.arg("--spawn").arg(path).arg("--spawned").arg(dir.join("spawned.csv"));
        }
        run_within(cmd.arg("--out").arg(&out), Duration::from_secs(30))
    };
    let r = query("--rays", &fifo);
    assert_fails(
        &r,
        2,
        &["rays.csv: the ray file is a FIFO (named pipe), not a regular file: give a file"],
        "FIFO rays",
    );
    let r = query("--rays", Path::new("/dev/zero"));
    assert_fails(&r, 2, &["/dev/zero: the ray file is a device, not a regular file"], "/dev/zero rays");
    let r = query("--spawn", Path::new("/dev/zero"));
    assert_fails(&r, 2, &["/dev/zero: the spawn target file is a device, not a regular file"], "/dev/zero spawn");
    let r = query("--rays", &dir);
    assert_fails(&r, 2, &["the ray file is a directory"], "a directory of rays");
    assert_eq!(names(&dir), ["good.csv", "rays.csv"], "no output written");
    std::fs::remove_dir_all(dir).unwrap();
}

/// Whether this process runs as root (who may write into a read-only directory).
fn is_root() -> bool {
    use std::os::unix::fs::MetadataExt;
    std::fs::metadata("/proc/self").is_ok_and(|m| m.uid() == 0)
}

#[test]
fn unwritable_outputs_are_reported_before_rendering() {
    use std::os::unix::fs::PermissionsExt;
    let dir = temp_dir("unwritable");
    let read_only = dir.join("read-only");
    std::fs::create_dir(&read_only).unwrap();
    std::fs::set_permissions(&read_only, std::fs::Permissions::from_mode(0o555)).unwrap();
    std::fs::create_dir(dir.join("taken.png")).unwrap();
    // Root writes into any directory of a normal file system; sysfs and procfs refuse even
    // root where they are mounted (a bare chroot may have neither: that case is skipped).
    let refuses = |d: &Path| {
        let probe = d.join(".raywave-reliability-probe");
        let made = std::fs::File::create(&probe).is_ok();
        let _ = std::fs::remove_file(&probe);
        !made
    };
    let denied = if is_root() {
        ["/sys", "/proc"].iter().map(Path::new).find(|d| refuses(d)).map(|d| d.join("raywave-reliability.png"))
    } else {
        Some(read_only.join("out.png"))
    };
    if denied.is_none() {
        eprintln!("skipped the read-only case: as root, with neither /sys nor /proc refusing files");
    }
    let cases: Vec<(PathBuf, &str)> = [
        denied.map(|d| (d, "cannot be written: ")), // EACCES, or EROFS where /sys is mounted read-only
        Some((dir.join("missing/out.png"), "missing/out.png: the directory ")),
        Some((dir.join("taken.png"), "taken.png: is a directory: give the name of a file to write")),
        Some((dir.join("out.jpg"), "unknown image format: the output file must end in .png or .exr")),
    ]
    .into_iter()
    .flatten()
    .collect();
    for (path, needle) in &cases {
        // A render that would take hours: the error must come first.
        let r = run_within(&mut render(path, &["--spp", "100000"]), Duration::from_secs(30));
        assert_fails(&r, 2, &[needle], &path.display().to_string());
        assert!(r.stderr.matches("os error").count() <= 1, "the OS reason once:\n{}", r.stderr);
        assert!(r.stdout.is_empty(), "no summary: nothing rendered");
    }
    // query's outputs are checked before tracing too.
    let rays = dir.join("rays.csv");
    std::fs::write(&rays, "0,2,0,0,-1,0\n").unwrap();
    let mut cmd = raywave();
    cmd.arg("query").arg(analytic_plane()).arg("--rays").arg(&rays).arg("--out").arg(dir.join("missing/hits.csv"));
    assert_fails(&run(&mut cmd), 2, &["missing/hits.csv: the directory "], "query --out");
    assert_eq!(names(&dir), ["rays.csv", "read-only", "taken.png"], "nothing left behind");
    assert!(names(&read_only).is_empty() && names(&dir.join("taken.png")).is_empty());
    std::fs::remove_dir_all(dir).unwrap();
}

/// Start a render of a large EXR into `dir`, wait until its temporary file has data (the
/// write has begun), then send `signal` (e.g. "-INT"); the render's result once the
/// signal came during the write (where the write finished first, it tries larger).
fn signal_during_write(dir: &Path, signal: &str) -> Run {
    for side in [1000, 1500, 2000, 2500, 3000] {
        for f in names(dir) {
            std::fs::remove_file(dir.join(f)).unwrap();
        }
        let out = dir.join("out.exr");
        let mut cmd = render(&out, &["--width", &side.to_string(), "--height", &side.to_string(), "--max-depth", "0"]);
        let mut child = cmd.stdout(std::process::Stdio::piped()).stderr(std::process::Stdio::piped()).spawn().unwrap();
        let start = Instant::now();
        let mut sent = false;
        while child.try_wait().unwrap().is_none() && start.elapsed() < Duration::from_secs(120) {
            let writing = names(dir).iter().any(|n| {
                n.starts_with(".out.exr.raywave-tmp-") && std::fs::metadata(dir.join(n)).is_ok_and(|m| m.len() > 0)
            });
            if writing {
                let pid = child.id().to_string();
                assert!(Command::new("kill").args([signal, &pid]).status().unwrap().success());
                sent = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let Output { status, stdout, stderr } = child.wait_with_output().unwrap();
        // The signal may land after the rename (the file then whole): that is no test of
        // an unfinished write, so try again, larger.
        if sent && !out.exists() {
            return Run {
                code: status.code(),
                stdout: String::from_utf8_lossy(&stdout).into_owned(),
                stderr: String::from_utf8_lossy(&stderr).into_owned(),
            };
        }
    }
    panic!("never caught a write in progress");
}

#[test]
fn sigint_or_sigterm_during_a_write_removes_the_temporary_file() {
    let dir = temp_dir("sigint");
    let r = signal_during_write(&dir, "-INT");
    assert_fails(
        &r,
        130,
        &["removed the unfinished", ".out.exr.raywave-tmp-", "error: interrupted by SIGINT"],
        "SIGINT",
    );
    assert!(names(&dir).is_empty(), "no temporary file, no output: {:?}", names(&dir));
    let r = signal_during_write(&dir, "-TERM");
    assert_fails(&r, 143, &["removed the unfinished", "error: interrupted by SIGTERM"], "SIGTERM");
    assert!(names(&dir).is_empty(), "no temporary file, no output: {:?}", names(&dir));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn sigint_during_a_render_exits_130_and_writes_nothing() {
    let dir = temp_dir("sigint-render");
    let out = dir.join("out.png");
    let mut child = render(&out, &["--spp", "100000", "--width", "64", "--height", "48"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(2));
    assert!(Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
    let status = child.wait().unwrap();
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    let r = Run { code: status.code(), stdout: String::new(), stderr };
    assert_fails(&r, 130, &["error: interrupted by SIGINT"], "SIGINT while rendering");
    assert!(names(&dir).is_empty(), "{:?}", names(&dir));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_killed_writers_temporary_file_is_removed_by_the_next_write() {
    let dir = temp_dir("sigkill");
    let r = signal_during_write(&dir, "-KILL");
    assert_eq!(r.code, None, "killed");
    let left = names(&dir);
    assert!(left.len() == 1 && left[0].starts_with(".out.exr.raywave-tmp-"), "SIGKILL leaves its file: {left:?}");
    // A file of a writer still running (this test) is not touched.
    let live = format!(".out.exr.raywave-tmp-{}", std::process::id());
    std::fs::write(dir.join(&live), b"in progress").unwrap();
    let r = run(&mut render(&dir.join("out.exr"), &["--width", "8", "--height", "8"]));
    assert_fails(&r, 0, &[], "the next render");
    assert_eq!(names(&dir), [live, "out.exr".to_string()], "the dead writer's file is gone");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_garbage_driver_manifest_gives_the_install_hint() {
    let dir = temp_dir("icd");
    let icd = dir.join("garbage.json");
    std::fs::write(&icd, (0..300u32).map(|i| (i * 37 % 251) as u8).collect::<Vec<_>>()).unwrap();
    let rays = dir.join("rays.csv");
    std::fs::write(&rays, "0,2,0,0,-1,0\n").unwrap();
    let out = dir.join("out.png");
    let mut q = raywave();
    q.arg("query").arg(analytic_plane()).arg("--rays").arg(&rays).arg("--out").arg(dir.join("hits.csv"));
    for (what, mut cmd) in
        [("devices", raywave()), ("render", render(&out, &["--width", "8", "--height", "8"])), ("query", q)]
    {
        if what == "devices" {
            cmd.arg("devices");
        }
        let r = run(cmd.env("VK_DRIVER_FILES", &icd).env("VK_ICD_FILENAMES", &icd));
        // Not the input's fault: the installation's (exit 1), with how to fix it.
        assert_fails(&r, 1, &["no working Vulkan driver found", "mesa-vulkan-drivers", "lavapipe"], what);
    }
    assert_eq!(names(&dir), ["garbage.json", "rays.csv"]);
    std::fs::remove_dir_all(dir).unwrap();
}

/// A full disk: a 1 MiB tmpfs (mounting one needs root; elsewhere the test says so and
/// passes). The write fails with the OS's reason, once, exit 1 (the machine's fault, not
/// the input's: the same command succeeds with space), and leaves nothing behind.
#[test]
fn a_full_disk_fails_the_write_cleanly() {
    let dir = temp_dir("full-disk");
    let mount = dir.join("small");
    std::fs::create_dir(&mount).unwrap();
    let mounted = is_root()
        && Command::new("mount")
            .args(["-t", "tmpfs", "-o", "size=1m", "tmpfs"])
            .arg(&mount)
            .status()
            .is_ok_and(|s| s.success());
    if !mounted {
        eprintln!("skipped: a full disk needs a small tmpfs, and mounting one needs root");
        std::fs::remove_dir_all(dir).unwrap();
        return;
    }
    // 800x600 EXR: about 5.8 MB of f32 RGB, more than the 1 MiB there is.
    let r = run_within(
        &mut render(&mount.join("out.exr"), &["--width", "800", "--height", "600"]),
        Duration::from_secs(120),
    );
    let left = names(&mount);
    let umount = Command::new("umount").arg(&mount).status();
    assert_fails(&r, 1, &["out.exr", "No space left on device"], "a full disk");
    assert!(left.is_empty(), "nothing left on the full disk: {left:?}");
    assert_eq!(r.stderr.matches("No space left on device").count(), 1, "the OS reason once:\n{}", r.stderr);
    assert!(umount.is_ok_and(|s| s.success()));
    std::fs::remove_dir_all(dir).unwrap();
}
