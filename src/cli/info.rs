//! `strahl info [SCENE]`: devices and their limits; a scene's statistics, BIH build and
//! traversal work per camera ray.

use std::path::PathBuf;

use strahl::bench::SceneSource;
use strahl::geometry::Ray;
use strahl::render::{Accel, SceneData};
use strahl::robust::Robustness;

use super::BihArgs;

#[derive(clap::Args)]
pub struct InfoArgs {
    #[arg(conflicts_with = "generated")]
    scene: Option<PathBuf>,
    /// Instead of a scene file: the generated room of `strahl bench --generated N` (the `base`
    /// room with a cloud of N random triangles), named room+N.
    #[arg(long)]
    generated: Option<u32>,
    /// Where the seed scenes are (the generated room's `base`).
    #[arg(long, default_value = "scenes")]
    scene_dir: PathBuf,
    #[command(flatten)]
    bih: BihArgs,
}

/// The camera grid the work per ray is averaged over: pixel centres, as `bench --trace`'s camera
/// batch at a small size (the CPU reference traces them).
const WORK_GRID: (u32, u32) = (96, 64);

pub fn run(args: InfoArgs) -> Result<(), strahl::Error> {
    let source = match (args.scene, args.generated) {
        (Some(path), _) => Some(SceneSource::File(path)),
        (None, Some(triangles)) => Some(SceneSource::Generated { scene_dir: args.scene_dir, triangles }),
        (None, None) => None,
    };
    match strahl::gpu::list_devices() {
        Ok(devices) => {
            for (i, d) in devices.iter().enumerate() {
                println!("device {i}: {d}");
            }
        }
        // Scene statistics need no device: report the problem and go on.
        Err(e) if source.is_some() => println!("no Vulkan devices: {e}"),
        Err(e) => return Err(e),
    }
    if let Some(source) = source {
        let scene = source.load()?;
        let name = match &source {
            SceneSource::File(path) => path.display().to_string(),
            SceneSource::Generated { .. } => source.name(),
        };
        println!("\n{name}:\n{}", scene.stats());
        let data = SceneData::build(&scene, &args.bih.params())?;
        println!("{}", data.report);
        let camera = scene.camera(None)?;
        let (w, h) = WORK_GRID;
        let [inner, leaves, triangles] = camera_work(&data, &camera, w, h).map(|k| k as f64 / (w * h) as f64);
        let total = inner + leaves + triangles;
        // Wide records hold their leaves in their slots: a record visit is the only node fetch.
        let nodes = if data.node_layout() == strahl::bih::NodeLayout::Wide { format!("{inner:.1} wide records") } else { format!("{inner:.1} inner nodes + {leaves:.1} leaves") };
        println!(
            "traversal work per camera ray ({w}×{h} pixel centres, closest hit, CPU reference): {total:.1} = {nodes} + {triangles:.1} triangles ({:.0}% node visits)",
            if total > 0.0 { 100.0 * (inner + leaves) / total } else { 0.0 }
        );
        println!("{}", strahl::scene::effects::Effects::of(&data));
    }
    Ok(())
}

/// The camera rays' traversal work, closest hit, through both BIH levels, summed by kind:
/// inner nodes, leaves, triangles.
fn camera_work(data: &SceneData, camera: &strahl::scene::Camera, width: u32, height: u32) -> [u64; 3] {
    strahl::bench::trace::camera_rays(data, camera, width, height).iter().fold([0; 3], |[n, l, t], r| {
        let ray = Ray::from(r);
        let w = strahl::reference::trace_scene_work(data, &ray, Accel::Bih, false, &Robustness::default()).1;
        [n + w.inner_nodes as u64, l + w.leaves as u64, t + w.triangles as u64]
    })
}
