// Random numbers and sampling routines. Mirrored by src/render/sampling.rs.
#ifndef STRAHL_SAMPLING_GLSL
#define STRAHL_SAMPLING_GLSL

// PCG hash (Jarzynski & Olano 2020, "Hash Functions for GPU Rendering"): one 32-bit state per
// pixel, seeded from (seed, frame, pixel) so every pixel's stream is independent of dispatch
// order and a render repeats bit for bit.
uint pcg_hash(uint x) {
    uint state = x * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

uint rng_init(uint seed, uint frame, uint pixel) {
    return pcg_hash(pixel ^ pcg_hash(frame ^ pcg_hash(seed)));
}

// A float in [0, 1): the top 24 bits of the next hash.
float rng_next(inout uint state) {
    state = pcg_hash(state);
    return float(state >> 8) * (1.0 / 16777216.0);
}

// An orthonormal basis around unit n (Duff et al. 2017, "Building an Orthonormal Basis, Revisited").
void onb(vec3 n, out vec3 t, out vec3 b) {
    float s = n.z >= 0.0 ? 1.0 : -1.0;
    float a = -1.0 / (s + n.z);
    float c = n.x * n.y * a;
    t = vec3(1.0 + s * n.x * n.x * a, s * c, -s * n.x);
    b = vec3(c, s + n.y * n.y * a, -n.y);
}

// Cosine-weighted hemisphere direction around n (Malley's method); pdf = cos / pi.
vec3 sample_cosine(vec3 n, float u1, float u2) {
    float r = sqrt(u1);
    float phi = 2.0 * PI * u2;
    vec3 t, b;
    onb(n, t, b);
    float z = sqrt(max(0.0, 1.0 - u1));
    return normalize(r * cos(phi) * t + r * sin(phi) * b + z * n);
}

// A uniform point on a triangle: barycentrics (b1, b2) of p1, p2 (square-root parametrisation).
vec2 sample_triangle(float u1, float u2) {
    float su = sqrt(u1);
    return vec2(su * (1.0 - u2), su * u2);
}

float luminance(vec3 c) {
    return dot(c, vec3(0.2126, 0.7152, 0.0722));
}

// Unpolarised Fresnel reflectance of a smooth dielectric; eta = n_incident / n_transmitted.
float fresnel_dielectric(float cos_i, float eta, out float cos_t) {
    float sin2_t = eta * eta * max(0.0, 1.0 - cos_i * cos_i);
    if (sin2_t >= 1.0) {
        cos_t = 0.0;
        return 1.0;
    }
    cos_t = sqrt(1.0 - sin2_t);
    float rs = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    float rp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    return 0.5 * (rs * rs + rp * rp);
}

// Power heuristic with beta = 2 (Veach 1997).
float power_heuristic(float pdf_a, float pdf_b) {
    float a = pdf_a * pdf_a;
    return a / (a + pdf_b * pdf_b);
}

#endif
