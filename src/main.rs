//! The `armsight` command: the visual sim, and headless scenario runs.

#[cfg(not(target_arch = "wasm32"))]
mod cli;

#[cfg(not(target_arch = "wasm32"))]
fn main() -> std::process::ExitCode {
    cli::main()
}

#[cfg(target_arch = "wasm32")]
fn main() {
    use armsight::scenario::{DEFAULT_SCENARIO, Scenario};
    use armsight::ui::web::query_parameter;
    let robot = armsight::robot::RobotDescription::default_robot();
    let name = query_parameter("scenario").unwrap_or_else(|| DEFAULT_SCENARIO.to_string());
    let mut scenario = Scenario::resolve(&name, &robot).unwrap_or_else(|e| {
        bevy::log::error!("{e}; running {DEFAULT_SCENARIO} instead");
        Scenario::resolve(DEFAULT_SCENARIO, &robot).expect("the built-in scenarios are valid")
    });
    // The page asks for small images on a software renderer.
    if let Some(size) = query_parameter("capture").and_then(|s| s.parse::<u32>().ok()) {
        let size = size.clamp(64, 1600);
        scenario.capture_width = size;
        scenario.capture_height = size;
    }
    let mut app = armsight::ui::window_app(robot, scenario);
    app.add_plugins(armsight::ui::web::PagePlugin);
    app.run();
}
