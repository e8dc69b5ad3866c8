//! Bounding interval hierarchy (Wächter & Keller 2006): build on the CPU, traverse on CPU and GPU.
//!
//! A BIH node stores only two clip planes on one axis instead of a full box per child
//! (W&K 2006, section 2), so a node holds 12 bytes (padded to 16, for one aligned load on the
//! GPU) and the whole tree fits the GPU's caches (and, for small scenes, a uniform buffer) far
//! better than a BVH's 32-byte child boxes would. The node encoding is shared
//! with the shaders through [`crate::layout::BihNode`]; the helpers here are the only Rust code
//! that should touch its bit fields.
//!
//! - [`build()`] builds a tree over primitive boxes with the global "middle of the candidate box"
//!   heuristic of W&K 2006 section 2, or with the surface area heuristic ([`Split`]).
//! - [`traverse()`] walks it front to back with an explicit stack, exactly like the GLSL traversal,
//!   so the CPU reference renderer and the GPU agree.

pub mod build;
pub mod traverse;
pub mod wide;

pub use crate::layout::BihNode;
pub use build::build;
pub use traverse::{closest_triangle, traverse, TraversalStats};

use crate::geometry::Aabb;

/// Value of the header's two axis bits that marks a leaf (inner nodes use 0, 1, 2 for x, y, z).
pub const LEAF: u32 = 3;

/// Child indices and primitive counts live in the upper 30 bits of the header.
const MAX_PAYLOAD: u32 = (1 << 30) - 1;

/// Build parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct BihParams {
    /// Most inner nodes on any root-to-leaf path. This is also the traversal stack size (the
    /// shaders get it as the `MAX_DEPTH` specialization constant), so a deeper tree can't exist.
    pub max_depth: u32,
    /// A node of a face BIH with at most this many triangles becomes a leaf.
    pub leaf_size: u32,
    /// A node of the object BIH with at most this many instances becomes a leaf, whose
    /// instances every ray reaching it tests in turn (world box first). Larger than `leaf_size`
    /// because a leaf of instances is scanned in lockstep: the lanes of a subgroup test the same
    /// instance at the same time, where an object-level traversal sends them down different
    /// subtrees, and a room's walls and a few objects overlap too much for a BIH to separate. On
    /// the NVIDIA H200 16 renders the seed scenes (9–13 instances, one leaf) 1.16–1.37× faster
    /// than 2, and 2CylinderEngine (67 instances) 6% slower than its best, 8
    /// (docs/results/objleaf-h200).
    pub object_leaf_size: u32,
    /// Where an inner node puts its split plane.
    pub split: Split,
    /// Whether a scene keeps its two levels or is flattened into one face BIH in world space.
    pub instances: Instances,
    /// SAH split only: a node whose primitives leave more than this fraction of its region's
    /// extent empty on one side of an axis first gets an empty-space cut there (src/bih/build.rs);
    /// 1 never cuts. 0.3 is the default: the exact traversal work per ray drops 8.4–10.9% on
    /// spheres2–5, 5.4% on spheres1 and 4.6% on monkey, for about 1.4× the nodes
    /// (docs/results/empty-cut-lavapipe), and on the NVIDIA H100 spheres5 renders 12.6% faster
    /// (11.40 → 9.96 ms/frame) and the trace kernel gains 4–20% on spheres1–5, 1–5% on
    /// monkey, nothing on base and cube and loses 2–5% on the 1M-triangle room
    /// (docs/results/h100-empty-cut).
    pub empty_cut: f32,
    /// With empty-space cuts: make a cut only where the primitive tests it spares the rays
    /// through the node, bounded by its primitive count, exceed this many node visits
    /// (src/bih/build.rs `cut_pays`); at 0 every cut over `empty_cut` is made. At 2 the exact
    /// work per ray keeps 88% of the cuts' gain on spheres5 (20.29 → 18.36 against 18.09) for 7%
    /// more nodes instead of 36%, and the 1M-triangle room's tree stays within 2% of its uncut
    /// node count (docs/results/cut-price-lavapipe). The default, [`CutPrice::Auto`], prices
    /// the cuts of large trees only: on the NVIDIA H100 (docs/results/h100-split-instructions) a price
    /// of 2 traced the room with 100k, 300k and 1M random triangles up to 8% faster (none slower)
    /// and the eight seed scenes (at most 20k triangles) up to 7% slower, spheres5's 200 frames
    /// 2.8%.
    pub empty_cut_price: CutPrice,
    /// SAH split only: a node of at most this many primitives (and more than the level's leaf
    /// size) becomes a leaf where the SAH prices its best split no cheaper than the leaf, in
    /// [`Bih::expected_work`]'s units (one per node visit, one per primitive test, each weighted by
    /// the measure of the region a ray enters to pay it; the split's children priced as leaves,
    /// MacDonald & Booth 1990's termination). 0, the default, keeps splitting every node down to
    /// the leaf size. Decided before an empty-space cut. At 4 with leaf size 2, spheres1–5 have
    /// 26.8% fewer nodes and monkey 47.4% for a work per ray within −0.7…+0.7%, the 1M-triangle
    /// room 11.6% fewer (docs/results/sah-leaves-lavapipe). On the NVIDIA H200 spheres4 and
    /// spheres5 render 1.4% slower with it, monkey 0.6% faster, and the room traces within
    /// −0.5…+0.3% (docs/results/h200-packed-nodes), so it is off by default.
    pub sah_leaf_size: u32,
    /// How the leaves' triangle corners are stored for the GPU (`--triangle-layout`).
    pub triangle_layout: RecordLayout,
    /// How the BIH nodes are stored for the GPU's storage buffer (`--node-layout`); the uniform
    /// buffer of `--nodes uniform` always holds padded nodes. Packed (12 bytes) by default since
    /// 2026-12-24: on the NVIDIA H200 it rendered spheres5 and spheres4 1.2–1.3% faster than
    /// padded (monkey −0.4…+0.3%) and raised strahl's trace throughput on all 24 of the seed
    /// scenes' batches by 0.3–2.1%, to at least the driver's ray tracing pipeline's on each; in
    /// the 1M-triangle room, with packed corners too, by 2.4–4.7% (docs/results/h200-packed-nodes).
    /// Wide records halve the node fetches and are slower on the H200: the room's batches by
    /// 20–29%, renders of spheres5 and monkey by 24–56% (docs/results/h200-wide-nodes).
    pub node_layout: NodeLayout,
}

/// "max depth 32, leaf size 2, object leaf size 16, sah split, instances keep, empty cut 0.3 priced
/// at 2 from 65536 primitives": every parameter, as the reports print them (" priced at K" for a
/// fixed price, nothing for 0, ", SAH leaves up to N" and ", packed
/// triangles" added where set; the node layout always named, as its default changed on
/// 2026-12-24 and reports made before then name none: they had padded nodes).
impl std::fmt::Display for BihParams {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "max depth {}, leaf size {}, object leaf size {}, {} split, instances {}", self.max_depth, self.leaf_size, self.object_leaf_size, self.split.name(), self.instances.name())?;
        // Always named with the SAH (the default cuts, so a report must say when a run did not).
        if self.split == Split::Sah {
            write!(f, ", empty cut {}", self.empty_cut)?;
            if self.empty_cut < 1.0 {
                match self.empty_cut_price {
                    CutPrice::Auto => write!(f, " priced at {} from {} primitives", CutPrice::AUTO_PRICE, CutPrice::AUTO_FROM)?,
                    CutPrice::Fixed(k) if k > 0.0 => write!(f, " priced at {k}")?,
                    CutPrice::Fixed(_) => {}
                }
            }
            if self.sah_leaf_size > 0 {
                write!(f, ", SAH leaves up to {}", self.sah_leaf_size)?;
            }
        }
        if self.triangle_layout == RecordLayout::Packed {
            write!(f, ", packed triangles")?;
        }
        write!(f, ", {} nodes", self.node_layout.name())?;
        Ok(())
    }
}

impl BihParams {
    /// The parameters of the object BIH: `object_leaf_size` as its leaf size.
    pub fn for_objects(&self) -> BihParams {
        BihParams { leaf_size: self.object_leaf_size, ..*self }
    }
}

impl Default for BihParams {
    /// Leaf size 2: on the NVIDIA H100 it rendered monkey and spheres1–5 11–16% faster than
    /// leaf 4 (and did the least traversal work per ray of 1–16 in every seed scene;
    /// docs/results/sweep-h100), and `strahl accuracy` renders cube, Duck and spheres1 14–18%
    /// faster (2CylinderEngine the same). Empty-space cuts at 0.3: see `empty_cut`; packed
    /// nodes: see `node_layout`.
    fn default() -> Self {
        BihParams { max_depth: 32, leaf_size: 2, object_leaf_size: 16, split: Split::Sah, instances: Instances::Keep, empty_cut: 0.3, empty_cut_price: CutPrice::Auto, sah_leaf_size: 0, triangle_layout: RecordLayout::Padded, node_layout: NodeLayout::Packed }
    }
}

/// What an empty-space cut must spare to be made ([`BihParams::empty_cut_price`],
/// `--bih-empty-cut-price auto|K`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CutPrice {
    /// [`CutPrice::AUTO_PRICE`] in a tree over at least [`CutPrice::AUTO_FROM`] primitives, 0
    /// (every cut) in smaller ones: the default.
    Auto,
    /// This price in every tree.
    Fixed(f32),
}

impl CutPrice {
    /// The smallest tree `Auto` prices. The H100 measured the price's gain between 20k triangles
    /// (spheres5: slower priced) and 100k (the room with 100k random triangles: faster).
    pub const AUTO_FROM: usize = 65_536;
    /// The price `Auto` sets in large trees.
    pub const AUTO_PRICE: f32 = 2.0;

    /// The price a tree over `primitives` primitives pays.
    pub fn for_tree(self, primitives: usize) -> f32 {
        match self {
            CutPrice::Auto if primitives >= Self::AUTO_FROM => Self::AUTO_PRICE,
            CutPrice::Auto => 0.0,
            CutPrice::Fixed(k) => k,
        }
    }
}

impl std::fmt::Display for CutPrice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CutPrice::Auto => f.write_str("auto"),
            CutPrice::Fixed(k) => write!(f, "{k}"),
        }
    }
}

impl std::str::FromStr for CutPrice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "auto" {
            return Ok(CutPrice::Auto);
        }
        s.parse().map(CutPrice::Fixed).map_err(|_| format!("{s:?} is neither `auto` nor a number"))
    }
}

/// "auto" or the number, as the command line takes it.
impl serde::Serialize for CutPrice {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            CutPrice::Auto => s.serialize_str("auto"),
            CutPrice::Fixed(k) => s.serialize_f32(*k),
        }
    }
}

/// How the GPU's copy of the triangle corners is laid out (`--triangle-layout`). Traversal, hits
/// and images are the same for both (the same words); only the memory a ray touches differs.
/// `BihParams::default()` pads the corners: on the NVIDIA H200 packed corners traced slower (the
/// 1M-triangle room's batches 0.9–5.3% slower, docs/results/h200-packed-nodes), though they
/// shrink its corners from 45.8 MiB to 34.3 (docs/results/room-1m-work-lavapipe).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum RecordLayout {
    /// `layout::TrianglePositions`: every corner padded to 16 bytes, 48 per triangle.
    #[default]
    Padded,
    /// `layout::PackedCorners`: nine floats, 36 bytes per triangle, 4-byte aligned.
    Packed,
}

impl RecordLayout {
    /// Bytes of one triangle's corners in this layout.
    pub fn corner_size(self) -> usize {
        match self {
            RecordLayout::Padded => std::mem::size_of::<crate::layout::TrianglePositions>(),
            RecordLayout::Packed => std::mem::size_of::<crate::layout::PackedCorners>(),
        }
    }
}

/// How the BIH nodes are stored for the GPU's storage buffer (`--node-layout`). Traversal
/// enters the same leaves in the same order with each, so hits and images are the same; only
/// the memory a ray touches, and how many dependent fetches it waits on, differ.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum NodeLayout {
    /// `layout::BihNode`: 16 bytes, one aligned load.
    Padded,
    /// `layout::PackedBihNode`: 12 bytes read as three words (the default; see
    /// `BihParams::node_layout`).
    #[default]
    Packed,
    /// `layout::WideBihNode`: two levels of the tree in one 48-byte record, so a ray's chain of
    /// dependent node fetches is half as long ([`wide`]); slower on the NVIDIA H200 all the same
    /// (see `BihParams::node_layout`).
    Wide,
}

impl NodeLayout {
    /// Bytes of one record in this layout (a wide record holds up to three binary nodes).
    pub fn node_size(self) -> usize {
        match self {
            NodeLayout::Padded => std::mem::size_of::<BihNode>(),
            NodeLayout::Packed => std::mem::size_of::<crate::layout::PackedBihNode>(),
            NodeLayout::Wide => std::mem::size_of::<crate::layout::WideBihNode>(),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            NodeLayout::Padded => "padded",
            NodeLayout::Packed => "packed",
            NodeLayout::Wide => "wide",
        }
    }
}

/// How the builder chooses a node's split (`--bih-split`). Both build the same kind of tree, so
/// traversal, node layout and every shader are the same; only the tree's quality differs.
///
/// The SAH is the default: its trees do 8–48% less traversal work per ray than the global
/// heuristic's on the seed scenes and sample models (exact counts, docs/results/split-lavapipe)
/// for a build that stays in milliseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// The middle of the candidate box, on one grid over the whole scene (W&K 2006 section 2,
    /// the seed's heuristic): one partition per node, the fastest build.
    Global,
    /// The binned surface area heuristic (Goldsmith & Salmon 1987; MacDonald & Booth 1990;
    /// binning after Wald 2007) over the region a BIH node really covers: the node's box
    /// clipped only on its ancestors' split axes. Costs one binning pass per node.
    #[default]
    Sah,
}

/// How the hierarchy treats instances (`--bih-instances`).
///
/// The seed's two levels (a BIH over objects whose leaves hold instances, each with a BIH over
/// its mesh's faces) store a mesh once however often it is placed and let an embedder move
/// instances. Flattening copies every instance's triangles into world space and builds one face
/// BIH over all of them. For a BIH that is worse wherever a few large triangles share the scene
/// with many small ones (a room around objects, every seed scene): a BIH puts each triangle in
/// exactly one child, so a wall's triangle stretches the child planes of every node above it.
/// Measured on lavapipe (exact counts, `strahl bench --sweep split --quick`): flattening raises
/// the traversal work per ray from 26.5 to 57.0 on spheres5, 22.2 to 36.7 on monkey and 14.9 to
/// 31.7 on cube. So the two levels are the default and flattening is a choice.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Instances {
    /// Two levels, as the seed built them (what `Renderer::set_instance_transforms` needs).
    #[default]
    Keep,
    /// One face BIH over every instance's triangles in world space.
    Flatten,
}

impl Instances {
    pub const ALL: [Instances; 2] = [Instances::Keep, Instances::Flatten];

    pub fn name(self) -> &'static str {
        match self {
            Instances::Keep => "keep",
            Instances::Flatten => "flatten",
        }
    }
}

impl Split {
    pub const ALL: [Split; 2] = [Split::Global, Split::Sah];

    pub fn name(self) -> &'static str {
        match self {
            Split::Global => "global",
            Split::Sah => "sah",
        }
    }
}

impl BihNode {
    /// An inner node splitting on `axis` whose children are `left_child` and `left_child + 1`.
    ///
    /// `left_max` bounds the left child from above, `right_min` the right child from below
    /// (W&K 2006 section 2: the two planes may overlap or leave a gap between them).
    pub fn inner(axis: u32, left_child: u32, left_max: f32, right_min: f32) -> BihNode {
        assert!(axis < LEAF, "BIH split axis {axis} out of range");
        assert!(left_child <= MAX_PAYLOAD, "BIH child index {left_child} does not fit 30 bits");
        BihNode { header: (left_child << 2) | axis, left_max, right_min, _pad: 0 }
    }

    /// A leaf holding primitives `first .. first + count` (positions in BIH order).
    ///
    /// The first index is stored as the bit pattern of `left_max` so a leaf is no larger than an
    /// inner node; `right_min` is unused and kept at 0 so equal trees are equal byte for byte.
    pub fn leaf(first: u32, count: u32) -> BihNode {
        assert!(count <= MAX_PAYLOAD, "BIH leaf size {count} does not fit 30 bits");
        BihNode { header: (count << 2) | LEAF, left_max: f32::from_bits(first), right_min: 0.0, _pad: 0 }
    }

    pub fn is_leaf(&self) -> bool {
        self.header & 3 == LEAF
    }

    /// The split axis (0, 1, 2) of an inner node; [`LEAF`] for a leaf.
    pub fn axis(&self) -> u32 {
        self.header & 3
    }

    /// Index of an inner node's left child; the right child is the next node.
    pub fn left_child(&self) -> u32 {
        debug_assert!(!self.is_leaf(), "left_child of a BIH leaf");
        self.header >> 2
    }

    /// Index of an inner node's right child (always `left_child() + 1`).
    pub fn right_child(&self) -> u32 {
        self.left_child() + 1
    }

    /// Position (in BIH order) of a leaf's first primitive.
    pub fn first_primitive(&self) -> u32 {
        debug_assert!(self.is_leaf(), "first_primitive of a BIH inner node");
        self.left_max.to_bits()
    }

    /// Number of primitives in a leaf.
    pub fn primitive_count(&self) -> u32 {
        debug_assert!(self.is_leaf(), "primitive_count of a BIH inner node");
        self.header >> 2
    }

    /// This node with `delta` added to its child index if it is an inner node.
    pub(crate) fn offset_children(self, delta: u32) -> BihNode {
        if self.is_leaf() {
            self
        } else {
            let child = self.left_child().checked_add(delta).filter(|&c| c <= MAX_PAYLOAD);
            let child = child.expect("relocated BIH child index does not fit 30 bits");
            BihNode::inner(self.axis(), child, self.left_max, self.right_min)
        }
    }
}

/// Summary of a built tree.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BihStats {
    pub nodes: u32,
    pub leaves: u32,
    pub empty_leaves: u32,
    /// Inner nodes above the deepest leaf (0 when the root is a leaf).
    pub depth: u32,
    pub largest_leaf: u32,
    pub build_seconds: f64,
}

/// A built BIH over some primitives.
#[derive(Clone, Debug)]
pub struct Bih {
    /// The nodes; `nodes[0]` is the root.
    pub nodes: Vec<BihNode>,
    /// `order[i]` is the original index of the primitive stored at position `i`. Primitives are
    /// reordered so that every leaf is one contiguous run of positions.
    pub order: Vec<u32>,
    /// Union of all primitive boxes: the box traversal clips the ray to before the root.
    pub bounds: Aabb,
    pub stats: BihStats,
}

impl Bih {
    /// The nodes with `base` added to every inner node's child index, for placing this tree at
    /// `base` in a node buffer shared by several trees. Leaves are unchanged: their primitive
    /// positions are relative to the tree's own primitive run, which the caller offsets.
    pub fn relocated_nodes(&self, base: u32) -> Vec<BihNode> {
        self.nodes.iter().map(|n| n.offset_children(base)).collect()
    }

    /// Size of the node array in bytes (16 per node: 12 of content, padded).
    pub fn bytes(&self) -> usize {
        self.nodes.len() * std::mem::size_of::<BihNode>()
    }

    /// The tree's surface-area cost with one unit per node visited and per primitive tested:
    /// the expected traversal work of a ray through the root box, the rays uniformly distributed
    /// over the lines that meet it (the SAH's model, which ignores that traversal stops at the
    /// closest hit). Comparable between trees over the same primitives, e.g. the two [`Split`]s.
    pub fn expected_work(&self) -> f64 {
        build::expected_work(&self.nodes, self.bounds)
    }
}
