//! `strahl accuracy`: what each bit of accuracy costs in time, for one scene on one GPU.
//!
//! A converged reference is rendered with the most accurate settings (robust defaults, the most
//! bounces, many samples); then each knob is swept on its own, everything else at its default —
//! samples per pixel, bounces, Russian roulette, the ray/triangle test (with the f64 fallback, the
//! f32 fallback and the f64-free shader module), the slab margin, the ray-origin offset, the BIH
//! depth and leaf size — and every render's GPU time, ray count and error against the reference are
//! recorded: RMSE, relMSE (ε = 0.01, as in Rousselle et al. / Mitsuba's papers), PSNR of the
//! tone-mapped image, and efficiency 1 / (relMSE × time), the equal-time figure of merit (relMSE
//! stands in for variance: at a fixed setting it is variance plus squared bias). Rows that change
//! a robustness knob also carry the hard-case probes' counts for that knob (leaks = misses of
//! rays at shared vertices, case 2; re-hits, case 10; false occlusions, case 12; NaN samples).
//!
//! Russian roulette is unbiased, so its rows differ from the others in variance only: fewer rays
//! (less time) against more noise per sample; efficiency says which wins at equal time.

use std::path::Path;
use std::time::Instant;

use glam::Vec3;

use crate::bih::{BihParams, Split};
use crate::gpu::Context;
use crate::render::{Accel, NodeMemory, RenderSettings, Renderer, SceneData};
use crate::robust::selftest::{run_case, Backend, Size};
use crate::robust::{RayOffset, Robustness, TriangleTest};
use crate::scene::{Camera, Scene};
use crate::Result;

/// Sizes of one accuracy run.
#[derive(Clone, Debug)]
pub struct AccuracyOptions {
    pub width: u32,
    pub height: u32,
    /// Samples per pixel of the reference.
    pub reference_spp: u32,
    /// Bounces of the reference (the most any sweep uses).
    pub reference_bounces: u32,
    /// The spp sweep; the other knobs render at `knob_spp`.
    pub spp: Vec<u32>,
    pub knob_spp: u32,
    /// Bounces of every render except the bounce sweep.
    pub bounces: u32,
    pub bounce_sweep: Vec<u32>,
    pub depths: Vec<u32>,
    pub leaf_sizes: Vec<u32>,
    /// Russian roulette sweep: off, then roulette after each of these many bounce rays.
    pub rr_starts: Vec<u32>,
    pub seed: u32,
    /// Independent renders per row (seeds `seed`, `seed + 1`, …); a row reports their mean
    /// error, time and rays, and the standard error of the mean relMSE. One render's relMSE at a
    /// few spp swings with its few brightest outliers, so comparing estimators (Russian roulette)
    /// needs several.
    pub repeats: u32,
}

impl AccuracyOptions {
    /// Finishes in a few minutes on lavapipe (2 cores) for the seed scenes.
    pub fn quick() -> AccuracyOptions {
        AccuracyOptions {
            width: 96,
            height: 72,
            reference_spp: 256,
            reference_bounces: 8,
            spp: vec![1, 2, 4, 8, 16, 32],
            knob_spp: 8,
            bounces: 5,
            bounce_sweep: vec![1, 2, 3, 5, 8],
            depths: vec![8, 16, 32],
            leaf_sizes: vec![1, 4, 16],
            rr_starts: vec![0, 1, 2, 3],
            seed: 1,
            repeats: 1,
        }
    }

    /// The full sweep (1…1024 spp), for a real GPU.
    pub fn full() -> AccuracyOptions {
        AccuracyOptions {
            width: 640,
            height: 480,
            reference_spp: 8192,
            reference_bounces: 8,
            spp: vec![1, 2, 4, 8, 16, 32, 64, 128, 256, 512, 1024],
            knob_spp: 64,
            bounces: 5,
            bounce_sweep: vec![1, 2, 3, 4, 5, 6, 8],
            depths: vec![8, 12, 16, 24, 32],
            leaf_sizes: vec![1, 2, 4, 8, 16],
            rr_starts: vec![0, 1, 2, 3],
            seed: 1,
            repeats: 1,
        }
    }
}

/// One render of a sweep.
#[derive(Clone, Debug)]
pub struct Row {
    pub knob: &'static str,
    pub setting: String,
    pub spp: u32,
    pub bounces: u32,
    /// GPU seconds (timestamps) or, without timestamps, wall seconds.
    pub seconds: f64,
    pub rmse: f64,
    pub rel_mse: f64,
    /// Standard error of `rel_mse` over the row's repeats (0 for a single render).
    pub rel_mse_se: f64,
    pub psnr: f64,
    pub efficiency: f64,
    pub non_finite: u64,
    /// Rays the timed render cast (camera, bounce, shadow).
    pub rays: crate::render::RayTotals,
    /// Hard-case probes for robustness rows: (leaks, re-hits, false occlusions).
    pub probes: Option<(f64, f64, f64)>,
}

/// A finished accuracy run.
#[derive(Clone, Debug)]
pub struct Report {
    pub scene: String,
    pub provenance: crate::bench::Provenance,
    pub options: AccuracyOptions,
    pub reference_seconds: f64,
    pub rows: Vec<Row>,
    /// Trace-only cost of each robustness variant: (name, best GPU seconds of the batch,
    /// Mrays/s), closest-hit rays through the scene (timestamps around the dispatch only).
    pub trace: Vec<(String, f64, f64)>,
}

/// The robustness variants whose trace-only cost is measured: robust, fast, and each knob alone
/// switched to its fast setting; and the f64-free shader module (the third field: forced with
/// `Renderer::force_float64_free`), which runs the f32 fallback.
pub fn trace_variants() -> Vec<(String, Robustness, bool)> {
    let d = Robustness::default();
    vec![
        ("robust (default)".into(), d, false),
        ("moller-trumbore".into(), Robustness { triangle: TriangleTest::MollerTrumbore, ..d }, false),
        ("watertight f32 fallback".into(), Robustness { f64_fallback: false, ..d }, false),
        ("f64-free module".into(), Robustness { f64_fallback: false, ..d }, true),
        ("no slab margin".into(), Robustness { slab_margin: false, ..d }, false),
        ("no non-finite rejection".into(), Robustness { reject_non_finite: false, ..d }, false),
        ("fast (all off)".into(), Robustness::fast(), false),
    ]
}

/// Trace-only timing: `rays` random rays from inside the scene's bounds, best of `repeats`.
pub fn trace_costs(ctx: &Context, scene: &Scene, rays: usize, repeats: u32) -> Result<Vec<(String, f64, f64)>> {
    let data = SceneData::build(scene, &BihParams::default())?;
    let b = data.bounds;
    let mut rng = crate::robust::selftest::Rng::new(42);
    let batch: Vec<crate::layout::GpuRay> = (0..rays)
        .map(|_| {
            let o = b.min + (b.max - b.min) * Vec3::new(rng.f32(), rng.f32(), rng.f32());
            let d = rng.sphere().as_vec3();
            crate::layout::GpuRay { origin: o.into(), tmin: 0.0, direction: d.into(), tmax: f32::INFINITY }
        })
        .collect();
    let mut r = Renderer::new(ctx, data)?;
    let mut out = Vec::new();
    // Interleave the variants over several rounds so that drift in a shared machine's load
    // spreads over all of them; keep each one's best time.
    let variants = trace_variants();
    let mut best = vec![f64::INFINITY; variants.len()];
    for _ in 0..3 {
        for (i, (_, v, float64_free)) in variants.iter().enumerate() {
            r.set_robustness(*v);
            r.force_float64_free(*float64_free);
            let (_, times) = r.trace_timed(&batch, Accel::Bih, NodeMemory::Storage, false, repeats)?;
            best[i] = times.iter().copied().fold(best[i], f64::min);
        }
    }
    for ((name, _, _), t) in variants.into_iter().zip(best) {
        out.push((name, t, rays as f64 / t * 1e-6));
    }
    Ok(out)
}

/// Error metrics of `image` against `reference` (linear RGB).
pub fn metrics(image: &[Vec3], reference: &[Vec3]) -> (f64, f64, f64) {
    let (mut se, mut rel, mut se_tm) = (0.0f64, 0.0f64, 0.0f64);
    for (x, r) in image.iter().zip(reference) {
        for c in 0..3 {
            let (x, r) = (x[c] as f64, r[c] as f64);
            se += (x - r) * (x - r);
            rel += (x - r) * (x - r) / (r * r + 0.01);
            let (a, b) = (x.clamp(0.0, 1.0), r.clamp(0.0, 1.0));
            se_tm += (a - b) * (a - b);
        }
    }
    let n = (image.len() * 3) as f64;
    let psnr = if se_tm > 0.0 { 10.0 * (n / se_tm).log10() } else { f64::INFINITY };
    ((se / n).sqrt(), rel / n, psnr)
}

struct Config {
    knob: &'static str,
    setting: String,
    bih: BihParams,
    robustness: Robustness,
    spp: u32,
    bounces: u32,
    roulette: Option<u32>,
    float64_free: bool,
}

fn configs(o: &AccuracyOptions) -> Vec<Config> {
    let base = |knob, setting: String| Config {
        knob, setting, bih: BihParams::default(), robustness: Robustness::default(), spp: o.knob_spp, bounces: o.bounces, roulette: None, float64_free: false,
    };
    let mut v = Vec::new();
    for &spp in &o.spp {
        v.push(Config { spp, ..base("spp", spp.to_string()) });
    }
    for &b in &o.bounce_sweep {
        v.push(Config { bounces: b, ..base("bounces", b.to_string()) });
    }
    v.push(base("russian-roulette", "off".into()));
    for &start in &o.rr_starts {
        v.push(Config { roulette: Some(start), ..base("russian-roulette", format!("after {start}")) });
    }
    for (name, t) in [("moller-trumbore", TriangleTest::MollerTrumbore), ("watertight", TriangleTest::Watertight)] {
        v.push(Config { robustness: Robustness { triangle: t, ..Default::default() }, ..base("intersection", name.into()) });
    }
    v.push(Config { robustness: Robustness { f64_fallback: false, ..Default::default() }, ..base("intersection", "watertight-f32-fallback".into()) });
    // The f64-free module computes the f32 fallback (bit for bit: tests/hard_cases.rs), so its
    // probes are the f32 fallback's; what this row adds is the module's own time.
    v.push(Config { robustness: Robustness { f64_fallback: false, ..Default::default() }, float64_free: true, ..base("intersection", "watertight-f64-free-module".into()) });
    for (name, m) in [("none", false), ("ize-gamma8", true)] {
        v.push(Config { robustness: Robustness { slab_margin: m, ..Default::default() }, ..base("slab-margin", name.into()) });
    }
    for off in RayOffset::ALL {
        v.push(Config { robustness: Robustness { ray_offset: off, ..Default::default() }, ..base("ray-offset", off.name().into()) });
    }
    v.push(Config { robustness: Robustness::fast(), ..base("all-robustness", "fast".into()) });
    v.push(Config { robustness: Robustness::default(), ..base("all-robustness", "robust".into()) });
    for &d in &o.depths {
        v.push(Config { bih: BihParams { max_depth: d, ..BihParams::default() }, ..base("bih-depth", d.to_string()) });
    }
    for &l in &o.leaf_sizes {
        v.push(Config { bih: BihParams { leaf_size: l, ..BihParams::default() }, ..base("leaf-size", l.to_string()) });
    }
    // The split heuristic changes the tree, not the hits: its rows show a time, not an error.
    for split in Split::ALL {
        v.push(Config { bih: BihParams { split, ..BihParams::default() }, ..base("bih-split", split.name().into()) });
    }
    v
}

/// Runs the reference and every sweep on `ctx`; `progress(done, total, what)` after each render.
pub fn run(ctx: &Context, scene: &Scene, name: &str, camera: Camera, o: &AccuracyOptions, mut progress: impl FnMut(usize, usize, &str)) -> Result<Report> {
    let cfgs = configs(o);
    let total = cfgs.len() + 1;
    let settings = |spp: u32, bounces: u32| RenderSettings {
        width: o.width,
        height: o.height,
        frames: spp,
        bounces,
        seed: o.seed,
        accel: Accel::Bih,
        nodes: NodeMemory::Storage,
        camera,
        tile: (8, 8),
    };
    let time_of = |s: &crate::render::RenderStats| s.gpu_seconds.unwrap_or(s.seconds);

    let mut renderers: Vec<(BihParams, Renderer)> = Vec::new();
    fn renderer_for<'c>(ctx: &'c Context, scene: &Scene, bih: BihParams, renderers: &mut Vec<(BihParams, Renderer<'c>)>) -> Result<usize> {
        if let Some(i) = renderers.iter().position(|(p, _)| *p == bih) {
            return Ok(i);
        }
        let data = SceneData::build(scene, &bih)?;
        renderers.push((bih, Renderer::new(ctx, data)?));
        Ok(renderers.len() - 1)
    }

    progress(0, total, "reference");
    let i = renderer_for(ctx, scene, BihParams::default(), &mut renderers)?;
    // A different seed than the sweeps, so the reference's noise is independent of theirs.
    let mut ref_settings = settings(o.reference_spp, o.reference_bounces);
    ref_settings.seed = o.seed.wrapping_add(1000);
    renderers[i].1.set_robustness(Robustness::default());
    renderers[i].1.set_russian_roulette(None);
    renderers[i].1.force_float64_free(false);
    let start = Instant::now();
    let (reference, ref_stats) = renderers[i].1.render(&ref_settings, |_| {})?;
    let reference_seconds = ref_stats.gpu_seconds.unwrap_or(start.elapsed().as_secs_f64());

    let mut rows = Vec::new();
    let mut probe_cache: Vec<(Robustness, (f64, f64, f64))> = Vec::new();
    for (k, c) in cfgs.iter().enumerate() {
        progress(k + 1, total, &format!("{} = {}", c.knob, c.setting));
        let i = renderer_for(ctx, scene, c.bih, &mut renderers)?;
        let r = &mut renderers[i].1;
        r.set_robustness(c.robustness);
        r.set_russian_roulette(c.roulette);
        r.force_float64_free(c.float64_free);
        // One warm-up frame compiles the pipeline outside the timed render.
        r.render(&settings(1, c.bounces), |_| {})?;
        let repeats = o.repeats.max(1);
        let (mut rmse, mut psnr, mut seconds, mut non_finite) = (0.0, 0.0, 0.0, 0);
        let mut rel: Vec<f64> = Vec::new();
        let mut rays = crate::render::RayTotals::default();
        for k in 0..repeats {
            let (img, stats) = r.render(&RenderSettings { seed: o.seed.wrapping_add(k), ..settings(c.spp, c.bounces) }, |_| {})?;
            let m = metrics(&img.pixels, &reference.pixels);
            rmse += m.0 / repeats as f64;
            rel.push(m.1);
            psnr += m.2 / repeats as f64;
            seconds += time_of(&stats) / repeats as f64;
            non_finite += stats.non_finite_samples;
            rays.camera += stats.rays.camera;
            rays.bounce += stats.rays.bounce;
            rays.shadow += stats.rays.shadow;
        }
        let n = repeats as f64;
        let rel_mse = rel.iter().sum::<f64>() / n;
        let rel_mse_se = if repeats > 1 { (rel.iter().map(|x| (x - rel_mse).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt() } else { 0.0 };
        let rays = crate::render::RayTotals { camera: rays.camera / repeats as u64, bounce: rays.bounce / repeats as u64, shadow: rays.shadow / repeats as u64 };
        let robust_row = matches!(c.knob, "intersection" | "slab-margin" | "ray-offset" | "all-robustness");
        let probes = if robust_row {
            let p = match probe_cache.iter().find(|(rb, _)| *rb == c.robustness) {
                Some((_, p)) => *p,
                None => {
                    let g = Backend::Gpu(ctx);
                    let leaks = run_case(2, g, &c.setting, &c.robustness, Size::Ci)?.measured;
                    let rehits = run_case(10, g, &c.setting, &c.robustness, Size::Ci)?.measured;
                    let occl = run_case(12, g, &c.setting, &c.robustness, Size::Ci)?.measured;
                    probe_cache.push((c.robustness, (leaks, rehits, occl)));
                    (leaks, rehits, occl)
                }
            };
            Some(p)
        } else {
            None
        };
        rows.push(Row {
            knob: c.knob,
            setting: c.setting.clone(),
            spp: c.spp,
            bounces: c.bounces,
            seconds,
            rmse,
            rel_mse,
            rel_mse_se,
            psnr,
            efficiency: 1.0 / (rel_mse * seconds).max(1e-30),
            non_finite,
            rays,
            probes,
        });
    }
    progress(total, total, "trace-only costs");
    let trace = trace_costs(ctx, scene, if o.width >= 640 { 1 << 20 } else { 1 << 16 }, 3)?;
    progress(total, total, "done");
    Ok(Report { scene: name.into(), provenance: crate::bench::Provenance::of(ctx), options: o.clone(), reference_seconds, rows, trace })
}

impl Report {
    pub fn csv(&self) -> String {
        let mut s = String::from("scene,device,knob,setting,spp,bounces,seconds,rmse,rel_mse,psnr_db,efficiency,non_finite,leaks,rehits,false_occlusions,camera_rays,bounce_rays,shadow_rays,repeats,rel_mse_se\n");
        for r in &self.rows {
            let (l, h, o) = r.probes.map(|p| (p.0.to_string(), p.1.to_string(), p.2.to_string())).unwrap_or_default();
            s += &format!(
                "{},{},{},{},{},{},{:.6},{:.6e},{:.6e},{:.3},{:.6e},{},{l},{h},{o},{},{},{},{},{:.6e}\n",
                self.scene, self.provenance.device.replace(',', " "), r.knob, r.setting, r.spp, r.bounces, r.seconds, r.rmse, r.rel_mse, r.psnr, r.efficiency, r.non_finite,
                r.rays.camera, r.rays.bounce, r.rays.shadow, self.options.repeats.max(1), r.rel_mse_se
            );
        }
        s
    }

    /// The Markdown report; `command` is the one that reproduces it.
    pub fn markdown(&self, command: &str) -> String {
        let o = &self.options;
        let mut s = format!(
            "# Accuracy versus time: {}\n\n{} Image {}×{}; reference {} spp, {} bounces, robust defaults ({:.2} s). \
             Knob rows: {} spp, {} bounces, every other knob at its default. Time is GPU time (timestamps) of the timed render; \
             Δtime is relative to the default row of the same sweep.{}\n\nReproduce: `{command}`\n",
            self.scene, self.provenance.line(), o.width, o.height, o.reference_spp, o.reference_bounces, self.reference_seconds, o.knob_spp, o.bounces,
            if o.repeats > 1 {
                format!(" Every row is the mean of {} independent renders (seeds {}…{}): time, rays and errors are means, relMSE ± the standard error of its mean.", o.repeats, o.seed, o.seed + o.repeats - 1)
            } else {
                String::new()
            }
        );
        let default_of = |knob: &str| -> Option<f64> {
            let pick = |r: &&Row| match knob {
                "intersection" => r.setting == "watertight",
                "slab-margin" => r.setting == "ize-gamma8",
                "russian-roulette" => r.setting == "off",
                "ray-offset" => r.setting == "error-bound",
                "all-robustness" => r.setting == "robust",
                "bih-depth" => r.setting == BihParams::default().max_depth.to_string(),
                "leaf-size" => r.setting == BihParams::default().leaf_size.to_string(),
                "bih-split" => r.setting == BihParams::default().split.name(),
                "bounces" => r.bounces == o.bounces,
                _ => r.spp == o.knob_spp,
            };
            self.rows.iter().filter(|r| r.knob == knob).find(pick).map(|r| r.seconds)
        };
        if !self.trace.is_empty() {
            let base = self.trace[0].1;
            s += "\nTrace-only cost of each robustness variant (closest hit, random rays from inside the scene bounds, best of 9 timed dispatches):\n\n| variant | GPU time (ms) | Mrays/s | time vs robust |\n|---|---:|---:|---:|\n";
            for (name, t, m) in &self.trace {
                s += &format!("| {name} | {:.3} | {m:.2} | {:+.1}% |\n", t * 1e3, (t / base - 1.0) * 100.0);
            }
            s += "\nRenders:\n";
        }
        {
            s += "\n| knob | setting | spp | bounces | time (s) | Δtime | rays (M) | RMSE | relMSE | PSNR (dB) | efficiency 1/(relMSE·s) | NaN | leaks | re-hits | false occl. |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n";
        }
        for r in &self.rows {
            let d = default_of(r.knob).map(|t| format!("{:+.1}%", (r.seconds / t - 1.0) * 100.0)).unwrap_or_default();
            let (l, h, oc) = r.probes.map(|p| (p.0.to_string(), p.1.to_string(), p.2.to_string())).unwrap_or_default();
            s += &format!(
                "| {} | {} | {} | {} | {:.4} | {d} | {:.3} | {:.4e} | {:.4e}{} | {:.2} | {:.3e} | {} | {l} | {h} | {oc} |\n",
                r.knob, r.setting, r.spp, r.bounces, r.seconds, r.rays.total() as f64 * 1e-6, r.rmse, r.rel_mse,
                if r.rel_mse_se > 0.0 { format!(" ± {:.1e}", r.rel_mse_se) } else { String::new() },
                r.psnr, r.efficiency, r.non_finite
            );
        }
        s
    }

    /// Writes `accuracy.csv`, `accuracy.md` and `accuracy.png` ([`draw_plot`]) into `dir`; the
    /// paths written. The plot is skipped, with a warning, where no font is found.
    pub fn write(&self, dir: &Path, command: &str) -> Result<Vec<std::path::PathBuf>> {
        let csv = self.csv();
        let mut written = crate::bench::write_text_files(dir, vec![("accuracy.csv", csv.clone()), ("accuracy.md", self.markdown(command))])?;
        written.extend(draw_plot(&csv, dir)?);
        Ok(written)
    }
}

/// `accuracy.png` (log–log relMSE against GPU time, one curve per knob: the equal-time
/// presentation) from an accuracy report's CSV: `AccuracyReport::write`'s own, or an
/// `accuracy.csv` written before (`strahl plot`). The path drawn, if the chart could be drawn
/// (a missing font is a warning); a CSV without the columns it needs is an error.
pub fn draw_plot(csv: &str, dir: &Path) -> Result<Option<std::path::PathBuf>> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let column = |name: &str| header.iter().position(|h| *h == name).ok_or_else(|| crate::Error::Invalid(format!("accuracy CSV without a `{name}` column")));
    let (scene, device, knob, seconds, rel_mse) = (column("scene")?, column("device")?, column("knob")?, column("seconds")?, column("rel_mse")?);
    let mut title = String::new();
    let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for line in lines.filter(|l| !l.trim().is_empty()) {
        let f: Vec<&str> = line.split(',').collect();
        let field = |i: usize| f.get(i).copied().unwrap_or_default();
        if title.is_empty() {
            title = format!("{}: relMSE against GPU time ({})", field(scene), field(device));
        }
        let (Ok(t), Ok(e)) = (field(seconds).parse::<f64>(), field(rel_mse).parse::<f64>()) else {
            return Err(crate::Error::Invalid(format!("accuracy CSV row without numbers: {line}")));
        };
        match series.iter_mut().find(|s| s.0 == field(knob)) {
            Some(s) => s.1.push((t, e)),
            None => series.push((field(knob).to_string(), vec![(t, e)])),
        }
    }
    for s in &mut series {
        s.1.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    let png = dir.join("accuracy.png");
    match crate::plot::lines(&png, &title, "GPU seconds", "relMSE", &series, true, true) {
        Ok(()) => Ok(Some(png)),
        Err(e) => {
            log::warn!("accuracy plot skipped: {e}");
            Ok(None)
        }
    }
}
