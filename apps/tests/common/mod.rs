//! Paths the CLI tests share: the repository root, the shared models beside it and the
//! Python of the test environment.

#![allow(dead_code)]

use std::path::PathBuf;

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The shared CalculiX crankshaft (`../shared/models/crankshaft-s`).
pub fn shared() -> PathBuf {
    let d = root().join("../shared/models/crankshaft-s");
    assert!(d.is_dir(), "shared model directory {} is missing (CI provides ../shared beside the clone)", d.display());
    d
}

/// The Python of the test environment `scripts/bootstrap` makes (`FEMOR_PYTHON` overrides).
pub fn python() -> PathBuf {
    let p = std::env::var_os("FEMOR_PYTHON").map(PathBuf::from).unwrap_or_else(|| root().join(".venv/bin/python"));
    assert!(
        p.exists(),
        "{} is missing: run `bash scripts/bootstrap` (it makes .venv from scripts/requirements-test.txt)",
        p.display()
    );
    p
}
