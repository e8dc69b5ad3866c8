//! `strahl plot DIR...`: draws a report folder's charts again from its own files — for results
//! made where no font was to be had (the GPU machine has none), or to redraw them after the
//! charts changed. `bench.json` gives `bench.png`, `sweep.json` the sweep's charts,
//! `accuracy.csv` `accuracy.png`; the same functions draw them when the report is written.

use std::path::{Path, PathBuf};

use strahl::Error;

#[derive(clap::Args)]
pub struct PlotArgs {
    /// Report folders (`strahl bench`, `bench --sweep`, `accuracy` output)
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
}

fn read(path: &Path) -> Result<String, Error> {
    std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })
}

fn json(path: &Path) -> Result<serde_json::Value, Error> {
    serde_json::from_str(&read(path)?).map_err(|e| Error::Invalid(format!("{}: not a report: {e}", path.display())))
}

pub fn run(args: PlotArgs) -> Result<(), Error> {
    for dir in &args.dirs {
        let (bench, sweep, accuracy) = (dir.join("bench.json"), dir.join("sweep.json"), dir.join("accuracy.csv"));
        if ![&bench, &sweep, &accuracy].iter().any(|p| p.is_file()) {
            return Err(Error::Invalid(format!("{} holds no bench.json, sweep.json or accuracy.csv", dir.display())));
        }
        let mut drawn = Vec::new();
        if bench.is_file() {
            drawn.extend(strahl::bench::draw_plots(&json(&bench)?, dir));
        }
        if sweep.is_file() {
            drawn.extend(strahl::bench::sweep::draw_plots(&json(&sweep)?, dir));
        }
        if accuracy.is_file() {
            drawn.extend(strahl::accuracy::draw_plot(&read(&accuracy)?, dir)?);
        }
        if drawn.is_empty() {
            return Err(Error::Invalid(format!("no chart drawn for {} (the warning above says why)", dir.display())));
        }
        for p in drawn {
            eprintln!("wrote {}", p.display());
        }
    }
    Ok(())
}
