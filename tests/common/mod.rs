//! What the integration tests share.

/// Whether a test that needs `what` can run here. A missing capability skips the test on a
/// developer's machine, but under CI (the `CI` variable set, as `.ci/run` sets it) it fails the
/// test: a green run must have run everything.
pub fn capable(what: &str, available: bool) -> bool {
    if !available {
        assert!(std::env::var_os("CI").is_none(), "CI: this test needs {what}, which this machine lacks");
        eprintln!("skipped: {what} is not available");
    }
    available
}

/// Whether `program ARGS` runs and succeeds.
pub fn runs(program: &str, args: &[&str]) -> bool {
    std::process::Command::new(program).args(args).output().is_ok_and(|o| o.status.success())
}
