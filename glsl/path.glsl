// The path tracer: next-event estimation with multiple importance sampling at diffuse vertices.
// Mirrored by src/reference/path.rs (the CPU oracle).
//
// Bounces count reflections as Mitsuba does (max_depth = bounces + 1): bounces = 0 shows emitters
// seen directly, 1 adds direct lighting, each further bounce one indirect reflection.
#ifndef STRAHL_PATH_GLSL
#define STRAHL_PATH_GLSL

#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#include "scene_trace.glsl"
#include "sampling.glsl"
#include "assign.glsl"

// Russian roulette (J. Arvo, D. Kirk, "Particle Transport and Image Synthesis", SIGGRAPH 1990;
// E. Veach's thesis, 1997, section 10.4.1): after RR_START bounce rays, each further bounce ray
// is cast only with probability q, and a surviving path's throughput is divided by q. The expected
// value of every later contribution is then q * (x / q) + (1 - q) * 0 = x: unbiased, for any q in
// (0, 1]. q follows the throughput as pbrt-v4's PathIntegrator and Mitsuba 3's path integrator
// do (max component; a path that can still carry much light is rarely cut), clamped as Mitsuba
// clamps it above (0.95) and, here, below (0.05), so that one survival multiplies a path's weight
// by at most 20 (a variance bound). LIMIT_NONE (the default): no roulette, every path casts all
// its bounces. Mirrored by src/reference/path.rs (RR_Q_MIN, RR_Q_MAX).
layout(constant_id = SPEC_RR_START) const uint RR_START = LIMIT_NONE;
const float RR_Q_MIN = 0.05;
const float RR_Q_MAX = 0.95;

struct Surface {
    vec3 position;
    vec3 position_error;    // absolute error bound of position per axis (RAY_OFFSET_ERROR_BOUND)
    vec3 geometric_normal;  // unit, world space, facing the incoming ray
    vec3 shading_normal;    // unit, world space, on the geometric normal's side
    bool front_face;        // the ray arrived on the side the winding calls front
    vec3 base_color;
    vec3 emission;
    uint kind;
    float ior;
};

vec4 fetch_texel(GpuTexture tex, int x, int y) {
    x = int(uint(x % int(tex.width) + int(tex.width)) % tex.width);
    y = int(uint(y % int(tex.height) + int(tex.height)) % tex.height);
    return unpackUnorm4x8(texels[tex.offset + uint(y) * tex.width + uint(x)]);
}

vec3 srgb_to_linear(vec3 c) {
    return mix(c / 12.92, pow((c + 0.055) / 1.055, vec3(2.4)), greaterThan(c, vec3(0.04045)));
}

// Bilinear, repeat-wrapped lookup; texels are sRGB-encoded and decoded before filtering.
vec3 sample_texture(uint index, vec2 uv) {
    GpuTexture tex = textures[index];
    vec2 p = uv * vec2(tex.width, tex.height) - 0.5;
    vec2 f = fract(p);
    ivec2 i = ivec2(floor(p));
    vec3 c00 = srgb_to_linear(fetch_texel(tex, i.x, i.y).rgb);
    vec3 c10 = srgb_to_linear(fetch_texel(tex, i.x + 1, i.y).rgb);
    vec3 c01 = srgb_to_linear(fetch_texel(tex, i.x, i.y + 1).rgb);
    vec3 c11 = srgb_to_linear(fetch_texel(tex, i.x + 1, i.y + 1).rgb);
    return mix(mix(c00, c10, f.x), mix(c01, c11, f.x), f.y);
}

Surface surface_at(Hit hit, vec3 origin, vec3 direction) {
    GpuInstance inst = instances[hit.instance];
    Corners tp = load_corners(hit.triangle);
    GpuTriangle tri = triangles[hit.triangle];
    GpuMaterial mat = materials[tri.material];
    Surface s;
    s.position = origin + hit.t * direction;
    s.position_error = vec3(0.0);
    if (RAY_OFFSET == RAY_OFFSET_ERROR_BOUND) {
        // pbrt-v4: the point from barycentrics with its bound gamma(7) sum |b_i p_i|, then through
        // the instance transform (bound gamma(3) per row, plus the input's grown by 1 + gamma(3)).
        float bw = 1.0 - hit.u - hit.v;
        precise vec3 po = bw * tp.p0 + hit.u * tp.p1 + hit.v * tp.p2;
        vec3 eo = gamma_n(7.0) * (abs(bw * tp.p0) + abs(hit.u * tp.p1) + abs(hit.v * tp.p2));
        s.position = transform_point(inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2, po);
        s.position_error = transform_error(inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2, po, eo);
    }
    // Normals transform by the inverse transpose: n_world = transpose(W2O) n = sum_i n_i W2O_row_i.
    // That keeps the front side under a mirroring transform as glTF wants it (a negative
    // determinant makes clockwise faces front faces): M^-T (u x v) = (Mu x Mv) / det M, so the
    // object-space normal's image already points away from the world-space winding's.
    vec3 ng = cross(tp.p1 - tp.p0, tp.p2 - tp.p0);
    ng = ng.x * inst.world_to_object_0.xyz + ng.y * inst.world_to_object_1.xyz + ng.z * inst.world_to_object_2.xyz;
    ng = normalize(ng);
    float w = 1.0 - hit.u - hit.v;
    GpuVertex a = vertices[tri.v0];
    GpuVertex b = vertices[tri.v1];
    GpuVertex c = vertices[tri.v2];
    // Without smooth normals every mesh is flat: a zero normal falls through to ng below.
    vec3 ns = vec3(0.0);
    if (HAS_SMOOTH_NORMALS) {
        ns = w * a.normal + hit.u * b.normal + hit.v * c.normal;
        ns = ns.x * inst.world_to_object_0.xyz + ns.y * inst.world_to_object_1.xyz + ns.z * inst.world_to_object_2.xyz;
    }
    s.front_face = dot(ng, direction) < 0.0;
    if (!s.front_face) {
        ng = -ng;
    }
    // Flat meshes store zero normals; a shading normal must lie on the geometric side.
    float len = length(ns);
    ns = len > 0.0 ? ns / len : ng;
    if (dot(ns, ng) < 0.0) {
        ns = -ns;
    }
    s.geometric_normal = ng;
    s.shading_normal = ns;
    s.base_color = mat.base_color;
    if (HAS_TEXTURES && mat.base_color_texture != LIMIT_NONE) {
        vec2 uv = w * a.uv + hit.u * b.uv + hit.v * c.uv;
        s.base_color *= sample_texture(mat.base_color_texture, uv);
    }
    // No emissive triangle in the scene: every material's emission is zero anyway.
    s.emission = HAS_AREA_LIGHTS ? mat.emission : vec3(0.0);
    s.kind = mat.kind;
    s.ior = mat.ior;
    return s;
}

// A point offset off the surface along the geometric normal, to the side `side` (+1 or -1).
vec3 offset_origin(Surface s, float side) {
    if (RAY_OFFSET == RAY_OFFSET_NONE) {
        return s.position;
    }
    if (RAY_OFFSET == RAY_OFFSET_ERROR_BOUND) {
        return offset_ray_origin(s.position, s.position_error, s.geometric_normal, side);
    }
    return s.position + side * params.ray_epsilon * s.geometric_normal;
}

// Rays this invocation cast, by kind; count_rays adds them to the RayCounters buffer.
uint rays_camera = 0u;
uint rays_bounce = 0u;
uint rays_shadow = 0u;

// The rays this invocation cast, one atomic per subgroup and kind (counting every ray costs next
// to nothing), then the loop-limiter probe: the last thing a render or wavefront trace kernel
// does. Every invocation of the dispatch must call it (subgroup sums, with zeros where idle).
void count_rays() {
    uint camera = subgroupAdd(rays_camera);
    uint bounce = subgroupAdd(rays_bounce);
    uint shadow = subgroupAdd(rays_shadow);
    if (subgroupElect()) {
        atomicAdd(counters.camera, camera);
        atomicAdd(counters.bounce, bounce);
        atomicAdd(counters.shadow, shadow);
    }
    count_loops_cut();
}

bool occluded(vec3 origin, vec3 direction, float tmax) {
    rays_shadow++;
    Hit h = hit_init(tmax, true);
    trace_scene(origin, direction, 0.0, h);
    return h.triangle != LIMIT_NONE;
}

uint choose_light(float u) {
    // Binary search for the first light whose inclusive CDF exceeds u.
    uint lo = 0u;
    uint hi = params.light_count - 1u;
    while (lo < hi) {
        uint mid = (lo + hi) / 2u;
        if (lights[mid].cdf > u) {
            hi = mid;
        } else {
            lo = mid + 1u;
        }
    }
    return lo;
}

// Solid-angle pdf with which next-event estimation picks a point of emission `emission` seen at
// distance `dist` under cosine `cos_light`: light selection is proportional to power
// (pi * area * luminance), so the area pdf pi * luminance / total needs no per-triangle lookup.
float light_pdf(vec3 emission, float dist, float cos_light) {
    float area_pdf = PI * luminance(emission) / params.light_weight_total;
    return area_pdf * dist * dist / max(cos_light, 1e-12);
}

// Next-event estimation, light-sampling half: one light sample at a diffuse surface, MIS-weighted
// against BSDF sampling, returned as the shadow ray that must be unoccluded for it to count and
// the contribution it then adds (before the path's throughput). Both execution models call it:
// the megakernel tests the ray at once (direct_light), the wavefront appends it to its shadow
// queue and tests it in a later pass (glsl/wavefront_connect.comp; Laine, Karras & Aila 2013).
// False: no shadow ray is cast (no light to sample, or the sample faces away).
struct ShadowRay {
    vec3 origin;
    vec3 direction;   // not normalised where tmax is 1 (the error-bound target, pbrt-v4 SpawnRayTo)
    float tmax;
    vec3 contribution;
};

bool sample_light(Surface s, inout uint rng, out ShadowRay ray) {
    ray = ShadowRay(vec3(0.0), vec3(0.0), 0.0, vec3(0.0));
    if (NO_NEE || params.light_count == 0u) {
        return false;
    }
    // Drawn even for a single light, so the random stream stays the über-kernel's.
    float u_light = rng_next(rng);
    uint li = SINGLE_LIGHT ? 0u : choose_light(u_light);
    GpuLight light = lights[li];
    float u1 = rng_next(rng);
    float u2 = rng_next(rng);
    vec3 origin = offset_origin(s, 1.0);
    vec3 f = s.base_color / PI;
    // A kind the scene lacks is compiled out; with only one kind left its test folds to true.
    if (HAS_AREA_LIGHTS && (NO_PUNCTUAL_LIGHTS || light.kind == LIGHT_TRIANGLE)) {
        GpuInstance inst = instances[light.instance];
        Corners tp = load_corners(light.triangle);
        vec2 b = sample_triangle(u1, u2);
        vec3 p_obj = (1.0 - b.x - b.y) * tp.p0 + b.x * tp.p1 + b.y * tp.p2;
        vec3 p = transform_point(inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2, p_obj);
        vec3 e1 = transform_vector(inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2, tp.p1 - tp.p0);
        vec3 e2 = transform_vector(inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2, tp.p2 - tp.p0);
        vec3 nl = normalize(cross(e1, e2));
        vec3 to_light = p - origin;
        float dist = length(to_light);
        vec3 wi = to_light / dist;
        float cos_surface = dot(s.shading_normal, wi);
        float cos_light = abs(dot(nl, wi));
        if (cos_surface <= 0.0 || dot(s.geometric_normal, wi) <= 0.0 || cos_light <= 0.0) {
            return false;
        }
        ray.origin = origin;
        if (RAY_OFFSET == RAY_OFFSET_ERROR_BOUND) {
            // pbrt-v4 SpawnRayTo: the sampled light point carries rounding error too; offset it
            // towards the shading point by its bound, so the shadow ray can't hit the light itself.
            vec3 e_obj = gamma_n(7.0) * (abs((1.0 - b.x - b.y) * tp.p0) + abs(b.x * tp.p1) + abs(b.y * tp.p2));
            vec3 e_w = transform_error(inst.object_to_world_0, inst.object_to_world_1, inst.object_to_world_2, p_obj, e_obj);
            vec3 target = offset_ray_origin(p, e_w, nl, dot(nl, origin - p) >= 0.0 ? 1.0 : -1.0);
            ray.direction = target - origin;
            ray.tmax = 1.0 - 1e-4;
        } else {
            ray.direction = wi;
            ray.tmax = dist * (1.0 - 1e-4);
        }
        vec3 emission = materials[triangles[light.triangle].material].emission;
        float pdf = light_pdf(emission, dist, cos_light);
        float weight = power_heuristic(pdf, cos_surface / PI);
        ray.contribution = f * emission * cos_surface * weight / pdf;
        return true;
    }
    vec3 wi;
    float tmax;
    vec3 radiance;
    if (HAS_POINT_LIGHTS && (!HAS_DIRECTIONAL_LIGHTS || light.kind == LIGHT_POINT)) {
        vec3 to_light = light.vector - origin;
        float dist = length(to_light);
        wi = to_light / dist;
        tmax = dist;
        radiance = light.power / (dist * dist);
    } else {
        wi = -light.vector;
        tmax = INFINITY;
        radiance = light.power;
    }
    float cos_surface = dot(s.shading_normal, wi);
    if (cos_surface <= 0.0 || dot(s.geometric_normal, wi) <= 0.0) {
        return false;
    }
    // A delta light can't be hit by BSDF sampling: no MIS weight.
    ray = ShadowRay(origin, wi, tmax, f * radiance * cos_surface / light.select_pdf);
    return true;
}

// Direct light at a diffuse surface (the megakernel's next-event estimate): the light sample,
// counted where its shadow ray is unoccluded.
vec3 direct_light(Surface s, inout uint rng) {
    ShadowRay ray;
    if (!sample_light(s, rng, ray) || occluded(ray.origin, ray.direction, ray.tmax)) {
        return vec3(0.0);
    }
    return ray.contribution;
}

// The camera ray's direction through a uniform point of `pixel` (y down the image); draws the
// pixel's first two random numbers. Both execution models start their paths with it.
vec3 camera_direction(uvec2 pixel, inout uint rng) {
    float jx = rng_next(rng);
    float jy = rng_next(rng);
    vec2 ndc = vec2((float(pixel.x) + jx) / float(params.width), (float(pixel.y) + jy) / float(params.height)) * 2.0 - 1.0;
    return params.camera_forward + ndc.x * params.camera_right - ndc.y * params.camera_up;
}

// What a path carries from one vertex to the next: the megakernel keeps it in registers, the
// wavefront in structure-of-arrays buffers between its passes (glsl/wavefront.glsl).
struct PathState {
    vec3 origin;        // the next ray
    vec3 direction;
    vec3 throughput;
    bool specular;      // the last scattering was a delta lobe (or the camera)
    float bsdf_pdf;     // solid-angle pdf of the last diffuse scattering
};

PathState path_start(vec3 origin, vec3 direction) {
    return PathState(origin, direction, vec3(1.0), true, 0.0);
}

// Radiance a ray that left the scene gathers from the environment.
vec3 escaped_radiance(PathState p) {
    return HAS_ENVIRONMENT ? p.throughput * params.environment : vec3(0.0);
}

// Emission seen at `hit`, MIS-weighted against the light sample that could have found the same
// point (none after a delta lobe or from the camera).
vec3 emitted_radiance(PathState p, Surface s, Hit hit) {
    if (!HAS_AREA_LIGHTS || s.emission == vec3(0.0)) {
        return vec3(0.0);
    }
    float weight = 1.0;
    if (!p.specular) {
        float dist = hit.t * length(p.direction);
        float cos_light = abs(dot(s.geometric_normal, p.direction)) / length(p.direction);
        weight = power_heuristic(p.bsdf_pdf, light_pdf(s.emission, dist, cos_light));
    }
    return p.throughput * s.emission * weight;
}

// Next-event estimation runs at diffuse vertices. Kinds the scene lacks are compiled out; the
// last kind left needs no test.
bool diffuse_vertex(Surface s) {
    return HAS_DIFFUSE && ((!HAS_MIRROR && !HAS_DIELECTRIC) || s.kind == MATERIAL_DIFFUSE);
}

// Russian roulette for the ray about to be cast, bounce ray depth + 1: roulette decides it once
// RR_START bounce rays have been cast. Its emission and next-event estimates at the vertex it
// reaches, and everything after, carry the 1/q. False: the path ends here.
bool russian_roulette(uint depth, inout vec3 throughput, inout uint rng) {
    if (RR_START != LIMIT_NONE && depth >= RR_START) {
        float q = clamp(max(max(throughput.x, throughput.y), throughput.z), RR_Q_MIN, RR_Q_MAX);
        if (rng_next(rng) >= q) {
            return false;
        }
        throughput /= q;
    }
    return true;
}

// What scatter() decided.
const uint PATH_CONTINUE = 0u;  // p holds the next ray
const uint PATH_END = 1u;       // absorbed, no useful continuation, or cut by roulette
const uint PATH_PROBE = 2u;     // PROBE_DIELECTRIC reached the dielectric code: the sample is NaN

// The scattering step at the vertex of bounce `depth` (after its next-event estimate), then
// Russian roulette: turns p into the path's next ray, or ends it.
uint scatter(Surface s, uint depth, inout PathState p, inout uint rng) {
    // Rule 2 of docs/effects.md: with no emissive surface and a black environment, a ray
    // leaving this vertex gathers light only through next-event estimation where it lands,
    // which needs another bounce; on the last bounce that ray can add nothing, so it is not cast.
    bool last = NO_HIT_EMITTER && depth + 1u >= params.bounces;
    vec3 d = normalize(p.direction);
    if (diffuse_vertex(s)) {
        if (last) {
            return PATH_END;
        }
        float u1 = rng_next(rng);
        float u2 = rng_next(rng);
        vec3 wi = sample_cosine(s.shading_normal, u1, u2);
        float cos_g = dot(wi, s.geometric_normal);
        if (cos_g <= 0.0) {
            return PATH_END;  // sampled below the true surface: the path is absorbed
        }
        // f cos / pdf = (albedo / pi) cos / (cos / pi) = albedo.
        p.throughput *= s.base_color;
        p.bsdf_pdf = dot(wi, s.shading_normal) / PI;
        p.specular = false;
        p.origin = offset_origin(s, 1.0);
        p.direction = wi;
    } else if (HAS_MIRROR && (!HAS_DIELECTRIC || s.kind == MATERIAL_MIRROR)) {
        if (last) {
            return PATH_END;
        }
        p.throughput *= s.base_color;
        p.specular = true;
        p.origin = offset_origin(s, 1.0);
        p.direction = reflect(d, s.shading_normal);
        if (dot(p.direction, s.geometric_normal) <= 0.0) {
            return PATH_END;
        }
    } else if (HAS_DIELECTRIC) {
        // The would-be-hit probe of tests/effects.rs: a NaN sample is counted by render.comp,
        // so a non-zero count proves this code is in the pipeline and was reached.
        if (PROBE_DIELECTRIC) {
            return PATH_PROBE;
        }
        if (last) {
            return PATH_END;
        }
        // Smooth dielectric; the winding says which side is inside.
        float eta = s.front_face ? 1.0 / s.ior : s.ior;
        float cos_i = -dot(d, s.shading_normal);
        float cos_t;
        float reflectance = fresnel_dielectric(cos_i, eta, cos_t);
        p.throughput *= s.base_color;
        p.specular = true;
        if (rng_next(rng) < reflectance) {
            p.origin = offset_origin(s, 1.0);
            p.direction = reflect(d, s.shading_normal);
        } else {
            p.origin = offset_origin(s, -1.0);
            p.direction = normalize(eta * d + (eta * cos_i - cos_t) * s.shading_normal);
        }
    } else {
        return PATH_END;  // unreachable: the flags cover every material kind the scene uses
    }
    if (p.throughput == vec3(0.0)) {
        return PATH_END;
    }
    return russian_roulette(depth, p.throughput, rng) ? PATH_CONTINUE : PATH_END;
}

// One path sample through pixel-space ray (origin, direction): the megakernel's loop over the
// shared steps above (the wavefront runs the same steps as separate passes).
vec3 trace_path(vec3 origin, vec3 direction, inout uint rng) {
    vec3 radiance = vec3(0.0);
    PathState p = path_start(origin, direction);
    // Rule 1 of docs/effects.md: nothing emits and the environment is black, so every path
    // carries exactly zero radiance; casting no ray at all gives the same (black) image.
    if (NO_RADIANCE) {
        return vec3(0.0);
    }
    for (uint depth = 0u;; depth++) {
        Hit hit = hit_init(INFINITY, false);
        if (depth == 0u) {
            rays_camera++;
        } else {
            rays_bounce++;
        }
        trace_scene(p.origin, p.direction, 0.0, hit);
        if (hit.triangle == LIMIT_NONE) {
            radiance += escaped_radiance(p);
            break;
        }
        Surface s = surface_at(hit, p.origin, p.direction);
        assign_record(depth, hit, s.position, p.direction);
        radiance += emitted_radiance(p, s, hit);
        if (depth >= params.bounces) {
            break;
        }
        if (diffuse_vertex(s)) {
            radiance += p.throughput * direct_light(s, rng);
        }
        uint step = scatter(s, depth, p, rng);
        if (step == PATH_PROBE) {
            return vec3(uintBitsToFloat(0x7fc00000u));
        }
        if (step != PATH_CONTINUE) {
            break;
        }
    }
    return radiance;
}

#endif
