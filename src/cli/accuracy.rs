//! `strahl accuracy SCENE --out DIR [--quick] [--repeats N]`: a converged reference, then one sweep per knob,
//! each render's GPU time and error (see `strahl::accuracy`); writes CSV, Markdown and a log–log
//! plot of error against time.

use std::path::PathBuf;

use strahl::accuracy::{self, AccuracyOptions};
use strahl::gpu::{Context, ContextOptions};
use strahl::scene::Scene;
use strahl::Error;

#[derive(clap::Args)]
pub struct AccuracyArgs {
    /// The scene (.toml, .gltf, .glb).
    scene: PathBuf,
    /// Directory for accuracy.csv, accuracy.md and accuracy.png.
    #[arg(long)]
    out: PathBuf,
    /// A small preset that finishes in a few minutes on lavapipe (96×72, reference 256 spp, sweeps to 32 spp).
    #[arg(long)]
    quick: bool,
    /// Image size (defaults: 96×72 quick, 640×480 full).
    #[arg(long)]
    width: Option<u32>,
    #[arg(long)]
    height: Option<u32>,
    /// Samples per pixel of the reference (defaults: 256 quick, 8192 full).
    #[arg(long)]
    reference_spp: Option<u32>,
    /// Independent renders per row (seeds 1, 2, …), averaged: errors of single renders at a few
    /// spp swing with their brightest outliers (default 1).
    #[arg(long)]
    repeats: Option<u32>,
    /// Vulkan device index (see `strahl info`).
    #[arg(long)]
    device: Option<usize>,
    /// The scene's N-th camera.
    #[arg(long)]
    camera: Option<usize>,
}

pub fn run(a: AccuracyArgs) -> Result<(), Error> {
    let scene = Scene::load(&a.scene)?;
    let camera = scene.camera(a.camera)?;
    let mut o = if a.quick { AccuracyOptions::quick() } else { AccuracyOptions::full() };
    if let Some(w) = a.width {
        o.width = w;
    }
    if let Some(h) = a.height {
        o.height = h;
    }
    if let Some(s) = a.reference_spp {
        o.reference_spp = s;
    }
    if let Some(r) = a.repeats {
        o.repeats = r;
    }
    if o.width == 0 || o.height == 0 || o.reference_spp == 0 || o.repeats == 0 {
        return Err(Error::Invalid("width, height, reference spp and repeats must be at least 1".into()));
    }
    let ctx = Context::new(&ContextOptions { device_index: a.device, validation: false })?;
    let name = a.scene.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let bar = indicatif::ProgressBar::new(1);
    bar.set_style(indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} renders, {elapsed} (eta {eta}) {msg}").unwrap());
    let report = accuracy::run(&ctx, &scene, &name, camera, &o, |done, total, what| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
        bar.set_message(what.to_string());
    })?;
    bar.finish_and_clear();
    let command = super::command_line();
    let written = report.write(&a.out, &command)?;
    let files: Vec<String> = written.iter().map(|p| p.display().to_string()).collect();
    eprintln!("{}: {} renders on {}; wrote {}", name, report.rows.len() + 1, report.provenance.device, files.join(", "));
    Ok(())
}
