// The "real camera": a textured, lit triangle raster with a depth test.
// Lighting is Lambertian and per vertex (Gouraud), the same model as the soft renderer:
// colour = texture * base_color * interpolated(ambient + directional * max(n.l, 0)), clamped to 1.
// With light.z set it draws base_color flat instead: an object id per pixel.

struct Draw {
    clip_from_object: mat4x4<f32>,
    world_from_object: mat4x4<f32>,
    // xyz: unit world direction towards the light.
    light_dir: vec4<f32>,
    // x: ambient intensity, y: directional intensity, z: 1 draws base_color flat (object ids).
    light: vec4<f32>,
    base_color: vec4<f32>,
}

@group(0) @binding(0) var<uniform> draw: Draw;
@group(0) @binding(1) var albedo: texture_2d<f32>;
@group(0) @binding(2) var albedo_sampler: sampler;

struct VertexIn {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
}

struct VertexOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) shade: f32,
    @location(1) uv: vec2<f32>,
}

@vertex
fn vs_main(v: VertexIn) -> VertexOut {
    var out: VertexOut;
    out.clip = draw.clip_from_object * vec4<f32>(v.position, 1.0);
    let n = normalize((draw.world_from_object * vec4<f32>(v.normal, 0.0)).xyz);
    out.shade = draw.light.x + draw.light.y * max(dot(n, draw.light_dir.xyz), 0.0);
    out.uv = v.uv;
    return out;
}

@fragment
fn fs_main(f: VertexOut) -> @location(0) vec4<f32> {
    if draw.light.z > 0.5 {
        return draw.base_color;
    }
    let texel = textureSample(albedo, albedo_sampler, f.uv) * draw.base_color;
    return vec4<f32>(min(texel.rgb * f.shade, vec3<f32>(1.0)), 1.0);
}
