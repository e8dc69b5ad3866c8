#version 460
// Resolve: writes the running average of the accumulation buffer into a storage image, for the
// embedding API (`Renderer::record`) and the viewer. The target is declared without a format
// (shaderStorageImageWriteWithoutFormat), so one kernel serves float and 8-bit UNORM images.
#extension GL_GOOGLE_include_directive : require
#extension GL_EXT_scalar_block_layout : require
#include "layout.glsl"

layout(local_size_x = 8, local_size_y = 8) in;

layout(set = 0, binding = BINDING_PARAMS, scalar) uniform ParamsBlock { FrameParams params; };
layout(set = 0, binding = BINDING_ACCUMULATION, scalar) readonly buffer Accumulation { vec4 accumulation[]; };
layout(set = 1, binding = BINDING_TARGET) uniform writeonly image2D target;

// frames: samples in the accumulation; scale: 2^exposure; encode: 1 applies the PNG tone map
// (clamp to [0, 1], sRGB transfer function), 0 writes linear radiance (times scale).
layout(push_constant) uniform Push { uint frames; float scale; uint encode; } push;

float srgb(float x) {
    return x <= 0.0031308 ? 12.92 * x : 1.055 * pow(x, 1.0 / 2.4) - 0.055;
}

void main() {
    uvec2 pixel = gl_GlobalInvocationID.xy;
    if (pixel.x >= params.width || pixel.y >= params.height) {
        return;
    }
    vec3 c = accumulation[pixel.y * params.width + pixel.x].rgb * (1.0 / float(max(push.frames, 1u)));
    c *= push.scale;
    if (push.encode != 0u) {
        c = clamp(c, 0.0, 1.0);
        c = vec3(srgb(c.r), srgb(c.g), srgb(c.b));
    }
    imageStore(target, ivec2(pixel), vec4(c, 1.0));
}
