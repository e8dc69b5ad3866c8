// Resources and specialization constants shared by every kernel.
// Buffer element types come from layout.glsl, generated from src/layout.rs.
#ifndef STRAHL_COMMON_GLSL
#define STRAHL_COMMON_GLSL

#extension GL_EXT_scalar_block_layout : require
#extension GL_GOOGLE_include_directive : require
#include "layout.glsl"

// The counterpart of the seed's C++ template parameter: the stack holds MAX_DEPTH entries,
// enough because the builder never emits a node deeper than the max depth.
layout(constant_id = SPEC_MAX_DEPTH) const uint MAX_DEPTH = 32;
layout(constant_id = SPEC_OBJECT_BIH) const bool OBJECT_BIH = true;
layout(constant_id = SPEC_FACE_BIH) const bool FACE_BIH = true;
layout(constant_id = SPEC_NODES_IN_UNIFORM) const bool NODES_IN_UNIFORM = false;
// Which record the corner buffer holds (`TriangleLayout` in src/bih/mod.rs).
layout(constant_id = SPEC_PACKED_CORNERS) const bool PACKED_CORNERS = false;
layout(constant_id = SPEC_PACKED_NODES) const bool PACKED_NODES = false;
layout(constant_id = SPEC_WIDE_NODES) const bool WIDE_NODES = false;
// The wide records are read from the storage buffer only; the uniform buffer's nodes are binary.
#define WIDE_TRAVERSAL (WIDE_NODES && !NODES_IN_UNIFORM)

// Scene effects (src/scene/effects.rs). The defaults are the über-kernel: every effect compiled
// in. The renderer turns off what the scene lacks; being constants at pipeline creation, the
// driver folds the `if`s and drops the dead code, so a glass-free scene never pays for glass.
layout(constant_id = SPEC_HAS_DIFFUSE) const bool HAS_DIFFUSE = true;
layout(constant_id = SPEC_HAS_MIRROR) const bool HAS_MIRROR = true;
layout(constant_id = SPEC_HAS_DIELECTRIC) const bool HAS_DIELECTRIC = true;
layout(constant_id = SPEC_HAS_TEXTURES) const bool HAS_TEXTURES = true;
layout(constant_id = SPEC_HAS_SMOOTH_NORMALS) const bool HAS_SMOOTH_NORMALS = true;
layout(constant_id = SPEC_HAS_AREA_LIGHTS) const bool HAS_AREA_LIGHTS = true;
layout(constant_id = SPEC_HAS_POINT_LIGHTS) const bool HAS_POINT_LIGHTS = true;
layout(constant_id = SPEC_HAS_DIRECTIONAL_LIGHTS) const bool HAS_DIRECTIONAL_LIGHTS = true;
layout(constant_id = SPEC_HAS_ENVIRONMENT) const bool HAS_ENVIRONMENT = true;
layout(constant_id = SPEC_SINGLE_LIGHT) const bool SINGLE_LIGHT = false;
layout(constant_id = SPEC_PROBE_DIELECTRIC) const bool PROBE_DIELECTRIC = false;
// Derived, so they can never disagree with the flags above. Light is only gathered by hitting an
// emitter (surface or environment) or by next-event estimation, which runs at diffuse vertices.
// Macros, not `const bool`s, and negations spelt out by De Morgan down to the plain constants:
// shaderc's optimiser loses the operand of a LogicalNot applied to a compound OpSpecConstantOp.
#define NO_PUNCTUAL_LIGHTS (!HAS_POINT_LIGHTS && !HAS_DIRECTIONAL_LIGHTS)
#define NO_HIT_EMITTER (!HAS_AREA_LIGHTS && !HAS_ENVIRONMENT)
#define NO_NEE (!HAS_DIFFUSE || (!HAS_AREA_LIGHTS && NO_PUNCTUAL_LIGHTS))
#define NO_RADIANCE (NO_HIT_EMITTER && NO_NEE)

layout(set = 0, binding = BINDING_PARAMS, scalar) uniform ParamsBlock { FrameParams params; };
layout(set = 0, binding = BINDING_NODES, scalar) readonly buffer NodeBuffer { BihNode nodes[]; };
// The same binding read as packed 12-byte nodes.
layout(set = 0, binding = BINDING_NODES, scalar) readonly buffer PackedNodeBuffer { PackedBihNode packed_nodes[]; };
// The same binding read as wide records (`NodeLayout::Wide`).
layout(set = 0, binding = BINDING_NODES, scalar) readonly buffer WideNodeBuffer { WideBihNode wide_nodes[]; };
// 65532 bytes: fits the 64 KiB uniform range of every device (the seed kept its tree in constant memory).
layout(set = 0, binding = BINDING_NODES_UNIFORM, scalar) uniform NodeUniform { BihNode nodes_uniform[LIMIT_UNIFORM_NODES]; };
layout(set = 0, binding = BINDING_TRIANGLE_POSITIONS, scalar) readonly buffer TrianglePositionBuffer { TrianglePositions triangle_positions[]; };
// The same binding read as packed 36-byte records (Vulkan lets two variables share a binding).
layout(set = 0, binding = BINDING_TRIANGLE_POSITIONS, scalar) readonly buffer PackedCornerBuffer { PackedCorners packed_corners[]; };
layout(set = 0, binding = BINDING_TRIANGLES, scalar) readonly buffer TriangleBuffer { GpuTriangle triangles[]; };
layout(set = 0, binding = BINDING_VERTICES, scalar) readonly buffer VertexBuffer { GpuVertex vertices[]; };
layout(set = 0, binding = BINDING_MESHES, scalar) readonly buffer MeshBuffer { GpuMesh meshes[]; };
layout(set = 0, binding = BINDING_INSTANCES, scalar) readonly buffer InstanceBuffer { GpuInstance instances[]; };
layout(set = 0, binding = BINDING_MATERIALS, scalar) readonly buffer MaterialBuffer { GpuMaterial materials[]; };
layout(set = 0, binding = BINDING_TEXTURES, scalar) readonly buffer TextureBuffer { GpuTexture textures[]; };
layout(set = 0, binding = BINDING_TEXELS, scalar) readonly buffer TexelBuffer { uint texels[]; };
layout(set = 0, binding = BINDING_LIGHTS, scalar) readonly buffer LightBuffer { GpuLight lights[]; };

// A triangle's corners (the padded buffer pads each to a vec4, so a test loads three aligned
// words; the packed one holds nine floats per triangle).
struct Corners {
    vec3 p0;
    vec3 p1;
    vec3 p2;
};

Corners load_corners(uint index) {
    if (PACKED_CORNERS) {
        PackedCorners c = packed_corners[index];
        return Corners(c.p0, c.p1, c.p2);
    }
    TrianglePositions t = triangle_positions[index];
    return Corners(t.p0.xyz, t.p1.xyz, t.p2.xyz);
}

BihNode load_node(uint index) {
    if (NODES_IN_UNIFORM) {
        return nodes_uniform[index];
    }
    if (PACKED_NODES) {
        PackedBihNode n = packed_nodes[index];
        return BihNode(n.header, n.left_max, n.right_min, 0u);
    }
    return nodes[index];
}

layout(set = 0, binding = BINDING_COUNTERS, scalar) buffer Counters { RayCounters counters; };

// Mesa's llvmpipe (lavapipe) ends the loops of a shader invocation by force once they have run
// 65535 iterations together (gallivm's loop limiter, LP_MAX_TGSI_LOOP_ITERATIONS, one count per
// SIMD vector of lanes); after that each loop runs at most once, so traversal stops early and
// the image is silently wrong. A host-side estimate cannot bound this well: diverging lanes make
// the vector iterate for all of them. So, where the renderer compiles the probe in (LOOP_PROBE,
// devices with `DeviceInfo::loop_iteration_limit`), each kernel ends with a loop that must run
// twice (its bound comes from a buffer, so the compiler cannot unroll it): running once means
// the limiter was spent, and the host turns a non-zero count into an error.
layout(constant_id = SPEC_LOOP_PROBE) const bool LOOP_PROBE = false;

void count_loops_cut() {
    if (!LOOP_PROBE) {
        return;
    }
    uint bound = min(params.width + 1u, 2u);  // 2 for any image, but not a constant
    uint runs = 0u;
    for (uint i = 0u; i < bound; ++i) {
        runs++;
    }
    if (runs != bound) {
        atomicAdd(counters.loops_cut, 1u);
    }
}

#define INFINITY uintBitsToFloat(0x7f800000u)
const float PI = 3.14159265358979323846;

#endif
