//! Procedural meshes for scene files and tests.
//!
//! Every shape is centred on the origin, uses a single material index for all its triangles and
//! winds its triangles counter-clockwise seen from outside (from inside for [`cuboid_inward`]).
//! Shapes with sharp edges are flat (no normals), so they need no duplicated corner vertices;
//! curved shapes carry smooth normals.

use std::f32::consts::{PI, TAU};

use glam::{Vec2, Vec3};

use super::Mesh;
use crate::error::{Error, Result};

fn finish(name: &str, positions: Vec<Vec3>, normals: Vec<Vec3>, uvs: Vec<Vec2>, triangles: Vec<[u32; 3]>, material: u32) -> Mesh {
    let triangle_materials = vec![material; triangles.len()];
    Mesh { name: name.to_string(), positions, normals, uvs, triangles, triangle_materials }
}

/// A `size_x` × `size_z` quad in the XZ plane facing +Y: 4 vertices, 2 triangles, flat, with
/// texture coordinates running 0..1 along +X (u) and +Z (v).
pub fn plane(size_x: f32, size_z: f32, material: u32) -> Mesh {
    let (hx, hz) = (0.5 * size_x, 0.5 * size_z);
    let positions = vec![
        Vec3::new(-hx, 0.0, -hz),
        Vec3::new(hx, 0.0, -hz),
        Vec3::new(hx, 0.0, hz),
        Vec3::new(-hx, 0.0, hz),
    ];
    let uvs = vec![Vec2::new(0.0, 0.0), Vec2::new(1.0, 0.0), Vec2::new(1.0, 1.0), Vec2::new(0.0, 1.0)];
    // Seen from +Y, going -X-Z → -X+Z → +X+Z is counter-clockwise (X right, -Z up on screen).
    let triangles = vec![[0, 2, 1], [0, 3, 2]];
    finish("plane", positions, Vec::new(), uvs, triangles, material)
}

/// Corner `i` of a box: bit 0 picks +X, bit 1 +Y, bit 2 +Z.
fn box_corners(h: Vec3) -> Vec<Vec3> {
    (0..8)
        .map(|i| {
            Vec3::new(
                if i & 1 == 0 { -h.x } else { h.x },
                if i & 2 == 0 { -h.y } else { h.y },
                if i & 4 == 0 { -h.z } else { h.z },
            )
        })
        .collect()
}

/// Outward direction of each face of [`cuboid`] and [`cuboid_inward`]: triangles `2f` and `2f + 1`
/// make face `f`. Scene files rely on this order to give the faces of a room their own materials.
pub const BOX_FACES: [Vec3; 6] = [Vec3::NEG_X, Vec3::X, Vec3::NEG_Y, Vec3::Y, Vec3::NEG_Z, Vec3::Z];

/// The 12 triangles of a box over [`box_corners`], wound outward, in [`BOX_FACES`] order.
fn box_triangles() -> Vec<[u32; 3]> {
    // Each face as four corners in counter-clockwise order seen from outside, worked out from the
    // bit layout of `box_corners`; the tests check every triangle's normal points away from the
    // centre.
    const FACES: [[u32; 4]; 6] = [
        [0, 4, 6, 2], // -X
        [1, 3, 7, 5], // +X
        [0, 1, 5, 4], // -Y
        [2, 6, 7, 3], // +Y
        [0, 2, 3, 1], // -Z
        [4, 5, 7, 6], // +Z
    ];
    FACES.iter().flat_map(|&[a, b, c, d]| [[a, b, c], [a, c, d]]).collect()
}

/// An axis-aligned box with the given half extents: 8 vertices, 12 triangles facing outward, flat.
pub fn cuboid(half_extents: Vec3, material: u32) -> Mesh {
    finish("box", box_corners(half_extents), Vec::new(), Vec::new(), box_triangles(), material)
}

/// [`cuboid`] with every triangle facing inward: the walls, floor and ceiling of a closed room.
pub fn cuboid_inward(half_extents: Vec3, material: u32) -> Mesh {
    let triangles = box_triangles().into_iter().map(|[a, b, c]| [a, c, b]).collect();
    finish("room", box_corners(half_extents), Vec::new(), Vec::new(), triangles, material)
}

/// A UV sphere: two poles on ±Y plus `rings - 1` latitude rings of `segments` vertices, so
/// `segments * (rings - 1) + 2` vertices and `2 * segments * (rings - 1)` triangles, with smooth
/// normals. `segments` is raised to at least 3 and `rings` to at least 2.
///
/// Texture coordinates: u = longitude / 2π, v = colatitude / π. The ring has no duplicated seam
/// vertex (that keeps the vertex count at the classic value), so the last column of triangles
/// interpolates u from (segments-1)/segments back to 0; textured spheres show a thin seam there.
pub fn uv_sphere(radius: f32, segments: u32, rings: u32, material: u32) -> Mesh {
    let segments = segments.max(3);
    let rings = rings.max(2);
    let mut positions = Vec::with_capacity((segments * (rings - 1) + 2) as usize);
    let mut normals = Vec::with_capacity(positions.capacity());
    let mut uvs = Vec::with_capacity(positions.capacity());
    positions.push(Vec3::Y * radius);
    normals.push(Vec3::Y);
    uvs.push(Vec2::new(0.5, 0.0));
    for ring in 1..rings {
        let theta = PI * ring as f32 / rings as f32;
        for seg in 0..segments {
            let phi = TAU * seg as f32 / segments as f32;
            // Longitude grows counter-clockwise seen from +Y (from +X towards -Z).
            let n = Vec3::new(theta.sin() * phi.cos(), theta.cos(), -theta.sin() * phi.sin());
            positions.push(n * radius);
            normals.push(n);
            uvs.push(Vec2::new(seg as f32 / segments as f32, ring as f32 / rings as f32));
        }
    }
    let south = positions.len() as u32;
    positions.push(-Vec3::Y * radius);
    normals.push(-Vec3::Y);
    uvs.push(Vec2::new(0.5, 1.0));

    let ring_vertex = |ring: u32, seg: u32| 1 + ring * segments + seg % segments;
    let mut triangles = Vec::with_capacity((2 * segments * (rings - 1)) as usize);
    for seg in 0..segments {
        triangles.push([0, ring_vertex(0, seg), ring_vertex(0, seg + 1)]);
    }
    for ring in 0..rings - 2 {
        for seg in 0..segments {
            // Seen from outside, `upper_left` is above `lower_left` and longitude grows rightward.
            let upper_left = ring_vertex(ring, seg);
            let upper_right = ring_vertex(ring, seg + 1);
            let lower_left = ring_vertex(ring + 1, seg);
            let lower_right = ring_vertex(ring + 1, seg + 1);
            triangles.push([upper_left, lower_left, lower_right]);
            triangles.push([upper_left, lower_right, upper_right]);
        }
    }
    for seg in 0..segments {
        triangles.push([south, ring_vertex(rings - 2, seg + 1), ring_vertex(rings - 2, seg)]);
    }
    finish("sphere", positions, normals, uvs, triangles, material)
}

/// Parameters of [`torus_knot`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TorusKnot {
    /// Turns around the axis of symmetry.
    pub p: u32,
    /// Turns through the hole of the torus.
    pub q: u32,
    /// Rings along the knot.
    pub knot_segments: u32,
    /// Vertices around the tube.
    pub tube_segments: u32,
    /// Largest distance of the knot's centre line from the origin in the XY plane.
    pub radius: f32,
    pub tube_radius: f32,
}

impl Default for TorusKnot {
    /// A trefoil of 39 × 13 = 507 vertices (about the size of the classic "monkey" test mesh, a
    /// smooth organic object to stand in for it).
    fn default() -> Self {
        TorusKnot { p: 2, q: 3, knot_segments: 39, tube_segments: 13, radius: 1.0, tube_radius: 0.2 }
    }
}

/// A (p, q) torus knot: a tube of `tube_radius` around a closed curve that winds `p` times around
/// the Z axis and `q` times through the hole of a torus lying in the XY plane (so it faces a camera
/// looking along -Z; its depth along Z is small).
/// `knot_segments * tube_segments` vertices (no seam duplicates: the tube closes on itself),
/// twice as many triangles, smooth normals; u runs along the knot and v around the tube.
/// Segment counts are raised to at least 3.
pub fn torus_knot(k: &TorusKnot, material: u32) -> Mesh {
    let ks = k.knot_segments.max(3);
    let ts = k.tube_segments.max(3);
    let (p, q) = (k.p as f32, k.q as f32);
    // The curve's distance from the Z axis swings between 1 and 3 (before scaling), so dividing by
    // 3 makes `radius` the knot's outer radius.
    let curve = |t: f32| {
        let r = 2.0 + (q * t).cos();
        Vec3::new(r * (p * t).cos(), r * (p * t).sin(), -(q * t).sin()) * (k.radius / 3.0)
    };
    let mut positions = Vec::with_capacity((ks * ts) as usize);
    let mut normals = Vec::with_capacity((ks * ts) as usize);
    let mut uvs = Vec::with_capacity((ks * ts) as usize);
    for i in 0..ks {
        let t = TAU * i as f32 / ks as f32;
        let c = curve(t);
        let ahead = curve(t + 1e-3);
        let behind = curve(t - 1e-3);
        let tangent = (ahead - behind).normalize();
        // The frame is a function of t alone (no transport along the curve), so it comes back to
        // itself after a full turn and the tube closes without a twist. The centre line never
        // passes through the Z axis, so `c` is never parallel to the tangent.
        let binormal = tangent.cross(c).normalize();
        let normal = binormal.cross(tangent);
        for j in 0..ts {
            let v = TAU * j as f32 / ts as f32;
            let n = normal * v.cos() + binormal * v.sin();
            positions.push(c + n * k.tube_radius);
            normals.push(n);
            uvs.push(Vec2::new(i as f32 / ks as f32, j as f32 / ts as f32));
        }
    }
    let index = |i: u32, j: u32| (i % ks) * ts + j % ts;
    let mut triangles = Vec::with_capacity((2 * ks * ts) as usize);
    for i in 0..ks {
        for j in 0..ts {
            let a = index(i, j);
            let b = index(i + 1, j);
            let c = index(i + 1, j + 1);
            let d = index(i, j + 1);
            // (tangent, normal, binormal) is right-handed and the tube's angle runs from normal to
            // binormal, so this order winds counter-clockwise seen from outside the tube.
            triangles.push([a, c, b]);
            triangles.push([a, d, c]);
        }
    }
    finish("torus_knot", positions, normals, uvs, triangles, material)
}

/// `count` small triangles at random in the box `[-0.5, 0.5]³`, for scene-size sweeps
/// (`strahl bench --sweep size`): exactly `count` triangles, three vertices of their own each
/// (`3 * count` positions), flat, one material, the same mesh for the same `seed`.
///
/// Each triangle's corners are its centre plus independent offsets in a cube of side `edge`, so
/// its size does not depend on the others. With `edge` ∝ 1/√count the triangles' total area stays
/// the same at every count: a ray crosses about as many triangles whatever `count` is, so the
/// traversal cost measures the hierarchy, not a denser or emptier scene. Centres keep every corner
/// inside the box. A corner set that is (nearly) collinear gives a sliver, which is harmless: it
/// is still a valid triangle for the BIH and the intersection test.
///
/// # Errors
/// [`Error::Invalid`] above [`MAX_RANDOM_TRIANGLES`], before anything is allocated.
pub fn random_triangles(count: u32, edge: f32, seed: u64, material: u32) -> Result<Mesh> {
    check_random_count(count)?;
    // SplitMix64 (Steele, Lea & Flood 2014): one 64-bit state, good enough statistics for
    // placing geometry, and the same sequence on every platform.
    let mut state = seed ^ 0x9e37_79b9_7f4a_7c15;
    let mut next = move || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        // 24 random bits give a float in [0, 1) without rounding up to 1.
        (z >> 40) as f32 / 16_777_216.0
    };
    let edge = edge.clamp(0.0, 1.0);
    let spread = 1.0 - edge;
    let mut positions = Vec::with_capacity(3 * count as usize);
    for _ in 0..count {
        let centre = Vec3::new(next() - 0.5, next() - 0.5, next() - 0.5) * spread;
        for _ in 0..3 {
            positions.push(centre + Vec3::new(next() - 0.5, next() - 0.5, next() - 0.5) * edge);
        }
    }
    let triangles = (0..count).map(|i| [3 * i, 3 * i + 1, 3 * i + 2]).collect();
    Ok(finish("random_triangles", positions, Vec::new(), Vec::new(), triangles, material))
}

/// The most triangles [`random_triangles`] makes: the padded corners of more
/// (`TrianglePositions`, 48 bytes each) exceed the largest storage buffer any Vulkan device can
/// bind (`maxStorageBufferRange` is a `u32`: 4 GiB − 1), so no device could trace them, and the
/// host would need over 10 GB to build them.
pub const MAX_RANDOM_TRIANGLES: u32 = (u32::MAX as usize / std::mem::size_of::<crate::layout::TrianglePositions>()) as u32;

/// Refuses a generated scene size above [`MAX_RANDOM_TRIANGLES`] (`--generated`, `--sizes`).
pub fn check_random_count(count: u32) -> Result<()> {
    if count > MAX_RANDOM_TRIANGLES {
        return Err(Error::Invalid(format!(
            "{count} generated triangles are more than any Vulkan device can bind ({MAX_RANDOM_TRIANGLES} at most: 48 bytes of corners each in one storage buffer of at most 4 GiB)"
        )));
    }
    Ok(())
}
