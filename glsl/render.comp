#version 460
// Megakernel: one invocation follows one path through all bounces; workgroups take 2D pixel tiles.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#extension GL_KHR_shader_subgroup_basic : require
#include "path.glsl"

layout(local_size_x_id = SPEC_TILE_X, local_size_y_id = SPEC_TILE_Y) in;

layout(set = 0, binding = BINDING_ACCUMULATION, scalar) buffer Accumulation { vec4 accumulation[]; };

layout(set = 0, binding = BINDING_ASSIGN_KEYS, scalar) writeonly buffer AssignKeys { uint assign_keys[]; };
layout(set = 0, binding = BINDING_ASSIGN_PERMUTATION, scalar) buffer AssignPermutation { uint assign_permutation[]; };

layout(push_constant) uniform Push { uint frame; } push;

void main() {
    // Tiles: workgroups take 2D pixel tiles. Any other assignment: invocation `slot` (workgroups
    // in a row, one tile's worth each) traces the pixel the previous frame's sort put there.
    uvec2 pixel;
    uint slot = gl_WorkGroupID.x * (gl_WorkGroupSize.x * gl_WorkGroupSize.y) + gl_LocalInvocationIndex;
    uint pixel_count = params.width * params.height;
    if (ASSIGN == ASSIGN_TILES) {
        pixel = gl_GlobalInvocationID.xy;
    } else {
        uint p = slot < pixel_count ? assign_permutation[slot] : 0u;
        pixel = slot < pixel_count ? uvec2(p % params.width, p / params.width) : uvec2(params.width, 0u);
    }
    if (pixel.x >= params.width || pixel.y >= params.height) {
        count_rays();  // every invocation takes part in the subgroup sum (with zeros here)
        return;
    }
    uint index = pixel.y * params.width + pixel.x;
    uint rng = rng_init(params.seed, push.frame, index);
    // Pixel jitter: a uniform position inside the pixel, y down the image.
    vec3 direction = camera_direction(pixel, rng);
    vec3 radiance = trace_path(params.camera_origin, direction, rng);
    // Non-finite samples would poison the accumulation forever; they are counted in .w instead.
    bool finite = !any(isnan(radiance)) && !any(isinf(radiance));
    vec4 sample_value = finite ? vec4(radiance, 0.0) : vec4(0.0, 0.0, 0.0, 1.0);
    accumulation[index] = push.frame == 0u ? sample_value : accumulation[index] + sample_value;
    if (ASSIGN != ASSIGN_TILES) {
        // (key, pixel) pairs: sorted by key they become the next frame's permutation.
        assign_keys[slot] = assign_key();
        assign_permutation[slot] = index;
    }
    count_rays();
}
