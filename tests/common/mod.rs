//! What the window tests share.

/// Whether the pixel at (x, y) is one of egui's dark panel frames.
pub fn is_dark(image: &image::RgbaImage, x: u32, y: u32) -> bool {
    let p = image.get_pixel(x, y);
    p[0] < 60 && p[1] < 60 && p[2] < 60
}

/// How many pixels lie within 45 of `want` in every channel.
pub fn pixels_near(image: &image::RgbaImage, want: [u8; 3]) -> usize {
    image
        .pixels()
        .filter(|p| (0..3).all(|c| (p[c] as i32 - want[c] as i32).abs() < 45))
        .count()
}

/// The markers' colours as they look on screen.
pub const MARKER_COLOURS: [(&str, [u8; 3]); 4] = [
    ("green", [0, 200, 0]),
    ("yellow", [210, 210, 0]),
    ("blue", [0, 0, 210]),
    ("red", [210, 0, 0]),
];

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
