//! Ray assignment (issue 3; the seed's research question): which invocation traces which pixel.
//!
//! `Tiles` is the default 2D tiling. Every other strategy is the seed's scheme: at the end of each
//! frame the render kernel writes a key per path (glsl/assign.glsl documents each key and its
//! source), a GPU radix sort orders the (key, pixel) pairs, and the next frame's invocation `i`
//! traces the pixel in sorted position `i`. Each pixel keeps its own random stream, so every
//! strategy renders the same image as `Tiles`; only the order of work changes.

use crate::layout::assign;

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Assign {
    /// Workgroups take 2D pixel tiles (no reassignment).
    #[default]
    Tiles,
    /// The seed: sort by the number of bounces the path made.
    Bounce,
    /// The seed: sort by the path the first ray took down the BIH.
    Bitpath,
    /// Garanzha & Loop 2010: Morton code of the quantised first hit and bounce direction.
    Morton,
    /// Meister et al. 2020: the estimated termination point (where the path ended).
    Terminate,
    /// The first hit's material (the shading path).
    Material,
    /// Compaction only: live paths first (a one-bit key).
    Compact,
}

impl Assign {
    pub const ALL: [Assign; 7] = [Assign::Tiles, Assign::Bounce, Assign::Bitpath, Assign::Morton, Assign::Terminate, Assign::Material, Assign::Compact];

    /// The value of the `ASSIGN` specialization constant.
    pub fn spec_value(self) -> u32 {
        match self {
            Assign::Tiles => assign::TILES,
            Assign::Bounce => assign::BOUNCE,
            Assign::Bitpath => assign::BITPATH,
            Assign::Morton => assign::MORTON,
            Assign::Terminate => assign::TERMINATE,
            Assign::Material => assign::MATERIAL,
            Assign::Compact => assign::COMPACT,
        }
    }

    /// Key bits the sort must order (fewer bits, fewer radix passes).
    pub fn key_bits(self) -> u32 {
        match self {
            Assign::Tiles => 0,
            Assign::Bounce => 8,
            Assign::Compact => 1,
            Assign::Terminate => 30,
            _ => 32,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Assign::Tiles => "tiles",
            Assign::Bounce => "bounce",
            Assign::Bitpath => "bitpath",
            Assign::Morton => "morton",
            Assign::Terminate => "terminate",
            Assign::Material => "material",
            Assign::Compact => "compact",
        }
    }
}

/// The pixels of a `width` × `height` image in the order 2D tiles visit them: the first
/// frame's permutation, so that frame 0 of every strategy runs as `Tiles` does.
pub fn tile_order(width: u32, height: u32, tile: (u32, u32)) -> Vec<u32> {
    let mut order = Vec::with_capacity((width * height) as usize);
    for ty in (0..height).step_by(tile.1 as usize) {
        for tx in (0..width).step_by(tile.0 as usize) {
            for y in ty..(ty + tile.1).min(height) {
                for x in tx..(tx + tile.0).min(width) {
                    order.push(y * width + x);
                }
            }
        }
    }
    order
}
