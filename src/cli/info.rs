//! `strahl info [SCENE]`: devices and their limits; a scene's statistics and BIH build.

use std::path::PathBuf;

use strahl::render::SceneData;
use strahl::scene::Scene;

use super::BihArgs;

#[derive(clap::Args)]
pub struct InfoArgs {
    scene: Option<PathBuf>,
    #[command(flatten)]
    bih: BihArgs,
}

pub fn run(args: InfoArgs) -> Result<(), strahl::Error> {
    match strahl::gpu::list_devices() {
        Ok(devices) => {
            for (i, d) in devices.iter().enumerate() {
                println!("device {i}: {d}");
            }
        }
        // Scene statistics need no device: report the problem and go on.
        Err(e) if args.scene.is_some() => println!("no Vulkan devices: {e}"),
        Err(e) => return Err(e),
    }
    if let Some(path) = args.scene {
        let scene = Scene::load(&path)?;
        println!("\n{}:\n{}", path.display(), scene.stats());
        let data = SceneData::build(&scene, &args.bih.params())?;
        println!("{}", data.report);
        println!("{}", strahl::scene::effects::Effects::of(&data));
    }
    Ok(())
}
