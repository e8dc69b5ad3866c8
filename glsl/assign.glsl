// Ray assignment keys (issue 3): what the megakernel records about each path so that the next
// frame's invocations can be reordered by a sort (the seed's scheme: a permutation rebuilt every
// frame from the previous frame's per-pixel key). With ASSIGN_TILES nothing is recorded.
#ifndef STRAHL_ASSIGN_GLSL
#define STRAHL_ASSIGN_GLSL

layout(constant_id = SPEC_ASSIGN) const uint ASSIGN = ASSIGN_TILES;

struct PathRecord {
    uint vertices;    // surface interactions of the path
    uint instance;    // first hit (object-BIH order), LIMIT_NONE for a camera miss
    uint triangle;    // first hit, global BIH-ordered index
    vec3 first;       // first hit position
    vec3 bounce;      // direction of the first continuation ray
    vec3 last;        // last surface interaction
};

PathRecord path_record = PathRecord(0u, LIMIT_NONE, LIMIT_NONE, vec3(0.0), vec3(0.0), vec3(0.0));

void assign_record(uint depth, Hit hit, vec3 position, vec3 incoming) {
    if (ASSIGN == ASSIGN_TILES) {
        return;
    }
    path_record.vertices = depth + 1u;
    if (depth == 0u) {
        path_record.instance = hit.instance;
        path_record.triangle = hit.triangle;
        path_record.first = position;
    } else if (depth == 1u) {
        path_record.bounce = normalize(incoming);
    }
    path_record.last = position;
}

// Spreads the low 10 bits of x to every third bit (for 3D Morton codes).
uint spread_bits3(uint x) {
    x &= 0x3ffu;
    x = (x | (x << 16)) & 0x030000ffu;
    x = (x | (x << 8)) & 0x0300f00fu;
    x = (x | (x << 4)) & 0x030c30c3u;
    x = (x | (x << 2)) & 0x09249249u;
    return x;
}

// Morton code of p quantised to `bits` (<= 10) per axis over the scene's bounds.
uint morton3(vec3 p, uint bits) {
    vec3 extent = max(params.scene_max - params.scene_min, vec3(1e-30));
    vec3 unit = clamp((p - params.scene_min) / extent, 0.0, 1.0);
    uvec3 q = uvec3(min(unit * float(1u << bits), vec3(float((1u << bits) - 1u))));
    return spread_bits3(q.x) | (spread_bits3(q.y) << 1) | (spread_bits3(q.z) << 2);
}

// A unit direction quantised on the octahedron (Meyer et al. 2010) to 2 * `bits` bits.
uint octahedral_bits(vec3 d, uint bits) {
    vec3 a = d / max(abs(d.x) + abs(d.y) + abs(d.z), 1e-30);
    vec2 o = a.z >= 0.0 ? a.xy : (1.0 - abs(a.yx)) * vec2(a.x >= 0.0 ? 1.0 : -1.0, a.y >= 0.0 ? 1.0 : -1.0);
    uvec2 q = uvec2(clamp(o * 0.5 + 0.5, 0.0, 1.0) * float((1u << bits) - 1u) + 0.5);
    return (q.x << bits) | q.y;
}

// The sort key of the path just traced (smaller keys are assigned to earlier invocations).
uint assign_key() {
    PathRecord r = path_record;
    if (ASSIGN == ASSIGN_BOUNCE) {
        // The seed: the number of bounces the ray made.
        return min(r.vertices, 255u);
    }
    if (ASSIGN == ASSIGN_BITPATH) {
        // The seed: the bit vector of the path the ray took down the BIH to its first hit.
        // Primitives are stored in the BIHs' depth-first leaf order (left child first), so the
        // (object-BIH instance, BIH-ordered triangle) pair orders rays exactly as their
        // root-to-leaf bit paths do, read as binary fractions (0 = left). Misses sort last.
        if (r.instance == LIMIT_NONE) {
            return 0xffffffffu;
        }
        GpuMesh mesh = meshes[instances[r.instance].mesh];
        uint local = r.triangle - mesh.first_triangle;
        uint shift = mesh.triangle_count > (1u << 20) ? findMSB(mesh.triangle_count - 1u) + 1u - 20u : 0u;
        return (min(r.instance, 4094u) << 20) | (local >> shift);
    }
    if (ASSIGN == ASSIGN_MORTON) {
        // Garanzha & Loop 2010: a hash of quantised origin and direction of the secondary ray.
        if (r.instance == LIMIT_NONE) {
            return 0xffffffffu;
        }
        return (morton3(r.first, 8u) << 8) | octahedral_bits(r.bounce, 4u);
    }
    if (ASSIGN == ASSIGN_TERMINATE) {
        // Meister et al. 2020: rays are grouped by their estimated termination point; the
        // previous frame's path ended at `last`.
        return r.vertices == 0u ? 0xffffffffu : morton3(r.last, 10u);
    }
    if (ASSIGN == ASSIGN_MATERIAL) {
        // The shading path: material kind, then material, of the first hit.
        if (r.instance == LIMIT_NONE) {
            return 0xffffffffu;
        }
        uint m = triangles[r.triangle].material;
        return (materials[m].kind << 24) | min(m, 0xffffffu);
    }
    // ASSIGN_COMPACT: a one-bit key; live paths (those that scattered at least once) first.
    return r.vertices >= 2u ? 0u : 1u;
}

#endif
