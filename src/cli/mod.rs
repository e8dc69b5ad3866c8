//! The `strahl` command line: argument parsing, and one module per command.
//!
//! Every command returns `strahl::Error`; `main` prints it as one line and exits non-zero.

mod bench;
mod info;
mod options;
mod plot;
mod profile;
mod render;
mod selftest;
mod accuracy;
#[cfg(feature = "viewer")]
mod view;

use clap::{Parser, Subcommand};
use strahl::bih::{BihParams, CutPrice, Instances, NodeLayout, RecordLayout, Split};

#[derive(Parser)]
#[command(name = "strahl", version, about = "A Vulkan compute path tracer over a bounding interval hierarchy")]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// BIH build parameters, shared by every command that builds one.
#[derive(clap::Args, Clone, Debug)]
pub struct BihArgs {
    /// BIH max depth (the traversal stack size, a specialization constant).
    #[arg(long = "bih-depth", default_value_t = BihParams::default().max_depth)]
    pub depth: u32,
    /// Largest number of triangles a face-BIH leaf holds above the max depth.
    #[arg(long = "leaf-size", default_value_t = BihParams::default().leaf_size)]
    pub leaf_size: u32,
    /// Largest number of instances an object-BIH leaf holds (scanned in turn by each ray).
    #[arg(long = "object-leaf-size", default_value_t = BihParams::default().object_leaf_size)]
    pub object_leaf_size: u32,
    /// Where BIH nodes split: `sah` (the binned surface area heuristic) or `global` (the middle
    /// of the candidate box, Wächter & Keller 2006, the seed's).
    #[arg(long = "bih-split", value_enum, default_value_t = BihParams::default().split)]
    pub split: Split,
    /// Whether instances keep the seed's two levels (`keep`) or are copied into world space under
    /// one face BIH (`flatten`; slower on every seed scene: see the README).
    #[arg(long = "bih-instances", value_enum, default_value_t = BihParams::default().instances)]
    pub instances: Instances,
    /// With the SAH split: clip off a slab of a node's region that its primitives leave empty
    /// when it exceeds this fraction of the region's extent on its axis (in (0, 1]; 1: never).
    #[arg(long = "bih-empty-cut", default_value_t = BihParams::default().empty_cut)]
    pub empty_cut: f32,
    /// With --bih-empty-cut: cut only where the triangle tests a cut spares exceed K node visits
    /// (0: every cut over the fraction); `auto`: 2 in trees of at least 65536 triangles, 0 below.
    #[arg(long = "bih-empty-cut-price", value_name = "auto|K", default_value_t = BihParams::default().empty_cut_price)]
    pub empty_cut_price: CutPrice,
    /// With the SAH: nodes of up to this many primitives become leaves where splitting them does
    /// not pay (0: split every node down to the leaf size).
    #[arg(long = "bih-sah-leaf-size", default_value_t = BihParams::default().sah_leaf_size)]
    pub sah_leaf_size: u32,
    /// The GPU's triangle corners: `padded` (48 bytes per triangle, aligned 16-byte loads) or
    /// `packed` (36 bytes): the same hits and images, less memory.
    #[arg(long = "triangle-layout", value_enum, default_value_t = BihParams::default().triangle_layout)]
    pub triangle_layout: RecordLayout,
    /// The GPU's BIH nodes: `packed` (12 bytes, the default: faster on the H200), `padded`
    /// (16 bytes, one aligned load) or `wide` (two levels of the tree per 48-byte record: half
    /// the dependent fetches, yet 20–56% slower on the H200): the same hits and images.
    #[arg(long = "node-layout", value_enum, default_value_t = BihParams::default().node_layout)]
    pub node_layout: NodeLayout,
}

impl BihArgs {
    pub fn params(&self) -> BihParams {
        BihParams { max_depth: self.depth, leaf_size: self.leaf_size, object_leaf_size: self.object_leaf_size, split: self.split, instances: self.instances, empty_cut: self.empty_cut, empty_cut_price: self.empty_cut_price, sah_leaf_size: self.sah_leaf_size, triangle_layout: self.triangle_layout, node_layout: self.node_layout }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene (.toml, .gltf, .glb) to a PNG or EXR file.
    Render(render::RenderArgs),
    /// List Vulkan devices and their limits; with a scene, print its statistics and BIH build.
    Info(info::InfoArgs),
    /// Open a window onto a live progressive render of a scene (the `viewer` feature).
    #[cfg(feature = "viewer")]
    View(view::ViewArgs),
    /// The seed's benchmark table (seconds for 200 frames per scene and setup), or with
    /// --trace, trace-only throughput in Mrays/s.
    Bench(bench::BenchArgs),
    /// The hard-case suite (numerical robustness, HARD_CASES.md 1-24) on the CPU and this GPU.
    Selftest(selftest::SelftestArgs),
    /// Accuracy versus time: a reference, then a sweep per knob (CSV, Markdown, log-log plot).
    Accuracy(accuracy::AccuracyArgs),
    /// One render with every pass timed and counted: a Chrome/Perfetto trace and a summary.
    Profile(profile::ProfileArgs),
    /// Draw a report folder's charts again from its bench.json, sweep.json or accuracy.csv.
    Plot(plot::PlotArgs),
}

pub fn run(cli: Cli) -> Result<(), strahl::Error> {
    match cli.command {
        Command::Render(args) => render::run(args),
        Command::Info(args) => info::run(args),
        #[cfg(feature = "viewer")]
        Command::View(args) => view::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Selftest(args) => selftest::run(args),
        Command::Accuracy(args) => accuracy::run(args),
        Command::Profile(args) => profile::run(args),
        Command::Plot(args) => plot::run(args),
    }
}

/// This invocation as a command line (`strahl ARGS…`): the "Reproduce:" line of every report.
fn command_line() -> String {
    format!("strahl {}", std::env::args().skip(1).collect::<Vec<_>>().join(" "))
}
