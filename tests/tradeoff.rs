//! `raywave tradeoff --quick` end to end: the sweep writes its CSV, table and plot, and the
//! converged reference (measured by its noise floor: the same setting with another seed)
//! beats every cheaper setting on error. No timing is asserted.

mod common;

use std::collections::HashMap;
use std::process::Command;

#[test]
fn quick_sweep_writes_csv_table_and_plot_and_the_reference_wins() {
    let out = std::env::temp_dir().join(format!("raywave-tradeoff-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let r = Command::new(env!("CARGO_BIN_EXE_raywave"))
        .arg("tradeoff")
        .arg(common::root().join("scenes/whitted.toml"))
        .args(["--quick", "--width", "48", "--height", "36", "--quiet", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{stderr}");
    assert!(!stderr.contains("validation error"), "{stderr}");

    let csv = std::fs::read_to_string(out.join("tradeoff.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<HashMap<&str, &str>> =
        lines.map(|l| header.iter().copied().zip(l.split(',')).collect::<HashMap<_, _>>()).collect();
    for column in ["spp", "max_depth", "min_weight", "bvh", "bvh_ms", "compile_ms", "trace_ms", "rays", "gpu_bytes"] {
        assert!(header.contains(&column), "no {column} column in {header:?}");
    }
    let kind = |k: &str| rows.iter().filter(|r| r["kind"] == k).count();
    assert_eq!((kind("reference"), kind("noise floor"), kind("default")), (1, 1, 1));
    assert!(kind("knob") >= 4 && kind("grid") >= 2, "{csv}");
    let num = |r: &HashMap<&str, &str>, c: &str| r[c].parse::<f64>().unwrap_or_else(|_| panic!("{c} = {}", r[c]));
    let reference = rows.iter().find(|r| r["kind"] == "reference").unwrap();
    assert_eq!((num(reference, "rmse"), num(reference, "flip_mean")), (0.0, 0.0));
    let floor = rows.iter().find(|r| r["kind"] == "noise floor").unwrap();
    assert!(num(floor, "rmse") > 0.0, "another seed gives another image");
    for r in rows.iter().filter(|r| !matches!(r["kind"], "reference" | "noise floor")) {
        for metric in ["rmse", "flip_mean"] {
            assert!(num(r, metric) > num(floor, metric), "{} beats the reference on {metric}:\n{csv}", r["label"]);
        }
        assert!(num(r, "rays") > 0.0 && num(r, "gpu_bytes") > 0.0);
    }
    assert!(rows.iter().any(|r| r["pareto"] == "true"));

    let table = std::fs::read_to_string(out.join("tradeoff.md")).unwrap();
    assert!(table.contains("| setting |") && table.contains("| spp=1 |"), "{table}");
    let plot = image::open(out.join("tradeoff.png")).unwrap();
    assert_eq!((plot.width(), plot.height()), (1200, 800));
    let reference_png = image::open(out.join("reference.png")).unwrap();
    assert_eq!((reference_png.width(), reference_png.height()), (48, 36));
    std::fs::remove_dir_all(&out).unwrap();
}
