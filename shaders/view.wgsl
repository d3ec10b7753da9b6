// The results viewer: points as screen-aligned squares of a fixed size in pixels (or single
// pixels), camera frustums as lines, depth-tested, in the colours the host chose.

struct View {
    clip_from_world: mat4x4<f32>,
    // The target's size in pixels.
    viewport: vec2<f32>,
    // The side of a point's square in pixels.
    point_size: f32,
    _pad: f32,
}

@group(0) @binding(0) var<uniform> view: View;

struct VsOut {
    @builtin(position) position: vec4<f32>,
    @location(0) color: vec4<f32>,
}

// One instance per point, four vertices per instance (a triangle strip). The offset is added in
// clip space, scaled by w, so that after the perspective divide it is exactly point_size / 2
// pixels to each side (NDC spans 2 across the viewport); every corner keeps the centre's depth.
@vertex
fn vs_square(
    @builtin(vertex_index) corner: u32,
    @location(0) position: vec3<f32>,
    @location(1) color: vec4<f32>,
) -> VsOut {
    let c = view.clip_from_world * vec4<f32>(position, 1.0);
    let sign = vec2<f32>(f32(corner & 1u), f32(corner >> 1u)) * 2.0 - 1.0;
    let offset = sign * view.point_size / view.viewport * c.w;
    var out: VsOut;
    out.position = vec4<f32>(c.xy + offset, c.z, c.w);
    out.color = color;
    return out;
}

// One vertex per point (point lists, one pixel) or per line end (line lists).
@vertex
fn vs_vertex(@location(0) position: vec3<f32>, @location(1) color: vec4<f32>) -> VsOut {
    var out: VsOut;
    out.position = view.clip_from_world * vec4<f32>(position, 1.0);
    out.color = color;
    return out;
}

@fragment
fn fs_color(in: VsOut) -> @location(0) vec4<f32> {
    return in.color;
}
