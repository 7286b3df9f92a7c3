//! The layout ARCHITECTURE.md draws, kept true: within each crate no top-level module imports
//! one that imports it back, and the simulator links neither zenoh, tokio nor burn.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

/// Every `.rs` file below `dir`.
fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let p = e.unwrap().path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The names that follow `prefix` in `text` (`crate::` gives the top modules a file names).
fn named_after(text: &str, prefix: &str) -> BTreeSet<String> {
    text.match_indices(prefix)
        .filter(|(i, _)| !text[..*i].ends_with(|c: char| c.is_alphanumeric() || c == '_'))
        .map(|(i, _)| {
            let rest = &text[i + prefix.len()..];
            rest.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect::<String>()
        })
        .filter(|n| !n.is_empty())
        .collect()
}

/// Each top-level module of the crate whose sources are in `src`, with the top-level modules its
/// code (tests left out) names.
fn module_graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    sources(src, &mut files);
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(src).unwrap();
        let parts: Vec<&str> = rel.iter().map(|p| p.to_str().unwrap()).collect();
        let top = parts[0].trim_end_matches(".rs").to_owned();
        if top == "lib" || top == "main" {
            continue;
        }
        let text = std::fs::read_to_string(&f).unwrap();
        let code: String = text
            .split("#[cfg(test)]")
            .next()
            .unwrap_or_default()
            .lines()
            .filter(|l| !l.trim_start().starts_with("//"))
            .collect::<Vec<_>>()
            .join("\n");
        let code = code.as_str();
        let mut names = named_after(code, "crate::");
        // `super::` from a top-level module's own file is the crate root.
        if parts.len() == 1 || (parts.len() == 2 && parts[1] == "mod.rs") {
            names.extend(named_after(code, "super::"));
        }
        names.remove(&top);
        graph.entry(top).or_default().extend(names);
    }
    let tops: BTreeSet<String> = graph.keys().cloned().collect();
    for deps in graph.values_mut() {
        deps.retain(|d| tops.contains(d));
    }
    graph
}

/// A cycle of the graph, if it has one.
fn cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        n: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(i) = path.iter().position(|p| p == n) {
            let mut c = path[i..].to_vec();
            c.push(n.to_owned());
            return Some(c);
        }
        if done.contains(n) {
            return None;
        }
        path.push(n.to_owned());
        for d in graph.get(n).into_iter().flatten() {
            if let Some(c) = visit(d, graph, path, done) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(n.to_owned());
        None
    }
    let mut done = BTreeSet::new();
    graph.keys().find_map(|n| visit(n, graph, &mut Vec::new(), &mut done))
}

#[test]
fn no_top_level_module_of_a_crate_imports_one_that_imports_it() {
    for krate in ["protocol", "sim", "actor", "learner", "discriminator", "python", "."] {
        let src = Path::new(ROOT).join(krate).join("src");
        let graph = module_graph(&src);
        assert!(graph.len() > 1 || krate == "actor", "{}: no modules found", src.display());
        if let Some(c) = cycle(&graph) {
            panic!("{}: an import circle: {}", src.display(), c.join(" -> "));
        }
    }
}

#[test]
fn the_check_finds_a_circle_where_there_is_one() {
    let graph: BTreeMap<String, BTreeSet<String>> = [
        ("a".to_owned(), BTreeSet::from(["b".to_owned()])),
        ("b".to_owned(), BTreeSet::from(["c".to_owned()])),
        ("c".to_owned(), BTreeSet::from(["a".to_owned()])),
    ]
    .into();
    assert_eq!(cycle(&graph), Some(vec!["a".into(), "b".into(), "c".into(), "a".into()]));
    assert_eq!(
        named_after("use crate::x::y; notcrate::z; crate::w", "crate::"),
        BTreeSet::from(["x".into(), "w".into()])
    );
}

#[test]
fn the_simulator_and_the_python_package_link_neither_zenoh_nor_tokio_nor_burn() {
    for package in ["mag-sim", "mag-python"] {
        assert_links_none_of_the_runtime(package);
    }
}

fn assert_links_none_of_the_runtime(package: &str) {
    let o = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
        .current_dir(ROOT)
        .args(["tree", "--offline", "--prefix", "none", "-f", "{p}", "-e", "normal,build", "-p", package])
        .output()
        .expect("cargo runs");
    assert!(o.status.success(), "cargo tree: {}", String::from_utf8_lossy(&o.stderr));
    let tree = String::from_utf8_lossy(&o.stdout);
    assert!(tree.lines().any(|l| l.starts_with("mag-protocol ")), "{tree}");
    let linked: Vec<&str> = tree
        .lines()
        .filter(|l| {
            ["zenoh", "tokio", "burn"]
                .iter()
                .any(|n| l.starts_with(&format!("{n} ")) || l.starts_with(&format!("{n}-")))
        })
        .collect();
    assert!(linked.is_empty(), "{package} links {linked:?}");
}

/// The layers of the `mag` library, as its crate documentation lists them, bottom first.
const LAYERS: [&[&str]; 4] = [
    &["setting", "run_config", "summary", "ledger", "trace"],
    &["config_doc", "policy", "demo", "plot", "table", "progress"],
    &["run_end", "validation", "sync_run", "learn", "runtime"],
    &["experiment", "eval", "scene_sweep", "inspect", "certs", "bench", "onnx"],
];

#[test]
fn no_module_of_the_library_imports_one_of_a_higher_layer() {
    let graph = module_graph(&Path::new(ROOT).join("src"));
    let layer = |m: &str| LAYERS.iter().position(|l| l.contains(&m));
    for (m, deps) in &graph {
        let Some(own) = layer(m) else { panic!("src/{m} is in no layer of tests/architecture.rs") };
        for d in deps {
            let theirs = layer(d).unwrap_or_else(|| panic!("src/{d} is in no layer"));
            assert!(theirs <= own, "src/{m} (layer {own}) imports src/{d} (layer {theirs})");
        }
    }
}
