//! The repository stands alone: no source, config, script or document in it
//! names a path outside it (the design it follows is in docs/design/).

use std::path::{Path, PathBuf};

/// What a path outside the repository looks like in text: the shared folder
/// beside the checkout, or an absolute path into this machine's work tree.
/// Built from parts, so this file does not name them itself.
fn outside_markers() -> Vec<String> {
    let shared = ["..", "shared"].join("/");
    let spec = ["shared", "spec"].join("/");
    let work = ["", "work", ""].join("/");
    vec![shared, spec, work]
}

/// Every text file of the repository, but build output and git's own.
fn files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let path = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        if path.is_dir() {
            if !matches!(name.as_str(), "target" | ".git" | "out") {
                files(&path, out);
            }
        } else {
            out.push(path);
        }
    }
}

#[test]
fn no_file_names_a_path_outside_the_repository() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("the workspace root").to_path_buf();
    let mut all = Vec::new();
    files(&root, &mut all);
    assert!(all.len() > 100, "the walk found the repository ({} files)", all.len());
    let markers = outside_markers();
    let mut found = Vec::new();
    for path in &all {
        // Binary files (figures, records) are not read as text.
        let Ok(text) = std::fs::read_to_string(path) else { continue };
        for (i, line) in text.lines().enumerate() {
            if let Some(m) = markers.iter().find(|m| line.contains(m.as_str())) {
                found.push(format!("{}:{}: names `{m}`", path.strip_prefix(&root).unwrap_or(path).display(), i + 1));
            }
        }
    }
    assert!(found.is_empty(), "paths outside the repository:\n{}", found.join("\n"));
}
