// Shared by the ray tracing stages of the driver's peer (src/rtpipeline.rs): the bindings and
// the payload. strahl's own traversal never includes this file.
//
// One TLAS instance per strahl instance, in strahl's (object-BIH) order, with the instance's
// index as its custom index; one BLAS per mesh, whose primitives are the mesh's triangles in
// strahl's (face-BIH) order. So a hit's strahl triangle is
// first_triangles[gl_InstanceCustomIndexEXT] + gl_PrimitiveID (src/rtpipeline.rs checks the
// mapping against SceneData; tests/rtpipeline.rs checks these constants against Rust's).
#ifndef STRAHL_RT_TRACE_GLSL
#define STRAHL_RT_TRACE_GLSL

#define RT_BINDING_TLAS 0
#define RT_BINDING_RAYS 1
#define RT_BINDING_HITS 2
#define RT_BINDING_FIRST_TRIANGLES 3

// The triangle and instance of an any-hit query's hit: the closest-hit shader is skipped (as
// for shadow rays), so which triangle was found is not known (rtpipeline::UNKNOWN).
#define RT_UNKNOWN 0xfffffffeu

struct RtPayload {
    float t;
    uint triangle;  // global triangle index (BIH order), LIMIT_NONE for a miss
    uint instance;  // strahl's instance index, LIMIT_NONE for a miss
};

#endif
