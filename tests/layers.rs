//! The house's rules, checked on the source: no modules in any folder form a circle (the top level
//! is the crate's folder), the model and the stages know nothing of the node's wiring or of
//! training, and anyhow stays in the command layer.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// A module's path from the crate root: `a::b` for src/a/b.rs and src/a/b/mod.rs.
type ModPath = Vec<String>;

fn src() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// Every .rs file under src/, as its module path and its text before any `#[cfg(test)]`.
fn modules() -> Vec<(ModPath, String)> {
    let (src, mut files, mut stack) = (src(), Vec::new(), vec![src()]);
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let rel = path.strip_prefix(&src).unwrap().with_extension("");
                let mut module: ModPath = rel.components().map(|c| c.as_os_str().to_string_lossy().into_owned()).collect();
                if matches!(module.last().map(String::as_str), Some("mod" | "lib" | "main")) {
                    module.pop();
                }
                let text = std::fs::read_to_string(&path).unwrap();
                files.push((module, text.split("#[cfg(test)]").next().unwrap().to_string()));
            }
        }
    }
    files
}

/// The paths a `use` or an expression names after a `crate::`/`super::` prefix, groups expanded:
/// `a::{b, c::d}` -> `a::b`, `a::c::d`.
fn paths_after(text: &str) -> Vec<ModPath> {
    fn path(chars: &[char], i: &mut usize, prefix: &ModPath, out: &mut Vec<ModPath>) {
        let mut segs = prefix.clone();
        loop {
            while chars.get(*i).is_some_and(|c| c.is_whitespace()) {
                *i += 1;
            }
            if chars.get(*i) == Some(&'{') {
                *i += 1;
                loop {
                    path(chars, i, &segs, out);
                    while chars.get(*i).is_some_and(|c| c.is_whitespace()) {
                        *i += 1;
                    }
                    match chars.get(*i) {
                        Some(',') => *i += 1,
                        Some('}') => {
                            *i += 1;
                            return;
                        }
                        _ => return,
                    }
                    if chars.get(*i..).is_some_and(|r| r.iter().find(|c| !c.is_whitespace()) == Some(&'}')) {
                        while chars[*i] != '}' {
                            *i += 1;
                        }
                        *i += 1;
                        return;
                    }
                }
            }
            let start = *i;
            while chars.get(*i).is_some_and(|c| c.is_alphanumeric() || *c == '_') {
                *i += 1;
            }
            if *i == start {
                break;
            }
            segs.push(chars[start..*i].iter().collect());
            if chars.get(*i..*i + 2) == Some(&[':', ':']) {
                *i += 2;
            } else {
                break;
            }
        }
        if segs.len() > prefix.len() || prefix.is_empty() {
            out.push(segs);
        }
    }
    let chars: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    path(&chars, &mut i, &Vec::new(), &mut out);
    out
}

/// The modules `module`'s text names, each resolved to the deepest known module on its path.
fn references(module: &ModPath, text: &str, known: &BTreeSet<ModPath>) -> BTreeSet<ModPath> {
    let mut found = BTreeSet::new();
    for line in text.lines().filter(|l| !l.trim_start().starts_with("//")) {
        for (at, _) in line.match_indices("crate::").chain(line.match_indices("super::")).chain(line.match_indices("self::")) {
            if at > 0 && line[..at].ends_with(|c: char| c.is_alphanumeric() || c == '_' || c == ':') {
                continue; // `super::super::` is read from its first `super`
            }
            let mut base: ModPath = Vec::new();
            let mut rest = &line[at..];
            if let Some(r) = rest.strip_prefix("crate::") {
                rest = r;
            } else if rest.starts_with("self::") {
                base = module.clone();
                rest = &rest["self::".len()..];
            } else {
                base = module.clone();
                while let Some(r) = rest.strip_prefix("super::") {
                    base.pop();
                    rest = r;
                }
            }
            for p in paths_after(rest) {
                let full: ModPath = base.iter().cloned().chain(p).collect();
                if let Some(n) = (1..=full.len()).rev().find(|&n| known.contains(&full[..n])) {
                    found.insert(full[..n].to_vec());
                }
            }
        }
    }
    found
}

/// Folder -> (its module -> the modules of the same folder it uses, through any file inside it).
fn folder_graphs(modules: &[(ModPath, String)]) -> BTreeMap<ModPath, BTreeMap<String, BTreeSet<String>>> {
    let known: BTreeSet<ModPath> = modules.iter().map(|(m, _)| m.clone()).collect();
    let mut graphs: BTreeMap<ModPath, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for (module, text) in modules.iter().filter(|(m, _)| !m.is_empty()) {
        graphs.entry(module[..module.len() - 1].to_vec()).or_default().entry(module.last().unwrap().clone()).or_default();
        for target in references(module, text, &known) {
            let common = module.iter().zip(&target).take_while(|(a, b)| a == b).count();
            if common < module.len() && common < target.len() {
                graphs.entry(module[..common].to_vec()).or_default().entry(module[common].clone()).or_default().insert(target[common].clone());
            }
        }
    }
    graphs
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

/// Every circle, one per folder at most, as "folder: a -> b -> a".
fn circles(graphs: &BTreeMap<ModPath, BTreeMap<String, BTreeSet<String>>>) -> Vec<String> {
    graphs
        .iter()
        .filter_map(|(folder, graph)| graph.keys().find_map(|m| circle_through(graph, m)).map(|c| format!("{}: {}", if folder.is_empty() { "src".into() } else { folder.join("/") }, c.join(" -> "))))
        .collect()
}

#[test]
fn no_modules_in_any_folder_form_a_circle() {
    let graphs = folder_graphs(&modules());
    assert!(graphs[&vec![]].len() > 15, "found only {:?}", graphs[&vec![]].keys());
    assert!(graphs.len() > 8, "found only the folders {:?}", graphs.keys());
    assert_eq!(circles(&graphs), Vec::<String>::new());
}

#[test]
fn the_model_and_the_stages_do_not_reach_up_to_the_wiring_or_into_training() {
    let graphs = folder_graphs(&modules());
    let top = &graphs[&vec![]];
    for low in ["model", "frame", "framing", "scan", "source", "reconstruct", "publish", "codec", "payload", "sim", "dataset", "recording", "ros2", "shm", "connect", "listen", "transport"] {
        assert!(top.contains_key(low), "no module {low}");
        for high in ["pipeline", "config", "commands", "cli", "bench"] {
            assert!(!top[low].contains(high), "{low} uses crate::{high}");
        }
    }
    for node in ["model", "reconstruct", "pipeline", "bench", "connect"] {
        assert!(!top[node].contains("training"), "{node} uses crate::training: prediction lives in the model");
    }
}

#[test]
fn the_circle_finder_finds_circles_inside_a_folder() {
    let module = |path: &str, text: &str| (path.split("::").map(String::from).collect::<ModPath>(), text.to_string());
    let modules = [
        module("commands", "mod bench; mod soak;"),
        module("commands::bench", "use super::CommandError;\nuse super::soak::soak;"),
        module("commands::soak", "use super::{CommandError, bench::{TimedSink, percentile}};"),
        module("model", "pub mod infer;"),
        module("model::infer", "use crate::payload::Scan;"),
        module("payload", ""),
        module("pipeline", "use crate::model::infer::Model;"),
    ];
    let graphs = folder_graphs(&modules);
    assert_eq!(graphs[&vec!["commands".to_string()]]["soak"], BTreeSet::from(["bench".to_string()]));
    assert_eq!(graphs[&vec![]]["pipeline"], BTreeSet::from(["model".to_string()]));
    assert_eq!(circles(&graphs), ["commands: bench -> soak -> bench"]);
    let straight = [module("a", "use crate::b;"), module("b", "use crate::c::{x, y::z};"), module("c", "")];
    assert_eq!(circles(&folder_graphs(&straight)), Vec::<String>::new());
    let round = [module("a", "use crate::b;"), module("b", "x = crate::{c::f, d}();"), module("c", "crate::a::g();"), module("d", "")];
    assert_eq!(circles(&folder_graphs(&round)), ["src: a -> b -> c -> a"]);
}

#[test]
fn anyhow_is_only_in_the_command_layer() {
    let files = modules();
    assert!(files.iter().any(|(m, _)| m.first().is_some_and(|t| t == "commands")));
    for (module, text) in files.iter().filter(|(m, _)| m.first().is_none_or(|t| t != "commands")) {
        assert!(!text.contains("anyhow"), "{} uses anyhow", module.join("::"));
    }
}
