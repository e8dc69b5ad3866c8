// Every struct, binding number and specialization constant that crosses to the GPU.
//
// This file is the single source of truth for GPU layouts. `build.rs` `include!`s it, turns the
// same declarations into `layout.glsl` (structs, `#define`s) and every shader `#include`s that
// header, so Rust and GLSL can't drift apart. All buffers use the `scalar` block layout
// (GL_EXT_scalar_block_layout, core in Vulkan 1.2): a `vec3` is 12 bytes with 4-byte alignment,
// exactly like `[f32; 3]` in a `#[repr(C)]` struct, so no padding rules differ between the sides.
// `tests/gpu_layout.rs` has the GPU fill every field of every struct and reads it back.

/// Declares `#[repr(C)]`, `Pod` structs with a size assert, and records their GLSL form.
///
/// Each field is written `name: RustType => "glsl_type"`; the GLSL types used must be scalar
/// (`float`, `uint`, `int`) or vectors of them, so the word-by-word layout probe can fill them.
macro_rules! gpu_structs {
    ($(
        $(#[doc = $doc:literal])*
        struct $name:ident ($size:literal bytes) {
            $( $(#[doc = $fdoc:literal])* $field:ident : $ty:ty => $glsl:literal ),* $(,)?
        }
    )*) => {
        $(
            $(#[doc = $doc])*
            #[doc = concat!("\n\n`#[repr(C)]`, `Pod`, ", stringify!($size), " bytes; GLSL `", stringify!($name), "` in `layout.glsl`.")]
            #[repr(C)]
            #[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
            pub struct $name { $( $(#[doc = $fdoc])* pub $field: $ty ),* }
            const _: () = assert!(std::mem::size_of::<$name>() == $size);
        )*

        /// GLSL declarations of every shared struct, in declaration order.
        pub const GLSL_STRUCTS: &str = concat!($(
            "struct ", stringify!($name), " {\n",
            $( "    ", $glsl, " ", stringify!($field), ";\n", )*
            "};\n\n",
        )*);

        /// Every shared struct: its name, its size and its fields as (name, GLSL type).
        pub const STRUCT_FIELDS: &[(&str, usize, &[(&str, &str)])] = &[$(
            (stringify!($name), $size, &[$( (stringify!($field), $glsl) ),*]),
        )*];
    };
}

/// Declares `pub const NAME: u32` values that GLSL sees as `#define PREFIX_NAME value`.
macro_rules! gpu_constants {
    ($( $(#[doc = $mdoc:literal])* mod $module:ident ($prefix:literal) { $( $(#[doc = $doc:literal])* $name:ident = $value:literal ),* $(,)? } )*) => {
        $(
            $(#[doc = $mdoc])*
            pub mod $module { $( $(#[doc = $doc])* pub const $name: u32 = $value; )* }
        )*
        /// Every shared constant as (GLSL prefix, name, value).
        pub const GLSL_CONSTANTS: &[(&str, &str, u32)] = &[$( $( ($prefix, stringify!($name), $value), )* )*];
    };
}

gpu_structs! {
    /// One BIH node (Wächter & Keller 2006): 12 bytes, padded to 16 so that the GPU can load a
    /// node as one aligned 16-byte word (a 12-byte record is only 4-byte aligned). The CPU's
    /// form, the uniform buffer's and `--node-layout padded`'s; the storage buffer holds
    /// [`PackedBihNode`] by default.
    ///
    /// `header` bits 0..2 hold the split axis (0, 1, 2) of an inner node or 3 for a leaf.
    /// Inner node: `header >> 2` is the index of the left child; the right child follows it.
    /// `left_max` is the left child's upper clip plane, `right_min` the right child's lower one
    /// (a child with no primitives has its plane at ∓∞, so no ray ever enters it).
    /// Leaf: `header >> 2` is the primitive count and `left_max` holds, as `u32` bits, the index
    /// of the first primitive (primitives are reordered so every leaf is one contiguous run).
    struct BihNode (16 bytes) {
        header: u32 => "uint",
        left_max: f32 => "float",
        right_min: f32 => "float",
        _pad: u32 => "uint",
    }

    /// The same node packed (`RecordLayout::Packed`, `--node-layout packed`, the default): 12
    /// bytes, three quarters of the padded node's memory, read as three 4-byte words (faster on
    /// the NVIDIA H200 than the one aligned load: docs/results/h200-packed-nodes). The buffer at `NODES`
    /// holds one form or the other, as the `PACKED_NODES` constant says.
    struct PackedBihNode (12 bytes) {
        header: u32 => "uint",
        left_max: f32 => "float",
        right_min: f32 => "float",
    }

    /// Two levels of a BIH in one record (`NodeLayout::Wide`, `--node-layout wide`): an inner
    /// node (the "top" split) and its two children's splits, so one fetch decides up to four
    /// grandchildren where the binary tree needs up to three dependent fetches. Built from the
    /// binary tree by `crate::bih::wide::collapse`; the traversal (glsl/bih_traverse_wide.glsl,
    /// src/bih/wide.rs) enters the same leaves in the same order as the binary one.
    ///
    /// `axes` bits 0..2 hold the top split's axis, bits 2..4 the left half's, bits 4..6 the right
    /// half's; axis 3 means no plane: both sides get the whole interval (a half that is one
    /// leaf keeps it in its first slot and an empty leaf in its second; a chain of records that
    /// splits a leaf of more than `wide::MAX_LEAF` primitives has 3 everywhere). Slots 0, 1 are
    /// the left half's children (left, right), 2, 3 the right half's. `counts` byte k is slot
    /// k's primitive count, or `wide::INNER` when `children[k]` is the index of another record
    /// (absolute: the records of all trees share one buffer); for a leaf `children[k]` is its
    /// first primitive. 48 bytes: three aligned 16-byte words.
    struct WideBihNode (48 bytes) {
        /// Top split: the left half's upper plane, the right half's lower plane.
        top_left_max: f32 => "float",
        top_right_min: f32 => "float",
        /// The left half's split: slot 0's upper plane, slot 1's lower plane.
        left_left_max: f32 => "float",
        left_right_min: f32 => "float",
        /// The right half's split: slot 2's upper plane, slot 3's lower plane.
        right_left_max: f32 => "float",
        right_right_min: f32 => "float",
        axes: u32 => "uint",
        counts: u32 => "uint",
        children: [u32; 4] => "uvec4",
    }

    /// A triangle's world- or object-space corners, in BIH order, for intersection only. Each
    /// corner is padded to 16 bytes (`w` = 0), so a triangle test can load three aligned 16-byte
    /// words (a 36-byte record is only 4-byte aligned).
    struct TrianglePositions (48 bytes) {
        p0: [f32; 4] => "vec4",
        p1: [f32; 4] => "vec4",
        p2: [f32; 4] => "vec4",
    }

    /// The same corners packed (`RecordLayout::Packed`, `--triangle-layout packed`): 36 bytes,
    /// three quarters of the padded record's memory, read as nine 4-byte words. The buffer at
    /// `TRIANGLE_POSITIONS` holds one form or the other, as the `PACKED_CORNERS` constant says.
    struct PackedCorners (36 bytes) {
        p0: [f32; 3] => "vec3",
        p1: [f32; 3] => "vec3",
        p2: [f32; 3] => "vec3",
    }

    /// A triangle's shading data, same index as its `TrianglePositions`.
    struct GpuTriangle (16 bytes) {
        /// Global indices into the vertex buffer.
        v0: u32 => "uint",
        v1: u32 => "uint",
        v2: u32 => "uint",
        material: u32 => "uint",
    }

    /// A shading vertex (object space; positions live in `TrianglePositions`).
    struct GpuVertex (20 bytes) {
        normal: [f32; 3] => "vec3",
        uv: [f32; 2] => "vec2",
    }

    /// A mesh: its face BIH and its run of triangles (triangle indices are mesh-local in the BIH).
    struct GpuMesh (40 bytes) {
        bounds_min: [f32; 3] => "vec3",
        /// Index of the mesh's face-BIH root in the node buffer.
        root_node: u32 => "uint",
        bounds_max: [f32; 3] => "vec3",
        first_triangle: u32 => "uint",
        triangle_count: u32 => "uint",
        /// Index of the same root among the wide records (`--node-layout wide`; 0 otherwise).
        wide_root: u32 => "uint",
    }

    /// A placed mesh. Matrices are the top three rows of affine 4×4 transforms; the world box
    /// is the one the object BIH is built from (the mesh's box, transformed).
    struct GpuInstance (128 bytes) {
        world_to_object_0: [f32; 4] => "vec4",
        world_to_object_1: [f32; 4] => "vec4",
        world_to_object_2: [f32; 4] => "vec4",
        object_to_world_0: [f32; 4] => "vec4",
        object_to_world_1: [f32; 4] => "vec4",
        object_to_world_2: [f32; 4] => "vec4",
        world_min: [f32; 3] => "vec3",
        mesh: u32 => "uint",
        world_max: [f32; 3] => "vec3",
        _pad: u32 => "uint",
    }

    /// A material (see the README's material mapping).
    struct GpuMaterial (40 bytes) {
        base_color: [f32; 3] => "vec3",
        /// `MATERIAL_*` kind.
        kind: u32 => "uint",
        /// Emitted radiance (both sides of the surface).
        emission: [f32; 3] => "vec3",
        ior: f32 => "float",
        /// Index into the texture table, or `NO_TEXTURE`.
        base_color_texture: u32 => "uint",
        flags: u32 => "uint",
    }

    /// A base-colour texture: RGBA8 sRGB texels at `offset` in the texel buffer, row-major.
    struct GpuTexture (16 bytes) {
        offset: u32 => "uint",
        width: u32 => "uint",
        height: u32 => "uint",
        _pad: u32 => "uint",
    }

    /// One light for next-event estimation. Lights are chosen by a CDF over their weights.
    struct GpuLight (56 bytes) {
        /// `LIGHT_*` kind.
        kind: u32 => "uint",
        /// Emissive triangle: the instance and the global triangle index.
        instance: u32 => "uint",
        triangle: u32 => "uint",
        /// Probability of choosing this light.
        select_pdf: f32 => "float",
        /// Inclusive CDF of `select_pdf` up to this light.
        cdf: f32 => "float",
        /// World-space area of an emissive triangle.
        area: f32 => "float",
        /// Point light position, or the direction a directional light travels (normalised).
        vector: [f32; 3] => "vec3",
        /// Radiant intensity (point, W/sr) or irradiance (directional, W/m²). Triangles: unused.
        power: [f32; 3] => "vec3",
        _pad: [u32; 2] => "uvec2",
    }

    /// Per-render constants, in the uniform buffer at `BINDING_PARAMS`.
    struct FrameParams (128 bytes) {
        camera_origin: [f32; 3] => "vec3",
        width: u32 => "uint",
        /// Camera forward, scaled so the image plane is at distance 1.
        camera_forward: [f32; 3] => "vec3",
        height: u32 => "uint",
        /// Camera right, scaled by tan(fov_x / 2).
        camera_right: [f32; 3] => "vec3",
        bounces: u32 => "uint",
        /// Camera up, scaled by tan(fov_y / 2).
        camera_up: [f32; 3] => "vec3",
        seed: u32 => "uint",
        environment: [f32; 3] => "vec3",
        light_count: u32 => "uint",
        /// World bounds of all instances: the object BIH's root box.
        scene_min: [f32; 3] => "vec3",
        instance_count: u32 => "uint",
        scene_max: [f32; 3] => "vec3",
        /// Sum of all light weights before normalisation (to evaluate the MIS pdf of a hit emitter).
        light_weight_total: f32 => "float",
        /// Root of the object BIH in the node buffer.
        object_root: u32 => "uint",
        /// The frame index used for the random stream (accumulation restarts at 0).
        frame: u32 => "uint",
        /// Ray-origin offset along the geometric normal, in world units.
        ray_epsilon: f32 => "float",
        /// Root of the object BIH among the wide records (`--node-layout wide`; 0 otherwise).
        object_wide_root: u32 => "uint",
    }

    /// Rays the render kernel cast, by kind (every ray counted, for rays-per-second figures).
    struct RayCounters (20 bytes) {
        camera: u32 => "uint",
        /// Continuation rays after a scattering event.
        bounce: u32 => "uint",
        /// Next-event-estimation shadow rays.
        shadow: u32 => "uint",
        /// Invocations that found the driver's loop limiter spent (`count_loops_cut` in
        /// glsl/common.glsl, compiled in by `LOOP_PROBE`): non-zero means loops were ended by
        /// force, so the image or hits are wrong.
        loops_cut: u32 => "uint",
        /// The next ray of the persistent trace kernel's queue (glsl/trace_persistent.comp):
        /// zeroed before each dispatch, advanced by one atomic per refilling subgroup.
        trace_queue: u32 => "uint",
    }

    /// A ray for the batch trace kernel (`trace.comp`).
    struct GpuRay (32 bytes) {
        origin: [f32; 3] => "vec3",
        tmin: f32 => "float",
        direction: [f32; 3] => "vec3",
        tmax: f32 => "float",
    }

    /// The closest hit of a `GpuRay`; `instance == NO_HIT` for a miss.
    struct GpuHit (16 bytes) {
        t: f32 => "float",
        /// Global triangle index (BIH order).
        triangle: u32 => "uint",
        instance: u32 => "uint",
        /// Nodes (with `--node-layout wide`: records) visited plus triangles tested, for
        /// traversal statistics.
        work: u32 => "uint",
    }

    /// The wavefront's closest hit of a path's ray (extend pass → shade pass), per path:
    /// `triangle == LIMIT_NONE` for a miss.
    struct WavefrontHit (20 bytes) {
        t: f32 => "float",
        triangle: u32 => "uint",
        instance: u32 => "uint",
        u: f32 => "float",
        v: f32 => "float",
    }
}

gpu_constants! {
    /// Descriptor bindings of set 0, shared by every kernel.
    mod binding ("BINDING_") {
        PARAMS = 0,
        NODES = 1,
        NODES_UNIFORM = 2,
        TRIANGLE_POSITIONS = 3,
        TRIANGLES = 4,
        VERTICES = 5,
        MESHES = 6,
        INSTANCES = 7,
        MATERIALS = 8,
        TEXTURES = 9,
        TEXELS = 10,
        LIGHTS = 11,
        ACCUMULATION = 12,
        RAYS = 13,
        HITS = 14,
        PROBE = 15,
        /// `RayCounters`: rays cast by the render kernel, by kind.
        COUNTERS = 16,
        /// Ray assignment: the key of each invocation's path, for the next frame's sort.
        ASSIGN_KEYS = 17,
        /// Ray assignment: invocation → pixel (the previous frame's sorted pixel order).
        ASSIGN_PERMUTATION = 18,
        /// Divergence counters (`glsl/divergence.glsl`, `DIV_*` words), written only when the
        /// `DIVERGENCE` specialization constant compiles them in.
        DIVERGENCE = 19,
        /// The embedding API's target image (`glsl/resolve.comp`), alone in descriptor set 1.
        TARGET = 20,
        // The wavefront execution model (glsl/wavefront.glsl; Laine, Karras & Aila 2013): path
        // state in structure-of-arrays buffers indexed by path (path i is pixel i), the ray
        // queues of path indices and their counts. Sized per render (src/render/wavefront.rs).
        /// `GpuRay` per path: the ray its next extend pass traces.
        WF_RAYS = 21,
        /// `vec3` per path: the path throughput.
        WF_THROUGHPUT = 22,
        /// `vec3` per path: radiance gathered so far.
        WF_RADIANCE = 23,
        /// `uint` per path: the pixel's random-number state.
        WF_RNG = 24,
        /// `uint` per path: the bounce index of its next ray, `WF_SPECULAR` set after a delta lobe.
        WF_DEPTH = 25,
        /// `float` per path: the solid-angle pdf of its last diffuse scattering (MIS state).
        WF_MIS_PDF = 26,
        /// `WavefrontHit` per path.
        WF_HITS = 27,
        /// `uint` path indices, two queues of one per pixel: bounce b reads half b % 2 and
        /// appends its survivors to the other.
        WF_QUEUES = 28,
        /// `GpuRay` per path: the shadow ray of its last next-event estimate.
        WF_SHADOW_RAYS = 29,
        /// `vec3` per path: what that shadow ray adds when unoccluded (throughput included).
        WF_SHADOW_CONTRIBUTION = 30,
        /// `uint` path indices whose shadow ray the connect pass traces.
        WF_SHADOW_QUEUE = 31,
        /// `WF_WORDS` words: queue counts and the indirect dispatch arguments made from them.
        WF_COUNTS = 32,
    }

    /// Specialization constant ids.
    mod spec ("SPEC_") {
        /// BIH max depth: the traversal stack size (the seed's C++ template parameter).
        MAX_DEPTH = 0,
        /// 1: traverse the object BIH; 0: scan all instances.
        OBJECT_BIH = 1,
        /// 1: traverse each mesh's face BIH; 0: scan all its triangles.
        FACE_BIH = 2,
        /// 1: read nodes from the uniform buffer (the seed's constant memory); 0: storage buffer.
        NODES_IN_UNIFORM = 3,
        /// Workgroup width and height (2D tiles of pixels).
        TILE_X = 4,
        TILE_Y = 5,
        /// Ray assignment strategy (`ASSIGN_*`): which key orders the next frame's invocations.
        ASSIGN = 6,
        /// Russian roulette (glsl/path.glsl): the number of bounce rays every path casts before
        /// each further one survives only with probability q; `LIMIT_NONE` turns roulette off.
        RR_START = 12,
        /// 1: count SIMD utilisation, node visits and triangle tests (`glsl/divergence.glsl`);
        /// 0: the counting code is compiled out, so it costs nothing.
        DIVERGENCE = 7,
        /// 1: every kernel checks at its end whether the driver's loop limiter ended its loops
        /// (`DeviceInfo::loop_iteration_limit`; glsl/common.glsl), counting `loops_cut`.
        LOOP_PROBE = 8,
        /// 1: the triangle corners are `PackedCorners` (36 bytes); 0: `TrianglePositions` (48).
        PACKED_CORNERS = 9,
        /// 1: the storage buffer's BIH nodes are `PackedBihNode` (12 bytes); 0: `BihNode` (16).
        PACKED_NODES = 10,
        /// 1: the storage buffer's BIH nodes are `WideBihNode`s, two levels per record.
        WIDE_NODES = 11,
        // Robustness knobs (ids 32..47; see src/robust/mod.rs).
        /// 1: watertight ray/triangle test (Woop et al. 2013); 0: Möller–Trumbore.
        WATERTIGHT = 32,
        /// 1: decide a t within its f32 error bound in f64 (needs shaderFloat64); 0: such a t misses.
        WATERTIGHT_F64 = 33,
        /// 1: widen slab/BIH plane intervals by the Ize (2013) margin sized for GPU division.
        SLAB_MARGIN = 34,
        /// Ray-origin offset: 0 none, 1 fixed epsilon, 2 error bound (pbrt-v4).
        RAY_OFFSET = 35,
        /// 1: rays with a non-finite origin or direction are rejected before traversal.
        REJECT_NON_FINITE = 36,
        // Scene effects (ids 16..31; see src/scene/effects.rs): 1 compiles the code path in, 0
        // removes it. The GLSL defaults are all 1 (SINGLE_LIGHT, PROBE_DIELECTRIC 0): the über-kernel.
        /// Diffuse (Lambertian) surfaces: next-event estimation and cosine sampling.
        HAS_DIFFUSE = 16,
        /// Perfect mirrors.
        HAS_MIRROR = 17,
        /// Smooth dielectrics (Fresnel reflection and refraction).
        HAS_DIELECTRIC = 18,
        /// Base-colour texture fetches.
        HAS_TEXTURES = 19,
        /// Interpolated vertex normals (0: the geometric normal shades).
        HAS_SMOOTH_NORMALS = 20,
        /// Emissive triangles: emission on hit, MIS, triangle-light sampling.
        HAS_AREA_LIGHTS = 21,
        HAS_POINT_LIGHTS = 22,
        HAS_DIRECTIONAL_LIGHTS = 23,
        /// A non-black environment: escaping rays gain radiance.
        HAS_ENVIRONMENT = 24,
        /// At most one light: next-event estimation skips the CDF search.
        SINGLE_LIGHT = 25,
        /// Test only: a path reaching the dielectric code returns NaN, so RenderStats counts it.
        PROBE_DIELECTRIC = 26,
    }

    /// Material kinds.
    mod material ("MATERIAL_") {
        DIFFUSE = 0,
        MIRROR = 1,
        DIELECTRIC = 2,
    }

    /// Ray assignment strategies (issue 3; `--assign`). Keys are documented in glsl/assign.glsl.
    mod assign ("ASSIGN_") {
        TILES = 0,
        BOUNCE = 1,
        BITPATH = 2,
        MORTON = 3,
        TERMINATE = 4,
        MATERIAL = 5,
        COMPACT = 6,
    }

    /// The divergence counter buffer (issue 3), `WORDS` u32: word `SUBGROUP_SIZE` holds the
    /// largest subgroup size seen, then `SLOTS` slots of `FIELDS` counters, each a 64-bit
    /// little-endian pair of words (low, high). Slots 0..=8 are closest-hit queries by bounce
    /// (0: camera rays; 8: bounce 8 and beyond), slot `SHADOW_SLOT` any-hit (shadow) queries.
    mod divergence ("DIV_") {
        SUBGROUP_SIZE = 0,
        SLOTS = 10,
        SHADOW_SLOT = 9,
        FIELDS = 6,
        /// Queries (rays) traced.
        RAYS = 0,
        /// BIH nodes entered, both levels.
        NODES = 1,
        TRIANGLES = 2,
        /// Traversal-loop iterations executed by a subgroup (counted once per subgroup).
        ITERATIONS = 3,
        /// Active lanes summed over those iterations: ACTIVE_LANES / (ITERATIONS x subgroup
        /// size) is the SIMD utilisation.
        ACTIVE_LANES = 4,
        /// Subgroup-clock ticks from each query's start to its end, summed over its rays
        /// (VK_KHR_shader_clock, only in the `*_CLOCK` kernels; zero in the others).
        CYCLES = 5,
        /// 1 + SLOTS * FIELDS * 2.
        WORDS = 121,
    }

    /// Words of the wavefront's count buffer (`BINDING_WF_COUNTS`) and its path flags.
    mod wavefront ("WF_") {
        /// Paths in the queue this bounce's extend and shade passes read.
        QUEUE = 0,
        /// Paths the shade pass appended to the next bounce's queue (its atomic counter).
        NEXT = 1,
        /// Shadow rays the shade pass appended to the shadow queue.
        SHADOW = 2,
        /// `VkDispatchIndirectCommand` (x, y, z) of the extend and shade passes, then of the
        /// connect pass.
        EXTEND_ARGS = 4,
        CONNECT_ARGS = 8,
        WORDS = 12,
        /// `BINDING_WF_DEPTH` flag: the path's last scattering was a delta lobe (or the camera).
        SPECULAR = 0x80000000,
        /// Workgroups per row of a one-dimensional wavefront dispatch (more go to further rows).
        ROW_GROUPS = 65535,
    }

    /// Descriptor bindings of the driver peer's ray tracing pipeline (src/rtpipeline.rs,
    /// glsl/rt_trace.*), its own set 0.
    mod rt_binding ("RT_BINDING_") {
        /// The TLAS.
        TLAS = 0,
        /// `GpuRay` per ray.
        RAYS = 1,
        /// `GpuHit` per ray.
        HITS = 2,
        /// `uint` per instance: the first global triangle of its mesh.
        FIRST_TRIANGLES = 3,
    }

    /// Sentinels of the driver peer.
    mod rt ("RT_") {
        /// Triangle and instance of an any-hit query's hit: the closest-hit shader is skipped (as
        /// for shadow rays), so which triangle was found is not known.
        UNKNOWN = 0xfffffffe,
    }

    /// Light kinds.
    mod light ("LIGHT_") {
        TRIANGLE = 0,
        POINT = 1,
        DIRECTIONAL = 2,
    }

    /// `WideBihNode` encoding.
    mod wide ("WIDE_") {
        /// A slot's count byte when the slot holds another record, not a leaf.
        INNER = 255,
        /// The most primitives one slot's leaf holds; larger leaves become chains of records.
        MAX_LEAF = 254,
        /// Axis value of a split with no plane (both sides get the whole interval).
        NO_SPLIT = 3,
    }

    /// Sentinels and sizes.
    mod limits ("LIMIT_") {
        /// Nodes the uniform node buffer holds: 65520 bytes fit the 64 KiB every device offers.
        UNIFORM_NODES = 4095,
        /// `GpuHit::instance` of a miss, `GpuMaterial::base_color_texture` without a texture.
        NONE = 0xffffffff,
        /// Workgroup size of one-dimensional kernels.
        GROUP_1D = 64,
    }
}

/// The layout header every shader includes, as `build.rs` writes it.
///
/// Constants become plain integer literals so they can appear in `layout(binding = ...)`
/// qualifiers; values beyond `i32::MAX` get a `u` suffix to stay valid GLSL.
pub fn glsl_header() -> String {
    let mut defines = String::new();
    for (prefix, name, value) in GLSL_CONSTANTS {
        let suffix = if *value > i32::MAX as u32 { "u" } else { "" };
        defines += &format!("#define {prefix}{name} {value}{suffix}\n");
    }
    format!(
        "// Generated by build.rs from src/layout.rs. Do not edit.\n#ifndef STRAHL_LAYOUT_GLSL\n#define STRAHL_LAYOUT_GLSL\n\n{defines}\n{GLSL_STRUCTS}#endif\n"
    )
}
