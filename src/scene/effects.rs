//! Which light-transport effects a scene contains, so the renderer compiles only those.
//!
//! The analysis reads the flattened [`SceneData`] — exactly the arrays the kernels read — rather
//! than the [`Scene`](super::Scene): whatever the GPU can meet is what decides which code it
//! needs, so the two can't disagree (a mesh no instance places, for instance, has triangles in
//! the arrays and counts here, which is conservative and therefore safe).
//!
//! Every flag is an over-approximation: a flag that is on for an effect the scene turns out not
//! to use only costs speed, never correctness. Each becomes a specialization constant
//! (`crate::layout::spec::HAS_*`); `docs/effects.md` lists them with the rules derived from them.

use std::fmt;

use glam::Vec3;

use crate::layout::{light, limits, material, spec};
use crate::render::SceneData;

/// Which effects to compile into the render pipeline.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, clap::ValueEnum)]
pub enum EffectMode {
    /// Only what the scene contains (the default).
    #[default]
    Auto,
    /// Everything: the über-kernel, the baseline the specialised pipelines are measured against.
    All,
}

impl EffectMode {
    pub fn name(self) -> &'static str {
        match self {
            EffectMode::Auto => "auto",
            EffectMode::All => "all",
        }
    }
}

/// The effect set of a scene. `Effects::all()` is the über-kernel; `Default` is the same, so a
/// hand-made renderer configuration is correct before it is fast.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Effects {
    /// Some triangle has a diffuse material (emitters are diffuse too).
    pub diffuse: bool,
    /// Some triangle has a mirror material.
    pub mirror: bool,
    /// Some triangle has a dielectric (glass) material.
    pub dielectric: bool,
    /// Some triangle's material has a base-colour texture.
    pub textured: bool,
    /// Some vertex carries a normal (smooth shading); without any, the geometric normal shades.
    pub smooth_normals: bool,
    /// Some triangle's material emits (area lights).
    pub area_lights: bool,
    pub point_lights: bool,
    pub directional_lights: bool,
    /// The environment is not black: rays that escape the scene gain radiance.
    pub environment: bool,
    /// At most one light to choose from, so next-event estimation needs no light selection.
    pub single_light: bool,
    /// Not an effect: the test probe `spec::PROBE_DIELECTRIC` (a path reaching the dielectric
    /// code returns NaN, which `RenderStats::non_finite_samples` counts). Always off unless a
    /// test turns it on.
    pub probe_dielectric: bool,
}

impl Default for Effects {
    fn default() -> Self {
        Effects::all()
    }
}

impl Effects {
    /// Every effect on, light selection on: the über-kernel.
    pub const fn all() -> Effects {
        Effects {
            diffuse: true,
            mirror: true,
            dielectric: true,
            textured: true,
            smooth_normals: true,
            area_lights: true,
            point_lights: true,
            directional_lights: true,
            environment: true,
            single_light: false,
            probe_dielectric: false,
        }
    }

    /// The effects of a flattened scene.
    pub fn of(data: &SceneData) -> Effects {
        let mut e = Effects {
            diffuse: false,
            mirror: false,
            dielectric: false,
            textured: false,
            smooth_normals: data.vertices.iter().any(|v| Vec3::from(v.normal) != Vec3::ZERO),
            area_lights: false,
            point_lights: data.lights.iter().any(|l| l.kind == light::POINT),
            directional_lights: data.lights.iter().any(|l| l.kind == light::DIRECTIONAL),
            environment: data.environment != Vec3::ZERO,
            single_light: data.lights.len() <= 1,
            probe_dielectric: false,
        };
        // Only materials some triangle uses matter: an unused glass material costs nothing.
        let mut used = vec![false; data.materials.len()];
        for t in &data.triangles {
            if let Some(u) = used.get_mut(t.material as usize) {
                *u = true;
            }
        }
        for (m, _) in data.materials.iter().zip(&used).filter(|(_, &u)| u) {
            match m.kind {
                material::DIFFUSE => e.diffuse = true,
                material::MIRROR => e.mirror = true,
                material::DIELECTRIC => e.dielectric = true,
                // SceneData writes only the three kinds; anything else keeps the über-kernel's code.
                _ => (e.diffuse, e.mirror, e.dielectric) = (true, true, true),
            }
            e.textured |= m.base_color_texture != limits::NONE;
            e.area_lights |= Vec3::from(m.emission) != Vec3::ZERO;
        }
        // Triangle lights come from emissive triangles, so `area_lights` already covers them;
        // this keeps the flags a superset of the light list even for hand-built data.
        e.area_lights |= data.lights.iter().any(|l| l.kind == light::TRIANGLE);
        e
    }

    /// The effects `mode` asks for in a scene whose own effects are `self`.
    pub fn for_mode(self, mode: EffectMode) -> Effects {
        match mode {
            EffectMode::Auto => self,
            EffectMode::All => Effects::all(),
        }
    }

    /// Any emitter next-event estimation could sample.
    pub fn has_lights(&self) -> bool {
        self.area_lights || self.point_lights || self.directional_lights
    }

    /// Next-event estimation runs: it is done at diffuse vertices, towards lights.
    pub fn nee(&self) -> bool {
        self.diffuse && self.has_lights()
    }

    /// Some path can meet a mirror or glass: only then do caustics and long specular chains exist.
    pub fn specular_chain(&self) -> bool {
        self.mirror || self.dielectric
    }

    /// A ray that hits a surface or escapes can pick up radiance by itself (without NEE).
    pub fn can_hit_emitter(&self) -> bool {
        self.area_lights || self.environment
    }

    /// Some path can carry radiance at all (rule 1 of docs/effects.md; false: the image is black).
    pub fn can_gain_radiance(&self) -> bool {
        self.can_hit_emitter() || self.nee()
    }

    /// Continuation rays a path with `bounces` reflections really needs to cast past its camera
    /// ray (rules 1 and 2 of docs/effects.md; the über-kernel casts up to `bounces`).
    pub fn useful_bounce_rays(&self, bounces: u32) -> u32 {
        if !self.can_gain_radiance() {
            0
        } else if self.can_hit_emitter() {
            bounces
        } else {
            bounces.saturating_sub(1)
        }
    }

    /// `(constant id, value)` pairs for the render pipeline.
    pub fn specialization(&self) -> Vec<(u32, u32)> {
        vec![
            (spec::HAS_DIFFUSE, self.diffuse as u32),
            (spec::HAS_MIRROR, self.mirror as u32),
            (spec::HAS_DIELECTRIC, self.dielectric as u32),
            (spec::HAS_TEXTURES, self.textured as u32),
            (spec::HAS_SMOOTH_NORMALS, self.smooth_normals as u32),
            (spec::HAS_AREA_LIGHTS, self.area_lights as u32),
            (spec::HAS_POINT_LIGHTS, self.point_lights as u32),
            (spec::HAS_DIRECTIONAL_LIGHTS, self.directional_lights as u32),
            (spec::HAS_ENVIRONMENT, self.environment as u32),
            (spec::SINGLE_LIGHT, self.single_light as u32),
            (spec::PROBE_DIELECTRIC, self.probe_dielectric as u32),
        ]
    }

    /// The names of the effects that are on, e.g. `diffuse mirror area-lights` (for logs, labels).
    pub fn names(&self) -> Vec<&'static str> {
        let flags = [
            (self.diffuse, "diffuse"),
            (self.mirror, "mirror"),
            (self.dielectric, "dielectric"),
            (self.textured, "textured"),
            (self.smooth_normals, "smooth-normals"),
            (self.area_lights, "area-lights"),
            (self.point_lights, "point-lights"),
            (self.directional_lights, "directional-lights"),
            (self.environment, "environment"),
            (self.single_light, "single-light"),
        ];
        flags.iter().filter(|f| f.0).map(|f| f.1).collect()
    }
}

impl fmt::Display for Effects {
    /// The block `strahl info SCENE` prints.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let yes = |b: bool| if b { "yes" } else { "no" };
        let kinds = |list: &[(bool, &'static str)]| {
            let on: Vec<&str> = list.iter().filter(|k| k.0).map(|k| k.1).collect();
            if on.is_empty() { "none".to_string() } else { on.join(", ") }
        };
        let materials = kinds(&[(self.diffuse, "diffuse"), (self.mirror, "mirror"), (self.dielectric, "dielectric")]);
        let emitters = kinds(&[
            (self.area_lights, "area"),
            (self.point_lights, "point"),
            (self.directional_lights, "directional"),
            (self.environment, "environment"),
        ]);
        writeln!(f, "effects:")?;
        writeln!(f, "  materials           {materials}")?;
        writeln!(f, "  emitters            {emitters}")?;
        writeln!(f, "  textured            {}", yes(self.textured))?;
        writeln!(f, "  smooth normals      {}", yes(self.smooth_normals))?;
        writeln!(f, "  vertex colours      no (not modelled: loaders ignore COLOR_0)")?;
        writeln!(f, "  sides               two-sided (not modelled: every surface is two-sided)")?;
        // Open/closed is decided by what an escaping ray sees, not by geometry (docs/effects.md).
        let open = if self.environment { "open: escaping rays see the environment" } else { "closed: escaping rays see black" };
        writeln!(f, "  open/closed         {open}")?;
        writeln!(f, "  specular chains     {}", yes(self.specular_chain()))?;
        writeln!(f, "  next-event est.     {}", yes(self.nee()))?;
        writeln!(f, "  light selection     {}", if self.single_light { "none (at most one light)" } else { "by power (CDF search)" })?;
        let rule = if !self.can_gain_radiance() {
            "0 (nothing emits: the image is black)"
        } else if !self.can_hit_emitter() {
            "bounces - 1 continuation rays (no emissive surface, black environment)"
        } else {
            "bounces (unchanged)"
        };
        write!(f, "  bounce limit        {rule}")
    }
}
