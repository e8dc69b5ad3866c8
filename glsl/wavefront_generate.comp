#version 460
// Wavefront pass 1, once per frame: every pixel's camera ray starts a path (glsl/wavefront.glsl).
#extension GL_GOOGLE_include_directive : require
#include "wavefront.glsl"

layout(local_size_x_id = SPEC_TILE_X, local_size_y_id = SPEC_TILE_Y) in;

// The pixel's position in 2D-tile order (src/render/assign.rs tile_order): tile rows top to
// bottom, tiles left to right, pixels row by row inside a tile, edge tiles cut to the image. The
// first extend pass's workgroups then trace whole tiles, as the megakernel's do.
uint tile_slot(uvec2 pixel) {
    uvec2 tile = gl_WorkGroupSize.xy;
    uvec2 t = pixel / tile;
    uint rows = min(tile.y, params.height - t.y * tile.y);
    uint cols = min(tile.x, params.width - t.x * tile.x);
    uvec2 in_tile = pixel - t * tile;
    return t.y * tile.y * params.width + t.x * tile.x * rows + in_tile.y * cols + in_tile.x;
}

void main() {
    uvec2 pixel = gl_GlobalInvocationID.xy;
    if (pixel.x >= params.width || pixel.y >= params.height) {
        return;
    }
    uint p = pixel.y * params.width + pixel.x;
    uint rng = rng_init(params.seed, push.frame, p);
    vec3 direction = camera_direction(pixel, rng);
    wf_store(p, path_start(params.camera_origin, direction), 0u);
    wf_radiance[p] = vec3(0.0);
    wf_rng[p] = rng;
    wf_queues[tile_slot(pixel)] = p;
    if (p == 0u) {
        // Rule 1 of docs/effects.md (as trace_path): nothing can carry radiance, so no path is
        // queued and no ray is cast. The dispatch pass moves NEXT into QUEUE.
        wf_counts[WF_NEXT] = NO_RADIANCE ? 0u : wf_paths();
        wf_counts[WF_SHADOW] = 0u;
    }
}
