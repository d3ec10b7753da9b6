//! The library's layers only point down: every `crate::` path in `src/` names a module of the
//! same layer or an earlier one, and no two files of one module import each other.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The layers in order; each may use only those before it (and itself).
const LAYERS: &[&str] = &[
    "ops",
    "gpu",
    "geometry",
    "model",
    "scene",
    "partition",
    "io",
    "pipeline",
    "view",
    "bench",
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The identifiers following each occurrence of `prefix` (e.g. `crate::` → `ops`), code only:
/// line comments and everything from `#[cfg(test)]` on are skipped.
fn names_after(src: &str, prefix: &str) -> BTreeSet<String> {
    let code: String = src
        .split("#[cfg(test)]")
        .next()
        .unwrap()
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n");
    let mut out = BTreeSet::new();
    let mut rest = code.as_str();
    while let Some(i) = rest.find(prefix) {
        rest = &rest[i + prefix.len()..];
        let name: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        if !name.is_empty() {
            out.insert(name);
        }
    }
    out
}

#[test]
fn layers_only_point_down() {
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let rank = |m: &str| LAYERS.iter().position(|l| *l == m);
    let mut bad = Vec::new();
    // Per top-level module: which of its files (by sub-module name) import which.
    let mut uses: BTreeMap<(String, String), BTreeSet<String>> = BTreeMap::new();
    for f in &files {
        let rel = f.strip_prefix(&src).unwrap();
        let parts: Vec<String> = rel
            .with_extension("")
            .iter()
            .map(|c| c.to_string_lossy().into_owned())
            .collect();
        let top = parts[0].clone();
        let Some(r) = rank(&top) else {
            continue; // lib.rs, main.rs and the binary's cli/
        };
        let text = std::fs::read_to_string(f).unwrap();
        for m in names_after(&text, "crate::") {
            if let Some(rm) = rank(&m)
                && rm > r
            {
                bad.push(format!("{} uses crate::{m}", rel.display()));
            }
        }
        if parts.len() >= 2 && parts[1] != "mod" {
            let mut siblings = names_after(&text, "super::");
            siblings.extend(names_after(&text, &format!("crate::{top}::")));
            uses.insert((top.clone(), parts[1].clone()), siblings);
        }
    }
    for ((top, a), used) in &uses {
        for b in used {
            if a < b
                && uses
                    .get(&(top.clone(), b.clone()))
                    .is_some_and(|back| back.contains(a))
            {
                bad.push(format!("{top}::{a} and {top}::{b} import each other"));
            }
        }
    }
    assert!(bad.is_empty(), "layer violations:\n{}", bad.join("\n"));
}
