//! The scene's look: meshes and materials for links, markers, target and ground, and the sun.
//! Shared by the window and by the cameras that render the images vision works on.

use bevy::asset::uuid_handle;
use bevy::pbr::{Material, MaterialPlugin};
use bevy::prelude::*;
use bevy::render::render_resource::{AsBindGroup, ShaderType};
use bevy::shader::Shader;
use bevy::shader::ShaderRef;

use super::arm::{DistractorBox, LinkBody, Marker, SceneEntity, SpawnArm, TargetSphere};
use super::frame::{robot_to_bevy_transform, robot_to_bevy_vector};
use super::light::{LightChange, SceneLight};
use super::model::{ActiveScenario, RobotModel};
use super::restart::{Restart, RestartSet};
use crate::robot::description::Rgb;
use crate::scenario::{DISTRACTOR_SIDE, TARGET_COLOUR};

/// The uniform block of a [`LambertMaterial`].
#[derive(Clone, Copy, Debug, PartialEq, ShaderType)]
pub struct LambertParams {
    /// Linear RGB surface colour (alpha unused).
    pub colour: Vec4,
    /// Direction the sunlight travels, Bevy frame.
    pub sun_direction: Vec4,
    /// x: sun strength, y: ambient level.
    pub light: Vec4,
}

/// A matte surface lit by [`SceneLight`]: `colour * (ambient + sun * max(n . l, 0))`.
#[derive(Asset, TypePath, AsBindGroup, Clone, Debug)]
pub struct LambertMaterial {
    /// The shader's parameters.
    #[uniform(0)]
    pub params: LambertParams,
}

impl LambertMaterial {
    /// A material of `colour` lit by `light`.
    pub fn new(colour: Rgb, light: &SceneLight) -> Self {
        let mut m = Self {
            params: LambertParams {
                colour: Vec4::new(colour.0 as f32, colour.1 as f32, colour.2 as f32, 1.0),
                sun_direction: Vec4::ZERO,
                light: Vec4::ZERO,
            },
        };
        m.light_with(light);
        m
    }

    fn light_with(&mut self, light: &SceneLight) {
        let d = robot_to_bevy_vector(&nalgebra::Vector3::from(light.sun_direction));
        self.params.sun_direction = d.extend(0.0);
        self.params.light = Vec4::new(light.sun as f32, light.ambient as f32, 0.0, 0.0);
    }
}

/// The Lambert shader, added to the shader assets when the plugin is built.
const LAMBERT_SHADER: Handle<Shader> = uuid_handle!("5b0e6a8e-2c1d-4f7a-9a43-3d1f7c2b9e61");

impl Material for LambertMaterial {
    fn fragment_shader() -> ShaderRef {
        ShaderRef::Handle(LAMBERT_SHADER)
    }
}

/// The sky: the colour every camera clears to, behind everything (segmentation takes it for
/// background).
pub const SKY: Color = Color::srgb(0.62, 0.72, 0.85);

/// Gives every arm entity its mesh and material, adds the ground, and sets the sky.
pub struct SceneVisualsPlugin;

impl Plugin for SceneVisualsPlugin {
    fn build(&self, app: &mut App) {
        // The material bind group's index is Bevy's, filled in here rather than hard-coded.
        let source = include_str!("lambert.wgsl").replace(
            "#{MATERIAL_BIND_GROUP}",
            &bevy::pbr::MATERIAL_BIND_GROUP_INDEX.to_string(),
        );
        app.world_mut()
            .resource_mut::<Assets<Shader>>()
            .insert(
                &LAMBERT_SHADER,
                Shader::from_wgsl(source, "armsight/lambert.wgsl"),
            )
            .expect("a uuid handle always inserts");
        app.add_plugins(MaterialPlugin::<LambertMaterial>::default())
            .insert_resource(ClearColor(SKY))
            .init_resource::<SceneLight>()
            .add_systems(Startup, dress_scene.after(SpawnArm))
            .add_systems(Restart, dress_scene.in_set(RestartSet::Dress))
            .add_systems(PostUpdate, apply_scene_light.after(LightChange));
    }
}

/// Relights every material when the scene light changes.
pub fn apply_scene_light(light: Res<SceneLight>, mut materials: ResMut<Assets<LambertMaterial>>) {
    if !light.is_changed() {
        return;
    }
    for (_, material) in materials.iter_mut() {
        material.light_with(&light);
    }
}

/// Adds meshes and materials to the spawned arm and target, and spawns the ground.
pub fn dress_scene(
    mut commands: Commands,
    model: Res<RobotModel>,
    links: Query<(Entity, &LinkBody)>,
    markers: Query<(Entity, &Marker)>,
    (target, distractor): (
        Query<Entity, With<TargetSphere>>,
        Query<Entity, With<DistractorBox>>,
    ),
    (scenario, light): (Res<ActiveScenario>, Res<SceneLight>),
    (mut meshes, mut materials): (ResMut<Assets<Mesh>>, ResMut<Assets<LambertMaterial>>),
) {
    let robot = &model.description;
    let mut matte = |c: Rgb| materials.add(LambertMaterial::new(c, &light));
    for (entity, link) in &links {
        let d = &robot.links[link.index];
        if d.length <= 0.0 || d.radius <= 0.0 {
            continue;
        }
        // Bevy's cylinder runs along its local y, centred; the link's runs along z from 0.
        let body = commands
            .spawn((
                Mesh3d(meshes.add(Cylinder::new(d.radius as f32, d.length as f32))),
                MeshMaterial3d(matte(d.colour)),
                Transform::from_xyz(0.0, 0.0, d.length as f32 / 2.0)
                    .with_rotation(Quat::from_rotation_x(std::f32::consts::FRAC_PI_2)),
            ))
            .id();
        commands.entity(entity).add_child(body);
    }
    for (entity, marker) in &markers {
        let d = &robot.markers[marker.index];
        commands.entity(entity).insert((
            Mesh3d(meshes.add(Sphere::new(d.radius as f32).mesh().uv(48, 24))),
            MeshMaterial3d(matte(d.colour)),
        ));
    }
    if let Some(motion) = &scenario.scenario.target {
        for entity in &target {
            commands.entity(entity).insert((
                Mesh3d(meshes.add(Sphere::new(motion.radius as f32).mesh().uv(32, 16))),
                MeshMaterial3d(matte(TARGET_COLOUR)),
            ));
        }
        let side = DISTRACTOR_SIDE as f32;
        for entity in &distractor {
            commands.entity(entity).insert((
                Mesh3d(meshes.add(Cuboid::new(side, side, side))),
                MeshMaterial3d(matte(TARGET_COLOUR)),
            ));
        }
    }
    // Ground: a plane through the robot frame's origin, normal +z.
    commands.spawn((
        Name::new("ground"),
        SceneEntity,
        Mesh3d(meshes.add(Plane3d::new(Vec3::Z, Vec2::splat(40.0)))),
        MeshMaterial3d(matte(Rgb(0.3, 0.3, 0.3))),
        robot_to_bevy_transform(&nalgebra::Isometry3::identity()),
    ));
}
