//! The Python package (`python/`, `import mag_auv`) through its own tests (`python/tests/`, run
//! with pytest by the interpreter `MAG_PYTHON` names, into which `.ci/run` installs the package;
//! see the README): Gymnasium's and Stable-Baselines3's checkers, bit-for-bit equality with
//! `mag eval --trace`, the vector environment against single ones, Pendulum-v1 against
//! Gymnasium's, and bad input.

use std::process::Command;

#[test]
fn the_python_packages_tests_pass() {
    let python = std::env::var("MAG_PYTHON").unwrap_or_else(|_| "python3".into());
    let o = Command::new(&python)
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider"])
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/python/tests"))
        .env("MAG_BIN", env!("CARGO_BIN_EXE_mag"))
        .output()
        .unwrap_or_else(|e| {
            panic!("{python} does not start ({e}): set MAG_PYTHON to the interpreter of the README")
        });
    let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "python/tests with {python}:\n{text}");
    // pytest's exit code 5 (nothing collected) is a failure too, but say how many ran.
    let summary = text.lines().rev().find(|l| l.contains(" passed")).unwrap_or_default();
    eprintln!("python/tests: {summary}");
}
