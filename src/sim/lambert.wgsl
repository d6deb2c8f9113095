// A matte (Lambert) surface lit by one sun and an ambient light: colour * (ambient + sun * max(n.l, 0)).
// Far cheaper per pixel than the PBR shader on a software rasteriser, and the same model of light
// that the assignment's simulator used for these plain coloured shapes.

struct LambertParams {
    colour: vec4<f32>,
    // Direction the sunlight travels, world (Bevy) frame.
    sun_direction: vec4<f32>,
    // x: sun strength, y: ambient level.
    light: vec4<f32>,
}

@group(#{MATERIAL_BIND_GROUP}) @binding(0) var<uniform> material: LambertParams;

struct FragmentInput {
    @builtin(position) position: vec4<f32>,
    @location(0) world_position: vec4<f32>,
    @location(1) world_normal: vec3<f32>,
}

@fragment
fn fragment(in: FragmentInput) -> @location(0) vec4<f32> {
    let n = normalize(in.world_normal);
    let diffuse = max(dot(n, -material.sun_direction.xyz), 0.0);
    let shade = material.light.y + material.light.x * diffuse;
    return vec4<f32>(material.colour.rgb * shade, 1.0);
}
