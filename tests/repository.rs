//! The repository is self-contained: no file names a path outside it, and
//! every file a shipped study or fixture imports exists inside it.

use std::fs;
use std::path::{Component, Path, PathBuf};

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The project's own files: everything but build output, the virtual
/// environment, data folders and git's store.
fn project_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if path.is_dir() {
            let skip = [".git", "target", ".venv", "__pycache__", ".pytest_cache"].contains(&name.as_str())
                || (dir == repo() && name.starts_with("data"));
            if !skip {
                project_files(&path, out);
            }
        } else {
            out.push(path);
        }
    }
}

/// `path` with `.` and `..` resolved lexically.
fn normalise(path: &Path) -> PathBuf {
    let mut out = PathBuf::new();
    for c in path.components() {
        match c {
            Component::ParentDir => {
                out.pop();
            }
            Component::CurDir => {}
            other => out.push(other),
        }
    }
    out
}

#[test]
fn no_file_refers_to_a_path_outside_the_repository() {
    let mut files = Vec::new();
    project_files(&repo(), &mut files);
    assert!(files.len() > 20, "found only {} files", files.len());
    let this = repo().join("tests/repository.rs");
    // Written in two pieces so that this file does not match itself. The
    // last is the workplace's specification, which a clone does not have
    // (docs/METHOD.md is the project's own).
    let outside = [
        concat!("..", "/shared"),
        concat!("/wo", "rk/"),
        concat!("SP", "EC §"),
    ];
    let mut offenders = Vec::new();
    for f in files.iter().filter(|f| **f != this) {
        let Ok(text) = fs::read_to_string(f) else { continue };
        for (n, line) in text.lines().enumerate() {
            if outside.iter().any(|o| line.contains(o)) {
                offenders.push(format!("{}:{}: {}", f.display(), n + 1, line.trim()));
            }
        }
    }
    assert!(
        offenders.is_empty(),
        "paths outside the repository:\n{}",
        offenders.join("\n")
    );
}

#[test]
fn every_imported_file_of_a_shipped_config_is_inside_the_repository() {
    let mut files = Vec::new();
    project_files(&repo(), &mut files);
    let root = normalise(&repo());
    let mut checked = 0;
    for f in files
        .iter()
        .filter(|f| f.extension().is_some_and(|e| e == "toml"))
    {
        let text = fs::read_to_string(f).unwrap();
        for line in text.lines().filter(|l| !l.trim_start().starts_with('#')) {
            for quoted in line.split('"').skip(1).step_by(2) {
                if !(quoted.ends_with(".csv") || quoted.ends_with(".parquet")) {
                    continue;
                }
                // Relative paths start at the config file's folder.
                let target = normalise(&f.parent().unwrap().join(quoted));
                assert!(
                    target.starts_with(&root),
                    "{}: `{quoted}` resolves outside the repository",
                    f.display()
                );
                assert!(target.is_file(), "{}: `{quoted}` does not exist", f.display());
                checked += 1;
            }
        }
    }
    // studies/authors.toml and tests/fixtures/authors.toml import 6 each.
    assert!(checked >= 12, "only {checked} imported paths found");
}
