//! The visual sim: a window with the arm, an orbit camera ([`view`]), and natively the panels of
//! [`window`]; in the browser, the page around the canvas (`web`, in that build only). Sim time
//! is paced by [`pace`].

#[cfg(not(target_arch = "wasm32"))]
pub mod display;
pub mod pace;
#[cfg(not(target_arch = "wasm32"))]
pub mod panes;
#[cfg(not(target_arch = "wasm32"))]
pub mod record;
#[cfg(not(target_arch = "wasm32"))]
pub mod replay;
pub mod seen;
pub mod view;
#[cfg(target_arch = "wasm32")]
pub mod web;
#[cfg(not(target_arch = "wasm32"))]
pub mod window;

use bevy::prelude::*;

use crate::app::ArmsightPlugin;
use crate::robot::RobotDescription;
use crate::scenario::Scenario;
use crate::sim::record::RunRecord;
use pace::PacePlugin;
use view::ViewerPlugin;

/// Log filter for winit's warnings about the X server's settings (a virtual display has no
/// XSETTINGS and no size in millimetres): nothing armsight can act on.
#[cfg(not(target_arch = "wasm32"))]
const WINDOW_SYSTEM_LOG: &str = "winit::platform_impl::linux::x11=error";

/// Bevy's plugins as every native window sets them.
#[cfg(not(target_arch = "wasm32"))]
pub fn native_window_plugins(
    plugins: bevy::app::PluginGroupBuilder,
) -> bevy::app::PluginGroupBuilder {
    // Without pipelined rendering: on two cores the main world and the render world only contend,
    // and the camera frames come back an update sooner.
    plugins
        .disable::<bevy::render::pipelined_rendering::PipelinedRenderingPlugin>()
        .set(bevy::render::RenderPlugin {
            render_creation: crate::app::render_settings().into(),
            ..default()
        })
        // As quiet as a headless run, and colour only on a terminal (`RUST_LOG` for more).
        .set(bevy::log::LogPlugin {
            filter: format!(
                "{},{},{WINDOW_SYSTEM_LOG}",
                crate::headless::QUIET_LOG,
                crate::app::UNUSED_PLUGIN_LOG
            ),
            fmt_layer: crate::headless::plain_log_lines,
            ..default()
        })
}

/// An app with a window that runs `scenario`, paced (see [`pace`]); natively with the panels of
/// [`window`] (their options in `options`).
pub fn window_app(
    robot: RobotDescription,
    scenario: Scenario,
    #[cfg(not(target_arch = "wasm32"))] options: display::WindowOptions,
) -> App {
    let mut app = App::new();
    let plugins = DefaultPlugins
        .set(WindowPlugin {
            primary_window: Some(Window {
                title: format!("armsight - {}", scenario.name),
                canvas: Some("#armsight".into()),
                fit_canvas_to_parent: true,
                resolution: bevy::window::WindowResolution::new(1600, 900),
                ..default()
            }),
            ..default()
        })
        .build();
    #[cfg(not(target_arch = "wasm32"))]
    let plugins = native_window_plugins(plugins);
    app.add_plugins(plugins)
        .add_plugins((
            ArmsightPlugin::new(robot, scenario),
            ViewerPlugin,
            PacePlugin { wall_clock: true },
        ))
        // A window runs without end: keep the last minute of rows (at 30 frame pairs per second).
        .insert_resource(RunRecord {
            limit: Some(1800),
            ..default()
        });
    #[cfg(not(target_arch = "wasm32"))]
    app.insert_resource(options)
        .add_plugins(window::PanelsPlugin);
    app
}
