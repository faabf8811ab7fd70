//! The command line as a user meets it: the default render, bad input, devices.

mod common;

use common::{raywave, temp_dir};

#[test]
fn renders_the_default_scene_to_png_and_exr() {
    let dir = temp_dir("default");
    for name in ["out.png", "out.exr"] {
        let out = dir.join(name);
        let r = raywave().args(["render", "--width", "64", "--height", "48", "-o"]).arg(&out).output().unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let stdout = String::from_utf8_lossy(&r.stdout);
        assert!(stdout.contains("Mrays/s") && stdout.contains("BVH build"), "summary: {stdout}");
        let img = image::open(&out).unwrap();
        assert_eq!((img.width(), img.height()), (64, 48));
    }
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn bad_scene_is_a_located_error_and_writes_nothing() {
    let dir = temp_dir("bad");
    let scene = dir.join("bad.toml");
    std::fs::write(&scene, "[camera]\neye = [0, 1, 5]\nlook_at = [0, 0, 0]\nfov = 45\n\n[[sphere]]\ncenter = [0, 0, 0]\nradius = -1.0\nmaterial = \"x\"\n").unwrap();
    let out = dir.join("out.png");
    let r = raywave().arg("render").arg(&scene).arg("-o").arg(&out).output().unwrap();
    assert_eq!(r.status.code(), Some(2), "bad input exits 2");
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(stderr.contains("bad.toml:8:10"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!out.exists());
    assert!(std::fs::read_dir(&dir).unwrap().count() == 1, "no temporary files left");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn unknown_output_format_fails_before_rendering() {
    let r = raywave().args(["render", "-o", "/tmp/raywave-out.jpg"]).output().unwrap();
    assert_eq!(r.status.code(), Some(2), "bad input exits 2");
    assert!(String::from_utf8_lossy(&r.stderr).contains(".png or .exr"));
}

#[test]
fn devices_lists_at_least_one() {
    let r = raywave().arg("devices").output().unwrap();
    assert!(r.status.success());
    assert!(String::from_utf8_lossy(&r.stdout).starts_with("0: "));
}

#[test]
fn no_vulkan_driver_says_how_to_install_lavapipe() {
    let r = raywave()
        .args(["render", "-o", "/tmp/raywave-nodriver.png"])
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(stderr.contains("mesa-vulkan-drivers") && stderr.contains("lavapipe"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

#[test]
fn query_traces_a_csv_of_rays() {
    let dir = temp_dir("query");
    let rays = dir.join("rays.csv");
    // Straight down at the plane y = 0 of the analytic scene, and one ray up into nothing.
    std::fs::write(&rays, "ox,oy,oz,dx,dy,dz\n0,2,0,0,-1,0\n0,2,0,0,1,0\n1.5,3,0,0,-2,0\n").unwrap();
    let out = dir.join("hits.csv");
    let scene = common::root().join("scenes/analytic_plane.toml");
    let r = raywave().arg("query").arg(&scene).arg("--rays").arg(&rays).arg("--out").arg(&out).output().unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "t,object,prim,px,py,pz,nx,ny,nz,ex,ey,ez");
    assert!(lines[1].starts_with("2,1,0,0,0,0,0,1,0,"), "the plane (object 1, after the sphere): {}", lines[1]);
    assert_eq!(lines[2], "miss");
    // The sphere of radius 0.5 at (1.5, 1, 0): its top at y = 1.5 is t = 0.75 along (0, -2, 0).
    assert!(lines[3].starts_with("0.75,0,0,1.5,1.5,0,"), "{}", lines[3]);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn query_spawns_rays_that_read_back_and_leave_the_surface() {
    let dir = temp_dir("spawn");
    let scene = common::root().join("scenes/analytic_plane.toml");
    let rays = dir.join("rays.csv");
    std::fs::write(&rays, "0,2,0,0,-1,0\n0,2,0,0,1,0\n").unwrap();
    // Straight back up from the plane; the miss spawns an empty ray.
    let to = dir.join("to.csv");
    std::fs::write(&to, "0,1,0\n0,1,0\n").unwrap();
    let (out, spawned) = (dir.join("hits.csv"), dir.join("spawned.csv"));
    for origin in ["error-bounds", "epsilon=0.001"] {
        let r = raywave()
            .arg("query")
            .arg(&scene)
            .arg("--rays")
            .arg(&rays)
            .arg("--out")
            .arg(&out)
            .arg("--spawn")
            .arg(&to)
            .arg("--spawned")
            .arg(&spawned)
            .args(["--ray-origin", origin])
            .output()
            .unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let back = raywave::rayfile::read_rays(&spawned).unwrap();
        assert_eq!(back.len(), 2);
        if origin == "error-bounds" {
            // Just above the plane y = 0, tmin 0, to infinity.
            assert!(back[0].origin[1] > 0.0 && back[0].origin[1] < 1e-5, "{:?}", back[0]);
            assert_eq!((back[0].tmin, back[0].tmax), (0.0, f32::INFINITY));
        } else {
            assert_eq!((back[0].origin[1], back[0].tmin), (0.0, 0.001), "{:?}", back[0]);
        }
        assert!(back[1].tmin > back[1].tmax, "the miss spawns an empty ray: {:?}", back[1]);
    }
    let r = raywave().args(["render", "--ray-origin", "bounds", "-o", "/tmp/raywave-x.png"]).output().unwrap();
    assert_eq!(r.status.code(), Some(2), "clap rejects a bad strategy");
    assert!(String::from_utf8_lossy(&r.stderr).contains("expected error-bounds, epsilon or epsilon=VALUE"));
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn render_keeps_spirv_and_pipeline_caches_unless_no_cache() {
    let dir = temp_dir("caches");
    for (flag, kept) in [(None, true), (Some("--no-cache"), false)] {
        let cache = dir.join(if kept { "kept" } else { "none" });
        let mut cmd = raywave();
        cmd.args(["render", "--width", "16", "--height", "12", "--quiet", "-o"]).arg(dir.join("out.png"));
        cmd.args(flag).env("XDG_CACHE_HOME", &cache).env_remove("RAYWAVE_NO_CACHE");
        let r = cmd.output().unwrap();
        assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
        let files = |sub: &str| std::fs::read_dir(cache.join("raywave").join(sub)).map_or(0, |d| d.count());
        assert_eq!((files("spirv") > 0, files("pipelines") == 1), (kept, kept), "{flag:?}");
    }
    std::fs::remove_dir_all(dir).unwrap();
}
