// Ray/triangle and ray/box tests. Mirrors src/geometry.rs operation for operation.
#ifndef STRAHL_INTERSECT_GLSL
#define STRAHL_INTERSECT_GLSL

// Möller & Trumbore 1997, two-sided; accepts t in (tmin, tmax); u, v weight p1 and p2.
bool intersect_triangle(vec3 origin, vec3 direction, float tmin, float tmax, vec3 p0, vec3 p1, vec3 p2,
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

// Slab test: the interval [t0, t1] within [tmin, tmax] where the ray is inside the box.
bool clip_box(vec3 bmin, vec3 bmax, vec3 origin, vec3 inv_dir, float tmin, float tmax, out float t0, out float t1) {
    vec3 a = (bmin - origin) * inv_dir;
    vec3 b = (bmax - origin) * inv_dir;
    // 0 * inf = NaN: zero direction with the origin in a face plane; the ray runs inside the
    // closed slab, so that axis does not bound t (as in src/geometry.rs).
    bvec3 on_face = bvec3(uvec3(isnan(a)) | uvec3(isnan(b)));
    vec3 lo = mix(min(a, b), vec3(-INFINITY), on_face);
    vec3 hi = mix(max(a, b), vec3(INFINITY), on_face);
    t0 = max(max(max(lo.x, lo.y), lo.z), tmin);
    t1 = min(min(min(hi.x, hi.y), hi.z), tmax);
    return t0 <= t1;
}

#endif
