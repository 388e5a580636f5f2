//! Test helpers for the artic3d workspace, used only as a `[dev-dependencies]` entry.
//!
//! One place for what the tests of every crate share:
//!
//! - where the Fox development data lives ([`fox_root`], [`fox_dev_set`]) and what a test
//!   does when it is missing (the skip/fail policy below);
//! - the in-repository fixtures: the random-weight parity cases and the checkpoint manifests
//!   ([`fixtures_dir`], [`parity_roots`], [`parity_case`], [`parity_kinds`], [`manifest_dir`]);
//! - the quadruped skeletons the tests build ([`skeletons`]);
//! - `.npy` reading ([`npy`]);
//! - the benchmarks' peak memory and CPU time ([`process`]);
//! - scratch folders ([`scratch_dir`]).
//!
//! # The Fox data policy
//!
//! The Fox development set (the glTF Fox and the renders of `dev/`) is not part of the
//! repository. [`FOX_DIR_ENV`] (`ARTIC3D_FOX_DIR`) names its root, the folder holding `Fox.glb`
//! and `dev/`; without it the root is `../shared/data/fox` beside the workspace. A test that
//! needs it starts with
//!
//! ```no_run
//! let Some(fox) = artic3d_testkit::fox_root() else { return };
//! # let _ = fox;
//! ```
//!
//! When the data is there it is returned. When it is not, a `SKIPPED: …` line naming the
//! test, the path and the variable to set goes to the standard error stream (straight to it,
//! so `cargo test`'s output capture does not hide it) and the test returns early. When the
//! environment variable `CI` is `true`, missing data is a failure instead: the call panics
//! with the same message.
#![deny(missing_docs)]

use std::io::Write;
use std::path::{Path, PathBuf};

pub mod npy;
pub mod process;
pub mod skeletons;

/// The environment variable naming the Fox root (the folder holding `Fox.glb` and `dev/`).
pub const FOX_DIR_ENV: &str = "ARTIC3D_FOX_DIR";

/// The environment variable naming an extra folder of parity cases (the fixtures README's
/// layout), read in addition to the in-repository ones.
pub const PARITY_DIR_ENV: &str = "ARTIC3D_PARITY_DIR";

/// The environment variable selecting parity kinds (comma-separated, e.g. `clip_vision,tokenizer`).
pub const PARITY_KINDS_ENV: &str = "ARTIC3D_PARITY_KINDS";

/// The workspace root (the folder of the workspace `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    here.parent().expect("artic3d-testkit lives in the workspace root").to_path_buf()
}

/// Where the Fox root is looked for: `ARTIC3D_FOX_DIR` when set, else `../shared/data/fox`
/// beside the workspace. Whether it holds the data is [`fox_root`]'s business.
pub fn fox_root_location() -> PathBuf {
    match std::env::var_os(FOX_DIR_ENV) {
        Some(dir) => PathBuf::from(dir),
        None => workspace_root().parent().unwrap_or(Path::new("/")).join("shared/data/fox"),
    }
}

/// The Fox root (the folder holding `Fox.glb` and `dev/`), or `None` after a visible
/// `SKIPPED: …` line when it is missing; panics instead when `CI` is `true` (see the crate
/// docs).
pub fn fox_root() -> Option<PathBuf> {
    let root = fox_root_location();
    if root.join("Fox.glb").is_file() && root.join("dev").is_dir() {
        Some(root)
    } else {
        missing_fox_data(&root);
        None
    }
}

/// One set of the Fox development data, `dev/<name>` of the Fox root (`clean`, `noisy`),
/// with the same skip/fail policy as [`fox_root`]; a set counts as present when its
/// `gt.json` is there.
pub fn fox_dev_set(name: &str) -> Option<PathBuf> {
    let set = fox_root()?.join("dev").join(name);
    if set.join("gt.json").is_file() {
        Some(set)
    } else {
        missing_fox_data(&set);
        None
    }
}

/// Whether the environment variable `CI` is `true` (missing data then fails a test).
pub fn in_ci() -> bool {
    std::env::var("CI").is_ok_and(|v| v == "true")
}

fn missing_fox_data(path: &Path) {
    let test = std::thread::current().name().filter(|n| *n != "main").map(|n| format!("{n}: ")).unwrap_or_default();
    let what = format!(
        "{test}Fox development data not found at {} (set {FOX_DIR_ENV} to the Fox root, the folder holding Fox.glb \
         and dev/; default ../shared/data/fox beside the workspace)",
        path.display()
    );
    if in_ci() {
        panic!("{what}; CI=true requires it");
    }
    skipped(&what);
}

/// Writes `SKIPPED: {what}` to the standard error stream directly, past `cargo test`'s
/// output capture, so that a skipped check is visible in a normal test run.
pub fn skipped(what: &str) {
    let _ = writeln!(std::io::stderr().lock(), "SKIPPED: {what}");
}

/// The in-repository fixtures folder, `fixtures/` at the workspace root (its README says
/// what is in it and where it comes from).
pub fn fixtures_dir() -> PathBuf {
    workspace_root().join("fixtures")
}

/// The in-repository folders of parity cases: `fixtures/parity` (weights ~ N(0, 0.05)) and
/// `fixtures/parity-std02` (weights ~ N(0, 0.2), where activations reach the ranges real
/// checkpoints produce and approximations such as a tanh GELU show).
pub const PARITY_SETS: [&str; 2] = ["parity", "parity-std02"];

/// The folders parity cases are collected from: the repository's [`PARITY_SETS`], plus the
/// folder `ARTIC3D_PARITY_DIR` names when it is set.
pub fn parity_roots() -> Vec<PathBuf> {
    let mut roots: Vec<PathBuf> = PARITY_SETS.iter().map(|set| fixtures_dir().join(set)).collect();
    if let Some(extra) = std::env::var_os(PARITY_DIR_ENV) {
        roots.push(PathBuf::from(extra));
    }
    roots
}

/// The parity kinds `ARTIC3D_PARITY_KINDS` selects, or `None` (every kind) when it is unset.
pub fn parity_kinds() -> Option<Vec<String>> {
    std::env::var(PARITY_KINDS_ENV).ok().map(|s| s.split(',').map(|k| k.trim().to_string()).collect())
}

/// One in-repository parity case folder, `fixtures/parity/<name>`; panics with the path when
/// it is missing.
pub fn parity_case(name: &str) -> PathBuf {
    existing_dir(fixtures_dir().join("parity").join(name), "parity case")
}

/// One in-repository checkpoint manifest folder, `fixtures/manifests/<arch>`; panics with the
/// path when it is missing.
pub fn manifest_dir(arch: &str) -> PathBuf {
    existing_dir(fixtures_dir().join("manifests").join(arch), "manifest")
}

fn existing_dir(dir: PathBuf, what: &str) -> PathBuf {
    assert!(dir.is_dir(), "{what} fixtures not found: {} (they are part of the repository)", dir.display());
    dir
}

/// A fresh, empty scratch folder in the system's temporary folder, unique to this test
/// process, `prefix` and `name`: `artic3d-{prefix}-{pid}-{name}`. An older folder of that
/// name is removed first.
pub fn scratch_dir(prefix: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("artic3d-{prefix}-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("creating scratch folder {}: {e}", dir.display()));
    dir
}
