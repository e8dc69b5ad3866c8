//! `strahl bench --effects`: what simulating only the effects a scene calls for saves (issue 5).
//!
//! For each scene, GPU ms/frame of the über-kernel (`EffectMode::All`, every effect compiled in)
//! against the scene's specialised kernel (`EffectMode::Auto`, the default), on one renderer,
//! after a warm-up of both, alternating which goes first in each repeat so a drift in machine
//! load favours neither; medians of the repeats. Both kernels render the same image
//! (tests/effects.rs), and the ray counts of both are reported, since bounce rule 2
//! (docs/effects.md) lets the specialised kernel skip rays that cannot add radiance.

use std::path::{Path, PathBuf};

use glam::Vec3;
use serde::Serialize;

use super::{median, Measurement, Provenance};
use crate::bih::BihParams;
use crate::error::{Error, Result};
use crate::gpu::Context;
use crate::render::{Accel, Renderer, SceneData};
use crate::scene::effects::EffectMode;
use crate::scene::{PunctualLight, Scene};

/// One scene to measure: its name in the table, and the scene.
pub struct EffectsScene {
    pub name: String,
    pub scene: Scene,
}

/// The seed scenes, a variant of `base` lit by a point light instead of its ceiling panel (no
/// seed scene has punctual lights, which bounce rule 2 is about), and the models found among
/// `models` (paths relative to it; missing ones are skipped).
pub fn default_scenes(scene_dir: &Path, models_dir: &Path) -> Result<Vec<EffectsScene>> {
    let mut scenes = Vec::new();
    for name in super::SEED_SCENES {
        scenes.push(EffectsScene { name: name.into(), scene: Scene::load(&scene_dir.join(format!("{name}.toml")))? });
    }
    let mut point = Scene::load(&scene_dir.join("base.toml"))?;
    for m in &mut point.materials {
        m.emission = Vec3::ZERO;
    }
    point.lights.push(PunctualLight::Point { position: Vec3::new(0.0, 2.5, -0.5), intensity: Vec3::new(6.0, 5.5, 4.5) });
    scenes.push(EffectsScene { name: "base, point light instead of the panel".into(), scene: point });
    for m in ["Duck/glTF-Binary/Duck.glb", "2CylinderEngine/glTF-Binary/2CylinderEngine.glb", "EmissiveStrengthTest/glTF-Binary/EmissiveStrengthTest.glb", "BoxTextured/glTF-Binary/BoxTextured.glb"] {
        let path = models_dir.join(m);
        if path.exists() {
            let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            scenes.push(EffectsScene { name, scene: Scene::load(&path)? });
        }
    }
    Ok(scenes)
}

/// Scenes from files (`.toml`, `.gltf`, `.glb`), named by their file stem.
pub fn scenes_from_files(paths: &[PathBuf]) -> Result<Vec<EffectsScene>> {
    paths.iter().map(|p| Ok(EffectsScene { name: p.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(), scene: Scene::load(p)? })).collect()
}

#[derive(Clone, Debug, Serialize)]
pub struct EffectsRow {
    pub scene: String,
    pub triangles: u64,
    /// The scene's effect set, as `Effects::names` spells it.
    pub effects: Vec<String>,
    /// Median GPU ms/frame of each kernel, and every repeat.
    pub uber_ms_per_frame: f64,
    pub specialised_ms_per_frame: f64,
    pub uber_repeats_ms: Vec<f64>,
    pub specialised_repeats_ms: Vec<f64>,
    /// (über − specialised) / über.
    pub gain: f64,
    /// Rays per render (camera + bounce + shadow): the specialised kernel may cast fewer.
    pub uber_rays: u64,
    pub specialised_rays: u64,
    /// Pipeline-creation seconds of each kernel (compiling, the first time).
    pub uber_pipeline_seconds: f64,
    pub specialised_pipeline_seconds: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct EffectsReport {
    #[serde(flatten)]
    pub provenance: Provenance,
    pub options: Measurement,
    pub rows: Vec<EffectsRow>,
}

/// Measures every scene; `progress(done, total, name)` before each.
pub fn run(ctx: &Context, options: &Measurement, scenes: &[EffectsScene], mut progress: impl FnMut(usize, usize, &str)) -> Result<EffectsReport> {
    options.check()?;
    let mut rows = Vec::new();
    for (i, s) in scenes.iter().enumerate() {
        progress(i, scenes.len(), &s.name);
        let camera = s.scene.camera(None)?;
        let data = SceneData::build(&s.scene, &BihParams::default())?;
        let mut r = Renderer::new(ctx, data)?;
        let effects = r.scene_effects().names().iter().map(|n| n.to_string()).collect();
        let settings = options.render_settings(camera, Accel::Bih);
        // Warm-up (and pipeline creation) of both kernels, timed apart from the frames.
        let mut pipeline_seconds = [0.0; 2];
        for (k, mode) in [EffectMode::All, EffectMode::Auto].into_iter().enumerate() {
            r.set_effect_mode(mode);
            let before = r.pipeline_seconds();
            super::warm_up(&mut r, &settings, options.warmup_frames.max(1))?;
            pipeline_seconds[k] = r.pipeline_seconds() - before;
        }
        let mut ms = [Vec::new(), Vec::new()];
        let mut rays = [0u64; 2];
        for rep in 0..options.repeats {
            let order = if rep % 2 == 0 { [0, 1] } else { [1, 0] };
            for k in order {
                r.set_effect_mode(if k == 0 { EffectMode::All } else { EffectMode::Auto });
                let (_, stats) = r.render(&settings, |_| {})?;
                let seconds = stats.gpu_seconds.unwrap_or(stats.seconds);
                ms[k].push(seconds * 1e3 / options.frames as f64);
                rays[k] = stats.rays.total();
            }
        }
        let (uber, specialised) = (median(&ms[0]), median(&ms[1]));
        rows.push(EffectsRow {
            scene: s.name.clone(),
            triangles: s.scene.stats().triangles,
            effects,
            uber_ms_per_frame: uber,
            specialised_ms_per_frame: specialised,
            uber_repeats_ms: ms[0].clone(),
            specialised_repeats_ms: ms[1].clone(),
            gain: (uber - specialised) / uber,
            uber_rays: rays[0],
            specialised_rays: rays[1],
            uber_pipeline_seconds: pipeline_seconds[0],
            specialised_pipeline_seconds: pipeline_seconds[1],
        });
    }
    progress(scenes.len(), scenes.len(), "done");
    Ok(EffectsReport { provenance: Provenance::of(ctx), options: *options, rows })
}

impl EffectsReport {
    pub fn markdown(&self, command: &str) -> String {
        let o = &self.options;
        let mut s = format!(
            "# strahl bench --effects: specialised vs über-kernel\n\n{}\n\n\
             {}×{}, {} frames per render, {} bounces, accel bih; median GPU ms/frame of {} repeats per kernel, \
             alternating which runs first, after {} warm-up frames of each. Gain = (über − specialised) / über.\n\n\
             Reproduce: `{command}`\n\n\
             | scene | triangles | effects | über ms/frame | specialised ms/frame | gain | über rays | specialised rays | compile über / specialised (s) |\n\
             |---|---|---|---|---|---|---|---|---|\n",
            self.provenance.line(), o.width, o.height, o.frames, o.bounces, o.repeats, o.warmup_frames
        );
        for r in &self.rows {
            s += &format!(
                "| {} | {} | {} | {:.3} | {:.3} | {:+.1}% | {} | {} | {:.2} / {:.2} |\n",
                r.scene, r.triangles, r.effects.join(" "), r.uber_ms_per_frame, r.specialised_ms_per_frame, 100.0 * r.gain,
                r.uber_rays, r.specialised_rays, r.uber_pipeline_seconds, r.specialised_pipeline_seconds
            );
        }
        s
    }

    pub fn csv(&self) -> String {
        let mut s = String::from("scene,triangles,effects,uber_ms_per_frame,specialised_ms_per_frame,gain,uber_rays,specialised_rays\n");
        for r in &self.rows {
            s += &format!("\"{}\",{},\"{}\",{:.6},{:.6},{:.6},{},{}\n", r.scene, r.triangles, r.effects.join(" "), r.uber_ms_per_frame, r.specialised_ms_per_frame, r.gain, r.uber_rays, r.specialised_rays);
        }
        s
    }

    /// Writes `effects.json`, `effects.csv` and `effects.md` into `dir`, each atomically.
    pub fn write(&self, dir: &Path, command: &str) -> Result<Vec<PathBuf>> {
        let json = serde_json::to_string_pretty(&serde_json::json!({ "command": command, "report": self })).map_err(|e| Error::Invalid(e.to_string()))?;
        super::write_text_files(dir, vec![("effects.json", json), ("effects.csv", self.csv()), ("effects.md", self.markdown(command))])
    }
}
