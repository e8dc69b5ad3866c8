// Closest-hit and any-hit queries against the two-level scene: a BIH over objects (instances)
// whose leaves hold instances, each with a BIH over its mesh's faces (the seed's two levels).
// Either level becomes a linear scan when its specialization constant is off (--accel).
#ifndef STRAHL_SCENE_TRACE_GLSL
#define STRAHL_SCENE_TRACE_GLSL

#include "common.glsl"
#include "intersect.glsl"
#include "divergence.glsl"

struct Hit {
    float t;         // closest hit so far; the ray's tmax on entry
    uint triangle;   // global triangle index, LIMIT_NONE for a miss
    uint instance;
    float u;
    float v;
    uint work;       // nodes visited + triangles tested
    bool any;        // stop at the first hit (shadow rays)
    bool done;       // set when an any-hit query found a hit
    // The nearest TRI_AMBIGUOUS candidate (a t within its f32 error bound, in its instance's
    // object space), decided in f64 once the traversal is done (`resolve_pending`). Its u, v and
    // bound are not kept: the resolve recomputes them (the same f32 test, the same values), so
    // the traversal loop carries three registers fewer.
    float pending_t;
    uint pending_triangle;
    uint pending_instance;
};

Hit hit_init(float tmax, bool any) {
    return Hit(tmax, LIMIT_NONE, LIMIT_NONE, 0.0, 0.0, 0u, any, false, INFINITY, LIMIT_NONE, LIMIT_NONE);
}

// Tests triangles [first, first + count) of the instance's mesh.
// `context` is the instance index; triangle indices in a face-BIH leaf are mesh-local.
void visit_faces(uint first, uint count, TraceRay ray, float tmin, uint instance, inout Hit hit) {
    uint base = meshes[instances[instance].mesh].first_triangle;
    for (uint i = first; i < first + count; i++) {
        Corners tri = load_corners(base + i);
        float t, u, v, bound;
        hit.work++;
        div_triangle();
        int found = intersect_triangle(ray, tmin, hit.t, tri.p0, tri.p1, tri.p2, t, u, v, bound);
        if (found == TRI_HIT) {
            hit.t = t;
            hit.u = u;
            hit.v = v;
            hit.triangle = base + i;
            hit.instance = instance;
            if (hit.any) {
                hit.done = true;
                return;
            }
        } else if (found == TRI_AMBIGUOUS && t < hit.pending_t) {
            hit.pending_t = t;
            hit.pending_triangle = base + i;
            hit.pending_instance = instance;
        }
    }
}

#define BIH_TRAVERSE traverse_faces
#define BIH_TRAVERSE_WIDE traverse_faces_wide
#define BIH_LEAF visit_faces
#include "bih_traverse.glsl"
#include "bih_traverse_wide.glsl"
#undef BIH_TRAVERSE
#undef BIH_TRAVERSE_WIDE
#undef BIH_LEAF

vec3 transform_point(vec4 r0, vec4 r1, vec4 r2, vec3 p) {
    return vec3(dot(r0.xyz, p) + r0.w, dot(r1.xyz, p) + r1.w, dot(r2.xyz, p) + r2.w);
}

vec3 transform_vector(vec4 r0, vec4 r1, vec4 r2, vec3 d) {
    return vec3(dot(r0.xyz, d), dot(r1.xyz, d), dot(r2.xyz, d));
}

// The ray in the instance's object space. It enters unnormalised, so t means the same in both
// spaces, less `dt` (below).
void object_ray(uint instance, vec3 origin, vec3 direction, out vec3 o, out vec3 d, out float dt) {
    GpuInstance inst = instances[instance];
    o = transform_point(inst.world_to_object_0, inst.world_to_object_1, inst.world_to_object_2, origin);
    d = transform_vector(inst.world_to_object_0, inst.world_to_object_1, inst.world_to_object_2, direction);
    dt = 0.0;
    if (RAY_OFFSET == RAY_OFFSET_ERROR_BOUND) {
        // pbrt-v4 Transform::ApplyInverse(Ray): the transformed origin carries the transform's
        // rounding error; move it forward along d by dt to the edge of that error box, so a ray
        // leaving a surface far from the origin can't re-hit it in object space (hard case 11).
        vec3 e = transform_error(inst.world_to_object_0, inst.world_to_object_1, inst.world_to_object_2, origin, vec3(0.0));
        float len2 = dot(d, d);
        if (len2 > 0.0) {
            dt = dot(abs(d), e) / len2;
            o += d * dt;
        }
    }
}

void trace_instance(uint instance, vec3 origin, vec3 direction, float tmin, inout Hit hit) {
    vec3 o, d;
    float dt;
    object_ray(instance, origin, direction, o, d, dt);
    // The moved ray's t is the world t less dt: its tmax (hit.t) is shortened by dt, as pbrt
    // shortens tMax, and a hit found here lengthened by dt on the way out. Without this a shadow
    // ray reached dt past its end, and far from the origin (hard case 21) light points were
    // found occluded by their own triangles. (src/reference/trace.rs does the same.)
    float world_tmax = hit.t;
    float object_tmax = world_tmax - dt;
    hit.t = object_tmax;
    GpuMesh mesh = meshes[instances[instance].mesh];
    TraceRay ray = trace_ray(o, d);
    if (FACE_BIH && WIDE_TRAVERSAL) {
        traverse_faces_wide(mesh.wide_root, mesh.bounds_min, mesh.bounds_max, ray, tmin, instance, hit);
    } else if (FACE_BIH) {
        traverse_faces(mesh.root_node, mesh.bounds_min, mesh.bounds_max, ray, tmin, instance, hit);
    } else {
        visit_faces(0u, mesh.triangle_count, ray, tmin, instance, hit);
    }
    // Hits need t < object_tmax, so an unchanged hit.t means none here: restore it exactly.
    hit.t = hit.t == object_tmax ? world_tmax : hit.t + dt;
}

// Decides the pending TRI_AMBIGUOUS candidate in f64, if it is still closer than the hit found.
void resolve_pending(float tmin, vec3 origin, vec3 direction, inout Hit hit) {
#ifndef STRAHL_NO_FLOAT64
    if (!WATERTIGHT || !WATERTIGHT_F64 || hit.pending_triangle == LIMIT_NONE || hit.done) {
        return;
    }
    // Its instance's object-space ray again (rarely needed, so not kept): t there is world t - dt.
    vec3 o, d;
    float dt;
    object_ray(hit.pending_instance, origin, direction, o, d, dt);
    if (!(hit.pending_t + dt < hit.t)) {
        return;
    }
    Corners tri = load_corners(hit.pending_triangle);
    // The f32 test again for the candidate's u, v and error bound (the values it gave in the
    // traversal: the same inputs and operations).
    float t32, u, v, bound;
    intersect_triangle(trace_ray(o, d), tmin, INFINITY, tri.p0, tri.p1, tri.p2, t32, u, v, bound);
    float t;
    if (resolve_triangle_t_f64(o, d, tmin, hit.t - dt, tri.p0, tri.p1, tri.p2, bound, t)) {
        hit.t = t + dt;
        hit.u = u;
        hit.v = v;
        hit.triangle = hit.pending_triangle;
        hit.instance = hit.pending_instance;
        hit.done = hit.any;
    }
#endif
}

void visit_objects(uint first, uint count, TraceRay ray, float tmin, uint unused, inout Hit hit) {
    for (uint i = first; i < first + count; i++) {
        // The instance's world box first (the box the object BIH is built from): it turns away
        // most of a leaf's instances before their transforms are loaded. Not with --accel
        // linear, the seed's setup (4) that has no bounding volume at all.
        if (OBJECT_BIH || FACE_BIH) {
            float t0, t1;
            if (!clip_box(instances[i].world_min, instances[i].world_max, ray.origin, ray.inv_dir, tmin, hit.t, t0, t1)) {
                continue;
            }
        }
        trace_instance(i, ray.origin, ray.direction, tmin, hit);
        if (hit.done) {
            return;
        }
    }
}

#define BIH_TRAVERSE traverse_objects
#define BIH_TRAVERSE_WIDE traverse_objects_wide
#define BIH_LEAF visit_objects
#include "bih_traverse.glsl"
#include "bih_traverse_wide.glsl"
#undef BIH_TRAVERSE
#undef BIH_TRAVERSE_WIDE
#undef BIH_LEAF

// The closest (or, with hit.any, the first found) hit along origin + t * direction, t in (tmin, hit.t).
void trace_scene(vec3 origin, vec3 direction, float tmin, inout Hit hit) {
    div_begin_query(hit.any);
    // Non-finite rays report a miss without traversal (Embree's NaN/Inf tests; src/robust).
    bool rejected = REJECT_NON_FINITE && !(finite3(origin) && finite3(direction));
    if (params.instance_count != 0u && !rejected) {
        TraceRay ray = world_ray(origin, direction);
        if (OBJECT_BIH && WIDE_TRAVERSAL) {
            traverse_objects_wide(params.object_wide_root, params.scene_min, params.scene_max, ray, tmin, 0u, hit);
        } else if (OBJECT_BIH) {
            traverse_objects(params.object_root, params.scene_min, params.scene_max, ray, tmin, 0u, hit);
        } else {
            visit_objects(0u, params.instance_count, ray, tmin, 0u, hit);
        }
        resolve_pending(tmin, origin, direction, hit);
    }
    div_end_query();
}

#endif
