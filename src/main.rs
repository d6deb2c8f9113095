//! The `armsight` command: the visual sim, and headless scenario runs.

#[cfg(not(target_arch = "wasm32"))]
mod cli;

#[cfg(not(target_arch = "wasm32"))]
fn main() -> std::process::ExitCode {
    cli::main()
}

#[cfg(target_arch = "wasm32")]
fn main() {
    let robot = armsight::robot::RobotDescription::default_robot();
    let scenario =
        armsight::scenario::Scenario::resolve(armsight::scenario::DEFAULT_SCENARIO, &robot)
            .expect("the built-in scenarios are valid (checked by tests)");
    armsight::ui::window_app(robot, scenario).run();
}
