#version 460
// Batch ray casting with persistent lanes that refill from a ray queue (Aila & Laine 2009,
// section 4, "replacing terminated rays"): the same closest (or any) hit of every ray as
// trace.comp, each ray traversing the same nodes and testing the same triangles in the same
// order (src/bih/traverse.rs), scheduled differently.
//
// Why: with one ray per invocation a subgroup runs as long as its longest ray, and the rays of
// one subgroup differ widely in work. In the 1M-triangle room, the exact work per ray of 8
// consecutive rays (lavapipe's subgroup) averages 0.60 of the longest's (camera), 0.37 (diffuse)
// and 0.43 (AO) (`lane balance` in docs/results/persistent-lavapipe): the rest of the lanes idle. Here a lane whose ray is done
// takes the next ray from a queue shared by the whole dispatch, so the subgroup keeps its lanes
// busy until the queue runs dry.
//
// That needs one loop whose iterations a lane can leave and re-enter with any ray in any state,
// so the two hierarchy levels of scene_trace.glsl (the object BIH, whose leaves call each
// instance's face BIH) become one state machine over one stack: the face level's entries sit
// above the object level's, from `face_base` up. Each loop iteration is Aila & Laine's
// while-while step: inner nodes until the lane holds a leaf, then that leaf.
//
// Only the full BIH over storage-buffer binary nodes (packed or padded) runs here; the renderer
// traces everything else (other --accel, wide records, divergence counters) with trace.comp.
#extension GL_GOOGLE_include_directive : require
#extension GL_KHR_shader_subgroup_ballot : require
#include "scene_trace.glsl"

layout(local_size_x = LIMIT_GROUP_1D) in;

layout(set = 0, binding = BINDING_RAYS, scalar) readonly buffer Rays { GpuRay rays[]; };
layout(set = 0, binding = BINDING_HITS, scalar) writeonly buffer Hits { GpuHit hits[]; };

// refill: a subgroup takes rays from the queue once at least this many of its lanes are idle (or
// all of them are); rays_per_lane: the most rays one invocation takes (0: no limit), so that a
// driver with a loop limiter (lavapipe: glsl/common.glsl) can bound each invocation's loops. The
// dispatch has at least ray_count / rays_per_lane invocations (Renderer::trace_kernel), so
// every ray has a taker.
layout(push_constant) uniform Push { uint ray_count; uint any_hit; uint refill; uint rays_per_lane; } push;

// Where a lane's ray is.
const uint PHASE_NODE = 0u;       // at node_index over [tnear, tfar] (pop first if pop_next)
const uint PHASE_LEAF = 1u;       // `node` is a leaf of the current level
const uint PHASE_INSTANCES = 2u;  // walking an object leaf's instances, from cursor to cursor_end
const uint PHASE_EXIT = 3u;       // an instance's face BIH is done: back to world space
const uint PHASE_DONE = 4u;       // the hit is final: write it
const uint PHASE_IDLE = 5u;       // no ray

void main() {
    // The ray in flight: its world-space definition and the current level's TraceRay (world
    // space at the object level, the instance's object space at the face level).
    uint ray_index = 0u;
    vec3 world_origin = vec3(0.0);
    vec3 world_direction = vec3(0.0);
    float tmin = 0.0;
    TraceRay ray;
    Hit hit = hit_init(0.0, false);
    // Both levels' pending subtrees on one stack (MAX_DEPTH entries per level). An entry is one
    // vector (node, near t's bits, far t's bits), written and read whole: on the NVIDIA H100
    // this kernel traced the 1M room 2.5-3.4% faster than with three arrays (bih_traverse.glsl's
    // form, where the same change cost the grid kernel up to 2.6%; docs/results/h100-stack-entries).
    uvec3 stack[2 * MAX_DEPTH];
    uint sp = 0u;
    uint face_base = 0u;
    bool in_face = false;
    uint node_index = 0u;
    float tnear = 0.0, tfar = 0.0;
    bool pop_next = false;
    BihNode node;
    // The object leaf being walked, and the instance being traversed (trace_instance's state).
    uint cursor = 0u, cursor_end = 0u;
    uint instance = 0u;
    float dt = 0.0, world_tmax = 0.0;  // the object space's tmax is world_tmax - dt

    uint phase = PHASE_IDLE;
    uint taken = 0u;
    for (;;) {
        if (phase == PHASE_IDLE && push.rays_per_lane != 0u && taken == push.rays_per_lane) {
            break;
        }
        // Refill the idle lanes: one atomic per subgroup, each idle lane the next index in turn.
        bool idle = phase == PHASE_IDLE;
        uvec4 idle_lanes = subgroupBallot(idle);
        uint idle_count = subgroupBallotBitCount(idle_lanes);
        uint active_count = subgroupBallotBitCount(subgroupBallot(true));
        if (idle_count != 0u && (idle_count >= push.refill || idle_count == active_count)) {
            uint first = 0u;
            if (subgroupElect()) {
                first = atomicAdd(counters.trace_queue, idle_count);
            }
            first = subgroupBroadcastFirst(first);
            if (idle) {
                ray_index = first + subgroupBallotExclusiveBitCount(idle_lanes);
                if (ray_index >= push.ray_count) {
                    break;  // the queue is empty for good
                }
                taken++;
                GpuRay r = rays[ray_index];
                world_origin = r.origin;
                world_direction = r.direction;
                tmin = r.tmin;
                hit = hit_init(r.tmax, push.any_hit != 0u);
                phase = PHASE_DONE;
                // trace_scene's preamble: non-finite rays and empty scenes miss.
                bool rejected = REJECT_NON_FINITE && !(finite3(world_origin) && finite3(world_direction));
                if (params.instance_count != 0u && !rejected) {
                    ray = world_ray(world_origin, world_direction);
                    if (clip_box(params.scene_min, params.scene_max, ray.origin, ray.inv_dir, tmin, hit.t, tnear, tfar)) {
                        node_index = params.object_root;
                        sp = 0u;
                        in_face = false;
                        pop_next = false;
                        phase = PHASE_NODE;
                    }
                }
            }
        }

        // Inner nodes until this lane holds a leaf (bih_traverse.glsl's inner loop, either level).
        while (phase == PHASE_NODE) {
            if (pop_next) {
                pop_next = false;
                uint bottom = in_face ? face_base : 0u;
                bool found = false;
                while (sp > bottom) {
                    sp--;
                    uvec3 entry = stack[sp];
                    if (uintBitsToFloat(entry.y) <= hit.t) {
                        node_index = entry.x;
                        tnear = uintBitsToFloat(entry.y);
                        tfar = min(uintBitsToFloat(entry.z), hit.t);
                        found = true;
                        break;
                    }
                }
                if (!found) {
                    phase = in_face ? PHASE_EXIT : PHASE_DONE;
                    break;
                }
            }
            node = load_node(node_index);
            hit.work++;
            uint axis = node.header & 3u;
            if (axis == 3u) {
                phase = PHASE_LEAF;
                break;
            }
            uint left = node.header >> 2;
            bool right_near;
            float near_hi, far_lo;
            bih_split(node.left_max, node.right_min, ray.origin[axis], ray.inv_dir[axis], tnear, tfar, right_near, near_hi, far_lo);
            uint near_child = right_near ? left + 1u : left;
            uint far_child = right_near ? left : left + 1u;
            bool near_ok = tnear <= near_hi;
            bool far_ok = far_lo <= tfar;
            // No clamp to hit.t on the way down: tfar <= hit.t (bih_traverse.glsl says why).
            if (near_ok && far_ok) {
                stack[sp] = uvec3(far_child, floatBitsToUint(far_lo), floatBitsToUint(tfar));
                sp++;
                node_index = near_child;
                tfar = near_hi;
            } else if (near_ok) {
                node_index = near_child;
                tfar = near_hi;
            } else if (far_ok) {
                node_index = far_child;
                tnear = far_lo;
            } else {
                pop_next = true;
            }
        }

        if (phase == PHASE_LEAF) {
            uint first = floatBitsToUint(node.left_max);
            uint count = node.header >> 2;
            if (in_face) {
                visit_faces(first, count, ray, tmin, instance, hit);
                phase = hit.done ? PHASE_EXIT : PHASE_NODE;
                pop_next = true;
            } else {
                cursor = first;
                cursor_end = first + count;
                phase = PHASE_INSTANCES;
            }
        }
        if (phase == PHASE_EXIT) {
            // trace_instance's epilogue: an unchanged hit.t means no hit in this instance.
            hit.t = hit.t == world_tmax - dt ? world_tmax : hit.t + dt;
            in_face = false;
            sp = face_base;
            ray = world_ray(world_origin, world_direction);
            phase = hit.done ? PHASE_DONE : PHASE_INSTANCES;
        }
        if (phase == PHASE_INSTANCES) {
            // visit_objects, resumable: enter the next instance whose world box the ray crosses.
            while (cursor < cursor_end) {
                uint i = cursor++;
                float t0, t1;
                if (!clip_box(instances[i].world_min, instances[i].world_max, ray.origin, ray.inv_dir, tmin, hit.t, t0, t1)) {
                    continue;
                }
                // trace_instance's prologue, then traverse_faces' root clip.
                vec3 o, d;
                object_ray(i, world_origin, world_direction, o, d, dt);
                world_tmax = hit.t;
                float object_tmax = world_tmax - dt;
                GpuMesh mesh = meshes[instances[i].mesh];
                TraceRay object_space = trace_ray(o, d);
                if (clip_box(mesh.bounds_min, mesh.bounds_max, object_space.origin, object_space.inv_dir, tmin, object_tmax, tnear, tfar)) {
                    hit.t = object_tmax;
                    ray = object_space;
                    instance = i;
                    in_face = true;
                    face_base = sp;
                    node_index = mesh.root_node;
                    pop_next = false;
                    phase = PHASE_NODE;
                    break;
                }
                // Missed the mesh's box: trace_instance leaves hit.t as it was.
            }
            if (phase == PHASE_INSTANCES) {
                // The leaf is done: pop at the object level.
                phase = PHASE_NODE;
                pop_next = true;
            }
        }
        if (phase == PHASE_DONE) {
            resolve_pending(tmin, world_origin, world_direction, hit);
            hits[ray_index] = GpuHit(hit.t, hit.triangle, hit.instance, hit.work);
            phase = PHASE_IDLE;
            // The traversal state is dead from here until the next ray sets it. Saying so (each
            // variable given a constant after the resolve, not before) lets the compiler reuse
            // the registers it holds for the resolve's f64 code, which otherwise sits on top of
            // every register the loop carries.
            sp = 0u; face_base = 0u; in_face = false; node_index = 0u; tnear = 0.0; tfar = 0.0;
            pop_next = false; node = BihNode(0u, 0.0, 0.0, 0u); cursor = 0u; cursor_end = 0u;
            instance = 0u; dt = 0.0; world_tmax = 0.0; ray = world_ray(vec3(0.0), vec3(1.0));
            world_origin = vec3(0.0); world_direction = vec3(0.0); tmin = 0.0; ray_index = 0u;
        }
    }
    count_loops_cut();
}
