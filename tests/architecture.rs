//! The import arrows of ARCHITECTURE.md, read from the sources: which module of `host/`
//! uses which, with the unit tests left out (a test may use anything). CPU only.
//!
//! - the top-level modules form no circle, and the arrows the architecture forbids are absent
//!   (`scene` and `bvh` know no Vulkan, `gpu` knows no scene, nothing but the binary uses the
//!   measurement code, the scene does not know the shader composer);
//! - inside `host/scene/` and `host/measure/` the files form no circle; `syntax.rs` and
//!   `workloads.rs`, the bottom files, import no sibling;
//! - `unsafe` appears only under `host/gpu/`.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn host() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("host")
}

/// Every `.rs` file under `dir`, as (path relative to `host/`, text without its test modules).
fn sources(dir: &Path) -> Vec<(String, String)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path.strip_prefix(host()).unwrap().to_string_lossy().into_owned();
                out.push((rel, without_tests(&std::fs::read_to_string(&path).unwrap())));
            }
        }
    }
    out.sort();
    out
}

/// `text` without comments and without the item that follows each `#[cfg(test)]` (its
/// braces balanced).
fn without_tests(text: &str) -> String {
    let code: String = text
        .lines()
        .map(|l| match l.find("//") {
            Some(i) => &l[..i],
            None => l,
        })
        .collect::<Vec<_>>()
        .join("\n");
    let mut out = String::new();
    let mut rest = code.as_str();
    while let Some(at) = rest.find("#[cfg(test)]") {
        out.push_str(&rest[..at]);
        let after = &rest[at..];
        let Some(open) = after.find('{') else { break };
        let mut depth = 0;
        let mut end = after.len();
        for (i, c) in after[open..].char_indices() {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = open + i + 1;
                        break;
                    }
                }
                _ => {}
            }
        }
        rest = &after[end..];
    }
    out.push_str(rest);
    out
}

/// The identifiers that follow `prefix` in `text` (`crate::scene` gives "scene").
fn paths_after<'a>(text: &'a str, prefix: &str) -> BTreeSet<&'a str> {
    let mut out = BTreeSet::new();
    let mut rest = text;
    while let Some(at) = rest.find(prefix) {
        let before_ok = at == 0 || !rest.as_bytes()[at - 1].is_ascii_alphanumeric() && rest.as_bytes()[at - 1] != b'_';
        rest = &rest[at + prefix.len()..];
        let name_len = rest.find(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).unwrap_or(rest.len());
        if before_ok && name_len > 0 {
            out.insert(&rest[..name_len]);
        }
    }
    out
}

/// The module a file belongs to: its first path component without `.rs`.
fn top_module(rel: &str) -> String {
    rel.split('/').next().unwrap().trim_end_matches(".rs").to_string()
}

/// Names (in `text`) of the sibling files of a folder module that `text` uses: `super::X`
/// from a file of the folder, `crate::FOLDER::X`, and `X::` from its `mod.rs` (excluded here).
fn sibling_uses(text: &str, folder: &str, siblings: &BTreeSet<String>) -> BTreeSet<String> {
    let mut used: BTreeSet<String> = paths_after(text, "super::").into_iter().map(str::to_string).collect();
    used.extend(paths_after(text, &format!("crate::{folder}::")).into_iter().map(str::to_string));
    // `use super::{a, b::c}` lists several.
    let mut rest = text;
    while let Some(at) = rest.find("super::{") {
        rest = &rest[at + 8..];
        let inner = &rest[..rest.find('}').unwrap_or(rest.len())];
        used.extend(inner.split(',').map(|s| s.trim().split("::").next().unwrap().to_string()));
    }
    used.retain(|u| siblings.contains(u));
    used
}

/// A circle in `graph`, if there is one, as its nodes in order.
fn find_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        node: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        match state.get(node) {
            Some(2) => return None,
            Some(1) => {
                let from = path.iter().position(|n| n == node).unwrap();
                let mut cycle = path[from..].to_vec();
                cycle.push(node.to_string());
                return Some(cycle);
            }
            _ => {}
        }
        state.insert(node.to_string(), 1);
        path.push(node.to_string());
        for next in graph.get(node).into_iter().flatten() {
            if let Some(c) = visit(next, graph, state, path) {
                return Some(c);
            }
        }
        path.pop();
        state.insert(node.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    graph.keys().find_map(|n| visit(n, graph, &mut state, &mut Vec::new()))
}

fn top_level_graph() -> BTreeMap<String, BTreeSet<String>> {
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (rel, text) in sources(&host()) {
        let from = top_module(&rel);
        let mut used: BTreeSet<String> = paths_after(&text, "crate::").into_iter().map(str::to_string).collect();
        used.extend(paths_after(&text, "raywave::").into_iter().map(str::to_string));
        used.retain(|u| *u != from && (host().join(format!("{u}.rs")).exists() || host().join(u).is_dir()));
        graph.entry(from).or_default().extend(used);
    }
    graph
}

#[test]
fn the_top_level_modules_form_no_circle() {
    let graph = top_level_graph();
    assert!(graph.contains_key("scene") && graph.contains_key("measure"), "{graph:?}");
    if let Some(cycle) = find_cycle(&graph) {
        panic!("import circle: {}\nall arrows: {graph:#?}", cycle.join(" -> "));
    }
}

#[test]
fn the_forbidden_arrows_are_absent() {
    let graph = top_level_graph();
    let forbidden: &[(&str, &[&str])] = &[
        ("scene", &["gpu", "bvh", "shaders", "render", "query", "measure", "output"]),
        ("bvh", &["gpu", "render", "query", "measure"]),
        ("shaders", &["gpu", "bvh", "render", "query", "measure"]),
        ("gpu", &["scene", "bvh", "shaders", "render", "query", "measure", "layout"]),
        ("render", &["measure", "query"]),
        ("query", &["measure"]),
        ("output", &["scene", "gpu", "render", "measure"]),
    ];
    let mut found = Vec::new();
    for (from, targets) in forbidden {
        for to in *targets {
            if graph.get(*from).is_some_and(|s| s.contains(*to)) {
                found.push(format!("{from} -> {to}"));
            }
        }
    }
    for (from, to) in &graph {
        if from != "main" && to.contains("main") {
            found.push(format!("{from} -> main (the binary)"));
        }
    }
    assert!(found.is_empty(), "forbidden imports: {found:?}");
}

/// The sibling-file graph of `host/FOLDER/`, `mod.rs` left out (it declares the files and
/// holds the types they share).
fn folder_graph(folder: &str) -> BTreeMap<String, BTreeSet<String>> {
    let dir = host().join(folder);
    let files = sources(&dir);
    let siblings: BTreeSet<String> = files
        .iter()
        .map(|(rel, _)| rel.trim_start_matches(&format!("{folder}/")).trim_end_matches(".rs").to_string())
        .filter(|n| n != "mod")
        .collect();
    files
        .iter()
        .filter(|(rel, _)| !rel.ends_with("mod.rs"))
        .map(|(rel, text)| {
            let name = rel.trim_start_matches(&format!("{folder}/")).trim_end_matches(".rs").to_string();
            let mut used = sibling_uses(text, folder, &siblings);
            used.remove(&name);
            (name, used)
        })
        .collect()
}

#[test]
fn the_scene_files_form_no_circle_and_the_syntax_is_at_the_bottom() {
    let graph = folder_graph("scene");
    assert!(graph.contains_key("syntax") && graph.contains_key("file"), "{graph:?}");
    assert_eq!(graph["syntax"], BTreeSet::new(), "syntax.rs imports no other scene file");
    for table in ["geometry", "csg", "implicit", "shading"] {
        assert!(graph[table].contains("syntax"), "{table} reads its values through syntax.rs: {graph:?}");
        assert!(!graph[table].contains("file"), "{table} must not import file.rs, which assembles the tables");
    }
    if let Some(cycle) = find_cycle(&graph) {
        panic!("import circle in host/scene: {}", cycle.join(" -> "));
    }
}

#[test]
fn the_measurement_files_form_no_circle_and_share_one_workload_file() {
    let graph = folder_graph("measure");
    assert_eq!(graph["workloads"], BTreeSet::new(), "workloads.rs imports no other measurement file");
    for bench in ["bench", "precision", "scaling"] {
        assert!(graph[bench].contains("workloads"), "{bench}: {graph:?}");
    }
    if let Some(cycle) = find_cycle(&graph) {
        panic!("import circle in host/measure: {}", cycle.join(" -> "));
    }
}

#[test]
fn unsafe_is_only_in_the_gpu_facade() {
    let offenders: Vec<String> = sources(&host())
        .into_iter()
        .filter(|(rel, text)| {
            !rel.starts_with("gpu/") && ["unsafe {", "unsafe fn", "unsafe impl"].iter().any(|u| text.contains(u))
        })
        .map(|(rel, _)| rel)
        .collect();
    assert!(offenders.is_empty(), "unsafe outside host/gpu: {offenders:?}");
}

#[test]
fn the_reader_sees_through_comments_and_test_modules() {
    let text = "use crate::a::X; // crate::b\n#[cfg(test)]\nmod tests { use crate::c; fn f() { {} } }\nuse crate::d;";
    let code = without_tests(text);
    assert_eq!(paths_after(&code, "crate::").into_iter().collect::<Vec<_>>(), ["a", "d"]);
    let mut g = BTreeMap::new();
    g.insert("a".to_string(), BTreeSet::from(["b".to_string()]));
    g.insert("b".to_string(), BTreeSet::from(["a".to_string()]));
    assert!(find_cycle(&g).is_some());
    g.get_mut("b").unwrap().clear();
    assert!(find_cycle(&g).is_none());
}
