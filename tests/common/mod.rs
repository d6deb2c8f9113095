//! What the window tests share.

/// Runs `armsight` with `args` on a display: the one set, else Xvfb's (`xvfb-run`, installed by
/// `scripts/setup`); asserts it succeeded and returns its stdout.
pub fn on_display(args: &[&str]) -> String {
    let bin = env!("CARGO_BIN_EXE_armsight");
    let output = if std::env::var_os("DISPLAY").is_some() {
        std::process::Command::new(bin).args(args).output()
    } else {
        std::process::Command::new("xvfb-run")
            .args(["-a", "-s", "-screen 0 1600x900x24", bin])
            .args(args)
            .output()
    }
    .expect("the window runs (xvfb-run is installed by scripts/setup)");
    let stdout = String::from_utf8_lossy(&output.stdout).into_owned();
    assert!(
        output.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    stdout
}
