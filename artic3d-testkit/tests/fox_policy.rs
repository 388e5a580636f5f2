//! The Fox data policy: missing data is a visible skip, and a failure under `CI=true`. Each
//! case runs this test binary again as a child with the environment of the case.

use std::process::{Command, Output};

const CHILD: &str = "ARTIC3D_TESTKIT_POLICY_CHILD";

/// Runs `child_looks_for_missing_fox_data` in a child process with the Fox root at a path
/// that does not exist, `CI` set to `ci` (or unset).
fn child(ci: Option<&str>) -> Output {
    let mut cmd = Command::new(std::env::current_exe().unwrap());
    cmd.args(["--exact", "child_looks_for_missing_fox_data", "--test-threads", "2"])
        .env(CHILD, "1")
        .env(artic3d_testkit::FOX_DIR_ENV, "/nonexistent/fox");
    match ci {
        Some(v) => cmd.env("CI", v),
        None => cmd.env_remove("CI"),
    };
    cmd.output().unwrap()
}

#[test]
fn child_looks_for_missing_fox_data() {
    if std::env::var_os(CHILD).is_none() {
        return;
    }
    assert!(artic3d_testkit::fox_root().is_none());
    assert!(artic3d_testkit::fox_dev_set("clean").is_none());
}

#[test]
fn missing_fox_data_skips_visibly_and_fails_under_ci() {
    for ci in [None, Some("false")] {
        let out = child(ci);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "CI={ci:?}: {err}");
        // Visible although the child's harness captures test output.
        let line = err.lines().find(|l| l.starts_with("SKIPPED: ")).unwrap_or_else(|| panic!("no SKIPPED line: {err}"));
        assert!(line.contains("child_looks_for_missing_fox_data"), "{line}");
        assert!(line.contains("/nonexistent/fox") && line.contains("ARTIC3D_FOX_DIR"), "{line}");
    }
    let out = child(Some("true"));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "{stdout}");
    assert!(stdout.contains("/nonexistent/fox") && stdout.contains("CI=true requires it"), "{stdout}");
}
