use std::path::PathBuf;

use anyhow::Result;
use davggt::io::images;
use davggt::io::preprocess::{self, PreprocessOptions};

use super::args::ModeArg;

#[derive(clap::Args)]
pub struct Args {
    /// Image files, directories (natural order) or glob patterns (quote them).
    #[arg(required = true)]
    pub images: Vec<String>,
    /// `crop`: width = size, portraits centre-cropped; `pad`: longest side = size, white padding.
    #[arg(long, value_enum, default_value_t = ModeArg::Crop)]
    pub mode: ModeArg,
    /// Target side in pixels, a multiple of 14.
    #[arg(long, default_value_t = preprocess::DEFAULT_SIZE)]
    pub size: usize,
    /// Write `images` [S,3,H,W] f32 and the per-frame windows (metadata `frames`) here.
    #[arg(long)]
    pub dump: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    let opts = PreprocessOptions {
        mode: a.mode.into(),
        size: a.size,
    };
    opts.validate()?;
    let paths = images::discover(&a.images)?;
    let batch = preprocess::load_and_preprocess(&paths, &opts)?;
    let [s, c, h, w] = batch.shape;
    println!(
        "batch [{s}, {c}, {h}, {w}] (mode {}, size {})",
        opts.mode, opts.size
    );
    for (i, f) in batch.frames.iter().enumerate() {
        println!(
            "{i:5} {}: {}×{} -> {}×{}, kept [x {} y {} w {} h {}] at ({}, {})",
            f.path.display(),
            f.original_size[0],
            f.original_size[1],
            f.resized_size[0],
            f.resized_size[1],
            f.crop[0],
            f.crop[1],
            f.crop[2],
            f.crop[3],
            f.placement[0],
            f.placement[1],
        );
    }
    if let Some(out) = &a.dump {
        batch.write_safetensors(out)?;
        println!("wrote {}", out.display());
    }
    Ok(())
}
