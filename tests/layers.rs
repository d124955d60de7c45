//! The house's rules, checked on the source: the top-level modules form no circle, the model knows
//! nothing of the node's wiring, and anyhow stays in the command layer.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

fn src() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// Every .rs file under src/, with the top-level module it belongs to.
fn rust_files() -> Vec<(String, std::path::PathBuf)> {
    let (src, mut files, mut stack) = (src(), Vec::new(), vec![src()]);
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let top = path.strip_prefix(&src).unwrap().components().next().unwrap().as_os_str().to_string_lossy().trim_end_matches(".rs").to_string();
                files.push((top, path));
            }
        }
    }
    files
}

/// Top-level module -> the top-level modules its non-test code names as `crate::x`.
fn module_graph() -> BTreeMap<String, BTreeSet<String>> {
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (top, path) in rust_files().into_iter().filter(|(top, _)| top != "lib" && top != "main") {
        let text = std::fs::read_to_string(&path).unwrap();
        let code = text.split("#[cfg(test)]").next().unwrap();
        let names = graph.entry(top.clone()).or_default();
        for line in code.lines().filter(|l| !l.trim_start().starts_with("//")) {
            for part in line.split("crate::").skip(1) {
                let name: String = part.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                if !name.is_empty() && name != top {
                    names.insert(name);
                }
            }
        }
    }
    graph
}

/// A circle through `start`, if there is one.
fn circle_through(graph: &BTreeMap<String, BTreeSet<String>>, start: &str) -> Option<Vec<String>> {
    let mut stack = vec![vec![start.to_string()]];
    let mut seen = BTreeSet::new();
    while let Some(path) = stack.pop() {
        for next in graph.get(path.last().unwrap()).into_iter().flatten() {
            if next == start {
                return Some([path.clone(), vec![next.clone()]].concat());
            }
            if seen.insert(next.clone()) {
                stack.push([path.clone(), vec![next.clone()]].concat());
            }
        }
    }
    None
}

#[test]
fn top_level_modules_form_no_circle() {
    let graph = module_graph();
    assert!(graph.len() > 15, "found only {:?}", graph.keys());
    for module in graph.keys() {
        if let Some(circle) = circle_through(&graph, module) {
            panic!("modules in a circle: {}", circle.join(" -> "));
        }
    }
}

#[test]
fn the_model_and_the_stages_do_not_reach_up_to_the_wiring() {
    let graph = module_graph();
    for low in ["model", "frame", "scan", "framing", "source", "publish", "codec", "payload", "sim", "dataset", "recording"] {
        for high in ["pipeline", "config", "commands", "cli"] {
            assert!(!graph[low].contains(high), "{low} uses crate::{high}");
        }
    }
}

#[test]
fn the_circle_finder_finds_circles() {
    let graph: BTreeMap<String, BTreeSet<String>> =
        [("a", "b"), ("b", "c"), ("c", "a")].into_iter().map(|(x, y)| (x.to_string(), BTreeSet::from([y.to_string()]))).collect();
    assert_eq!(circle_through(&graph, "a").unwrap(), ["a", "b", "c", "a"]);
}

#[test]
fn anyhow_is_only_in_the_command_layer() {
    let files = rust_files();
    assert!(files.iter().any(|(top, _)| top == "commands"));
    for (_, path) in files.iter().filter(|(top, _)| top != "commands") {
        assert!(!std::fs::read_to_string(path).unwrap().contains("anyhow"), "{} uses anyhow", path.display());
    }
}
