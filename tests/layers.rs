//! The modules are layers (ARCHITECTURE.md): a lower layer never imports a higher one. This test
//! reads the sources and fails on an import that breaks the order, so the USV team can keep
//! using the perception core without pulling in robot, ROS or task code.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

/// Layer of each top-level module of the library.
const LAYERS: &[(&str, u32)] = &[
    ("geometry", 1),
    ("perception", 2),
    ("robot", 3),
    ("io", 4),
    ("sim", 4),
    ("task", 4),
    ("experiment", 4),
];

fn layer_of(module: &str) -> Option<u32> {
    LAYERS.iter().find(|(m, _)| *m == module).map(|(_, l)| *l)
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn no_module_imports_a_higher_layer() {
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut violations = Vec::new();
    for (module, layer) in LAYERS {
        let dir = src.join(module);
        if !dir.exists() {
            continue;
        }
        let mut files = Vec::new();
        rust_files(&dir, &mut files);
        for file in files {
            let text = std::fs::read_to_string(&file).unwrap();
            for (i, line) in text.lines().enumerate() {
                let code = line.split("//").next().unwrap_or("");
                for (pos, _) in code.match_indices("crate::") {
                    let rest = &code[pos + "crate::".len()..];
                    let target: String = rest
                        .chars()
                        .take_while(|c| c.is_alphanumeric() || *c == '_')
                        .collect();
                    if let Some(target_layer) = layer_of(&target) {
                        if target_layer > *layer {
                            violations.push(format!(
                                "{}:{}: `{module}` (layer {layer}) uses `{target}` (layer {target_layer})",
                                file.display(),
                                i + 1
                            ));
                        }
                    }
                }
            }
        }
    }
    assert!(
        violations.is_empty(),
        "layer violations:\n{}",
        violations.join("\n")
    );
}

#[test]
fn geometry_does_no_io_and_no_imaging() {
    let src = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("src/geometry");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    for file in files {
        let text = std::fs::read_to_string(&file).unwrap();
        for forbidden in ["std::fs", "image::", "std::net", "toml::", "serde_json"] {
            assert!(
                !text.contains(forbidden),
                "{} uses {forbidden}",
                file.display()
            );
        }
    }
}
