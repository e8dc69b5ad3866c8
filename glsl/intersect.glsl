// Ray/triangle and ray/box tests, and the robustness helpers they need.
// Mirrors src/geometry.rs and src/robust/mod.rs operation for operation.
//
// The robustness knobs are specialization constants (ids 32..47, src/robust/mod.rs), so each
// variant's cost can be measured; the defaults are the robust choices.
// References: Woop, Benthin & Wald 2013 (watertight test); Ize 2013 (robust slab margins);
// pbrt-v4 sections 6.5.3 and 6.8 (error bounds, OffsetRayOrigin).
#ifndef STRAHL_INTERSECT_GLSL
#define STRAHL_INTERSECT_GLSL

layout(constant_id = SPEC_WATERTIGHT) const bool WATERTIGHT = true;
// WATERTIGHT_F64: a t within its own f32 error bound is decided in f64 (resolve_triangle_t_f64).
// In the f64-free module (build.rs defines STRAHL_NO_FLOAT64) the constant stays declared, so
// every module takes the same specialization map, but no code reads it: a SPIR-V module that
// uses `double` anywhere declares the Float64 capability, which a device without shaderFloat64
// must reject even where a specialization constant makes that code unreachable.
layout(constant_id = SPEC_WATERTIGHT_F64) const bool WATERTIGHT_F64 = true;
layout(constant_id = SPEC_SLAB_MARGIN) const bool SLAB_MARGIN = true;
layout(constant_id = SPEC_RAY_OFFSET) const uint RAY_OFFSET = 2;
layout(constant_id = SPEC_REJECT_NON_FINITE) const bool REJECT_NON_FINITE = true;

const uint RAY_OFFSET_NONE = 0u;
const uint RAY_OFFSET_FIXED = 1u;
const uint RAY_OFFSET_ERROR_BOUND = 2u;

// gamma(n) = n u / (1 - n u), u = 2^-24 (Higham; pbrt-v4 eq. 6.28), as src/robust/mod.rs computes it.
float gamma_n(float n) {
    float nu = n * 5.9604645e-8;
    return nu / (1.0 - nu);
}

// gamma(8): 4 ulp per side, for GPU division's 2.5 ulp plus the subtraction and product (Ize 2013).
#define SLAB_MARGIN_VALUE gamma_n(8.0)

// NaN-safe min/max: SPIR-V FMin/FMax (GLSL's min and max) return an undefined operand when one
// is NaN; GLSL.std.450's NMin and NMax return the other operand, as Rust's f32::min/max do
// (src/bih/traverse.rs `split`). GLSL names no built-in for them, so they are declared as SPIR-V
// instructions (GL_EXT_spirv_intrinsics): on the NVIDIA GPU each is one instruction, where the
// compare-and-select form they replace (`b < a ? b : a`) took two in every inner node's split.
#extension GL_EXT_spirv_intrinsics : require
spirv_instruction(set = "GLSL.std.450", id = 79) float nan_safe_min(float a, float b);
spirv_instruction(set = "GLSL.std.450", id = 80) float nan_safe_max(float a, float b);

// Multiplicative widening keeps +-inf and NaN as they are.
float widen_down(float t) { return t * (t > 0.0 ? 1.0 - SLAB_MARGIN_VALUE : 1.0 + SLAB_MARGIN_VALUE); }
float widen_up(float t) { return t * (t > 0.0 ? 1.0 + SLAB_MARGIN_VALUE : 1.0 - SLAB_MARGIN_VALUE); }

bool finite3(vec3 v) {
    return !any(isnan(v)) && !any(isinf(v));
}

float next_float_up(float v) {
    if (isinf(v) && v > 0.0) {
        return v;
    }
    if (v == 0.0) {
        v = 0.0;  // -0 -> +0
    }
    uint bits = floatBitsToUint(v);
    return uintBitsToFloat(v >= 0.0 ? bits + 1u : bits - 1u);
}

float next_float_down(float v) {
    if (isinf(v) && v < 0.0) {
        return v;
    }
    if (v == 0.0) {
        v = -0.0;
    }
    uint bits = floatBitsToUint(v);
    return uintBitsToFloat(v > 0.0 ? bits - 1u : bits + 1u);
}

// pbrt-v4 OffsetRayOrigin: p with absolute error err, pushed along unit n to `side`, rounded away.
vec3 offset_ray_origin(vec3 p, vec3 err, vec3 n, float side) {
    precise float d = dot(abs(n), err);
    precise vec3 offset = d * side * n;
    precise vec3 po = p + offset;
    for (int i = 0; i < 3; i++) {
        if (offset[i] > 0.0) {
            po[i] = next_float_up(po[i]);
        } else if (offset[i] < 0.0) {
            po[i] = next_float_down(po[i]);
        }
    }
    return po;
}

// Absolute error bound of an affine transform (rows r0..r2) applied to p, whose own bound is e
// (pbrt-v4 Transform::operator()(Point3fi)): gamma(3) per row, plus e grown by 1 + gamma(3).
vec3 transform_error(vec4 r0, vec4 r1, vec4 r2, vec3 p, vec3 e) {
    float g = gamma_n(3.0);
    vec3 ap = abs(p);
    return vec3(g * (dot(abs(r0.xyz), ap) + abs(r0.w)) + (1.0 + g) * dot(abs(r0.xyz), e),
                g * (dot(abs(r1.xyz), ap) + abs(r1.w)) + (1.0 + g) * dot(abs(r1.xyz), e),
                g * (dot(abs(r2.xyz), ap) + abs(r2.w)) + (1.0 + g) * dot(abs(r2.xyz), e));
}

// Möller & Trumbore 1997, two-sided; accepts t in (tmin, tmax); u, v weight p1 and p2.
bool intersect_triangle_mt(vec3 origin, vec3 direction, float tmin, float tmax, vec3 p0, vec3 p1, vec3 p2,
                           out float t, out float u, out float v) {
    vec3 e1 = p1 - p0;
    vec3 e2 = p2 - p0;
    vec3 pvec = cross(direction, e2);
    float det = dot(e1, pvec);
    t = 0.0; u = 0.0; v = 0.0;
    if (det == 0.0 || isinf(det) || isnan(det)) {
        return false;
    }
    float inv_det = 1.0 / det;
    vec3 tvec = origin - p0;
    u = dot(tvec, pvec) * inv_det;
    if (!(u >= 0.0 && u <= 1.0)) {
        return false;
    }
    vec3 qvec = cross(tvec, e1);
    v = dot(direction, qvec) * inv_det;
    if (v < 0.0 || u + v > 1.0) {
        return false;
    }
    t = dot(e2, qvec) * inv_det;
    return t > tmin && t < tmax;
}

// The triangle tests' answers: TRI_AMBIGUOUS is a t in (tmin, delta_t] with the edge tests
// passed, which f32 can't tell from a hit at or behind the origin; only with WATERTIGHT_F64 is it
// returned (for `resolve_triangle_t_f64`), else it is a miss, as in pbrt-v4.
const int TRI_MISS = 0;
const int TRI_HIT = 1;
const int TRI_AMBIGUOUS = 2;

// The watertight test's frame: kz the dominant axis of the direction, kx and ky the next two
// (pbrt-v4's permutation; ties go to the later axis, as in src/geometry.rs).
ivec3 watertight_axes(vec3 direction) {
    vec3 ad = abs(direction);
    int kz = ad.x > ad.y ? (ad.x > ad.z ? 0 : 2) : (ad.y > ad.z ? 1 : 2);
    int kx = kz == 2 ? 0 : kz + 1;
    int ky = kx == 2 ? 0 : kx + 1;
    return ivec3(kx, ky, kz);
}

// A ray as the triangle tests read it: what depends only on the ray is computed once per ray
// (per instance, in that instance's object space), not once per triangle test — the
// watertight test's axis permutation and shear (Woop, Benthin & Wald 2013, section 3) and the
// slab test's reciprocal direction. Of the permutation it keeps only kz (kx and ky follow from
// it), of the shear only sx and sy (sz = 1 / d[kz] is inv_dir[kz], the same division). On its
// own that saved the NVIDIA H100 no register and cost the grid kernel 2.5% (the derivations are
// work in every triangle test; docs/results/h100-register-pressure). The full ivec3 k and vec3
// shear again, on f7e5a71, traced the 1M room's camera batch 1.7% faster on the grid and 3.0%
// slower on the persistent lanes, which trace it by default, and its diffuse and AO batches
// 1.2-4.0% slower under both (docs/results/h100-split-instructions): the compact ray stays.
struct TraceRay {
    vec3 origin;
    vec3 direction;
    vec3 inv_dir;
    uint kz;      // watertight_axes(direction).z
    vec2 shear;   // (-d[kx] / d[kz], -d[ky] / d[kz])
};

// kx and ky of watertight_axes, from kz.
int watertight_kx(uint kz) { return kz == 2u ? 0 : int(kz) + 1; }
int watertight_ky(uint kz) { return kz == 0u ? 2 : int(kz) - 1; }

TraceRay trace_ray(vec3 origin, vec3 direction) {
    ivec3 k = watertight_axes(direction);
    precise vec3 inv_dir = 1.0 / direction;
    precise float sx = -direction[k.x] / direction[k.z];
    precise float sy = -direction[k.y] / direction[k.z];
    return TraceRay(origin, direction, inv_dir, uint(k.z), vec2(sx, sy));
}

// The object level's ray: its slab tests read origin and inv_dir only, and the instances'
// rays are built from origin and direction; it tests no triangle, so it needs no shear.
// inv_dir is the same division as trace_ray's.
TraceRay world_ray(vec3 origin, vec3 direction) {
    precise vec3 inv_dir = 1.0 / direction;
    return TraceRay(origin, direction, inv_dir, 0u, vec2(0.0));
}

// a * d - b * c with its sign exact, in f32: Kahan's 2x2 determinant with fused multiply-adds
// (w = b * c rounded, f = w - b * c exactly, e = a * d - w rounded once; Jeannerod, Louvet &
// Muller 2013 bound its relative error by 2u, so it is 0 only where the exact value is and has
// its sign elsewhere). That needs the products' rounding errors to be normal floats even where a
// driver flushes subnormals (2^-126 and up: products of at least 2^-126 * 2^48): below 2^-64 it
// answers 0, "on the edge", the conservative f32 answer. (A driver whose fma() rounds twice, as
// Vulkan allows, gets f = 0 and the plain difference: a zero then stays 0, as conservative.)
float exact_edge(float a, float d, float b, float c) {
    precise float w = b * c;
    if (max(abs(a * d), abs(w)) < 5.421011e-20) {
        return 0.0;
    }
    precise float e = fma(a, d, -w);
    precise float f = fma(-b, c, w);
    precise float r = e + f;
    return r;
}

// Watertight test (Woop, Benthin & Wald 2013, in pbrt-v4's form): see src/geometry.rs for the
// reasoning. `precise` keeps every product and sum rounded separately (no FMA contraction), so the
// two triangles sharing an edge compute bit-identical edge functions and the CPU agrees, which
// computes the same shear per triangle. Zero-area triangles (which pbrt-v4 tests for here) never
// reach this test: `SceneData::build` leaves them out of every leaf (src/render/scene_data.rs).
int intersect_triangle_watertight(TraceRay ray, float tmin, float tmax, vec3 p0, vec3 p1, vec3 p2,
                                  out float t, out float u, out float v, out float bound) {
    t = 0.0; u = 0.0; v = 0.0; bound = 0.0;
    vec3 origin = ray.origin;
    int kz = int(ray.kz), kx = watertight_kx(ray.kz), ky = watertight_ky(ray.kz);
    precise vec3 a = p0 - origin;
    precise vec3 b = p1 - origin;
    precise vec3 c = p2 - origin;
    float sx = ray.shear.x, sy = ray.shear.y, sz = ray.inv_dir[kz];
    precise float ax = a[kx] + sx * a[kz];
    precise float ay = a[ky] + sy * a[kz];
    precise float bx = b[kx] + sx * b[kz];
    precise float by = b[ky] + sy * b[kz];
    precise float cx = c[kx] + sx * c[kz];
    precise float cy = c[ky] + sy * c[kz];
    precise float e0 = bx * cy - by * cx;
    precise float e1 = cx * ay - cy * ax;
    precise float e2 = ax * by - ay * bx;
    // An edge function that rounds to exactly 0 has no sign in f32: recompute all three with
    // their exact signs (exact_edge, f32 with FMA; pbrt-v4 recomputes them in f64). A nonzero
    // rounded difference already has the exact sign (rounding is monotonic), so the two triangles
    // sharing an edge agree on its side whichever of them recomputes it. With products below
    // 2^-64 a zero stays 0, "on the edge": both neighbours report the hit, none is lost.
    if (e0 == 0.0 || e1 == 0.0 || e2 == 0.0) {
        e0 = exact_edge(bx, cy, by, cx);
        e1 = exact_edge(cx, ay, cy, ax);
        e2 = exact_edge(ax, by, ay, bx);
    }
    if ((e0 < 0.0 || e1 < 0.0 || e2 < 0.0) && (e0 > 0.0 || e1 > 0.0 || e2 > 0.0)) {
        return TRI_MISS;
    }
    precise float det = e0 + e1 + e2;
    if (!(abs(det) > 0.0)) {
        return TRI_MISS;  // zero, or NaN from degenerate or non-finite input
    }
    precise float az = a[kz] * sz;
    precise float bz = b[kz] * sz;
    precise float cz = c[kz] * sz;
    precise float t_scaled = e0 * az + e1 * bz + e2 * cz;
    precise float inv_det = 1.0 / det;
    t = t_scaled * inv_det;
    if (!(t > tmin && t < tmax)) {
        return TRI_MISS;
    }
    // pbrt-v4's conservative bound on t's rounding error: never report a hit at or behind the origin.
    // (Refined shear term, see src/geometry.rs.)
    float max_z_raw = max(max(abs(a[kz]), abs(b[kz])), abs(c[kz]));
    float max_zt = max(max(abs(az), abs(bz)), abs(cz));
    float delta_z = gamma_n(3.0) * max_zt;
    float max_xt = max(max(abs(ax), abs(bx)), abs(cx));
    float max_yt = max(max(abs(ay), abs(by)), abs(cy));
    float delta_x = gamma_n(8.0) * (max_xt + 2.0 * abs(sx) * max_z_raw);
    float delta_y = gamma_n(8.0) * (max_yt + 2.0 * abs(sy) * max_z_raw);
    float delta_e = 2.0 * (gamma_n(2.0) * max_xt * max_yt + delta_y * max_xt + delta_x * max_yt);
    float max_e = max(max(abs(e0), abs(e1)), abs(e2));
    float delta_t = 3.0 * (gamma_n(3.0) * max_e * max_zt + delta_e * max_zt + delta_z * max_e) * abs(inv_det);
    u = e1 * inv_det;
    v = e2 * inv_det;
    bound = delta_t;
    if (t > delta_t) {
        return TRI_HIT;
    }
    // 0 < t <= delta_t: pbrt-v4 rejects it, which is right for the surface a ray leaves (its
    // offset origin is behind that plane) but loses real crossings of another surface the origin
    // sits next to (a ray leaving a wall at the floor's seam). With f64 the caller decides it once
    // per ray, after traversal (`resolve_triangle_t_f64`), so the f64 code runs once per query,
    // not per triangle test (src/geometry.rs decides it at once: the same answer).
#ifndef STRAHL_NO_FLOAT64
    if (WATERTIGHT_F64) {
        return TRI_AMBIGUOUS;
    }
#endif
    return TRI_MISS;
}

#ifndef STRAHL_NO_FLOAT64
// p in the test's frame, in f64: translated by -o, permuted (k), sheared by s.
dvec3 shear_f64(vec3 p, dvec3 o, ivec3 k, dvec3 s) {
    precise dvec3 a = dvec3(p) - o;
    precise dvec3 r = dvec3(a[k.x] + s.x * a[k.z], a[k.y] + s.y * a[k.z], a[k.z] * s.z);
    return r;
}

// Decides a TRI_AMBIGUOUS t in f64: t recomputed from the same f32 inputs (exact in f64) by the
// same translation, permutation, shear and edge functions, against delta_t at f64's unit
// roundoff. delta_t's terms are each gamma(n) ~ n u times magnitudes shared by f32 and f64, so the
// f64 bound is delta_t * 2^-29, doubled for the second-order terms. Mirrors src/geometry.rs.
bool resolve_triangle_t_f64(vec3 origin, vec3 direction, float tmin, float tmax, vec3 p0, vec3 p1, vec3 p2,
                            float delta_t, out float t) {
    ivec3 k = watertight_axes(direction);
    dvec3 d = dvec3(direction);
    precise dvec3 s = dvec3(-d[k.x] / d[k.z], -d[k.y] / d[k.z], 1.0LF / d[k.z]);
    dvec3 o = dvec3(origin);
    precise dvec3 a = shear_f64(p0, o, k, s);
    precise dvec3 b = shear_f64(p1, o, k, s);
    precise dvec3 c = shear_f64(p2, o, k, s);
    precise double e0 = b.x * c.y - b.y * c.x;
    precise double e1 = c.x * a.y - c.y * a.x;
    precise double e2 = a.x * b.y - a.y * b.x;
    precise double t64 = (e0 * a.z + e1 * b.z + e2 * c.z) / (e0 + e1 + e2);
    t = float(t64);
    return t64 > double(delta_t) * (2.0LF / 536870912.0LF) && t > tmin && t < tmax;
}
#endif

int intersect_triangle(TraceRay ray, float tmin, float tmax, vec3 p0, vec3 p1, vec3 p2,
                       out float t, out float u, out float v, out float bound) {
    if (WATERTIGHT) {
        return intersect_triangle_watertight(ray, tmin, tmax, p0, p1, p2, t, u, v, bound);
    }
    bound = 0.0;
    return intersect_triangle_mt(ray.origin, ray.direction, tmin, tmax, p0, p1, p2, t, u, v) ? TRI_HIT : TRI_MISS;
}

// Slab test: the interval [t0, t1] within [tmin, tmax] where the ray is inside the box; with
// SLAB_MARGIN the per-axis entry shrinks and exit grows by gamma(8) (Ize 2013).
bool clip_box(vec3 bmin, vec3 bmax, vec3 origin, vec3 inv_dir, float tmin, float tmax, out float t0, out float t1) {
    vec3 a = (bmin - origin) * inv_dir;
    vec3 b = (bmax - origin) * inv_dir;
    // 0 * inf = NaN: zero direction with the origin in a face plane; the ray runs inside the
    // closed slab, so that axis does not bound t (as in src/geometry.rs).
    bvec3 on_face = bvec3(uvec3(isnan(a)) | uvec3(isnan(b)));
    vec3 lo = mix(min(a, b), vec3(-INFINITY), on_face);
    vec3 hi = mix(max(a, b), vec3(INFINITY), on_face);
    if (SLAB_MARGIN) {
        lo = vec3(widen_down(lo.x), widen_down(lo.y), widen_down(lo.z));
        hi = vec3(widen_up(hi.x), widen_up(hi.y), widen_up(hi.z));
    }
    t0 = max(max(max(lo.x, lo.y), lo.z), tmin);
    t1 = min(min(min(hi.x, hi.y), hi.z), tmax);
    return t0 <= t1;
}

#endif
