// Shared by the ray tracing stages of the driver's peer (src/rtpipeline.rs): the bindings and
// the payload. strahl's own traversal never includes this file.
//
// One TLAS instance per strahl instance, in strahl's (object-BIH) order, with the instance's
// index as its custom index; one BLAS per mesh, whose primitives are the mesh's triangles in
// strahl's (face-BIH) order. So a hit's strahl triangle is
// first_triangles[gl_InstanceCustomIndexEXT] + gl_PrimitiveID (src/rtpipeline.rs checks the
// mapping against SceneData).
#ifndef STRAHL_RT_TRACE_GLSL
#define STRAHL_RT_TRACE_GLSL

// RT_BINDING_* and RT_UNKNOWN come from layout.glsl (src/layout.rs).
#include "layout.glsl"

struct RtPayload {
    float t;
    uint triangle;  // global triangle index (BIH order), LIMIT_NONE for a miss
    uint instance;  // strahl's instance index, LIMIT_NONE for a miss
};

#endif
