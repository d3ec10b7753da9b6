//! `--weights`, `--random-weights` and `--config`: which VGGT to run, shared by every command
//! that runs the model.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use davggt::model::{Config, Weights};

/// The environment variable naming the checkpoint when `--weights` is not given.
pub const WEIGHTS_ENV: &str = "DAVGGT_WEIGHTS";

const WEIGHTS_ADVICE: &str = "the official VGGT weights are `model.safetensors` of the Hugging \
Face model `facebook/VGGT-1B` (https://huggingface.co/facebook/VGGT-1B, about 5.03 GB, f32; \
non-commercial licence, CC BY-NC 4.0 per the model card; a commercial variant \
`facebook/VGGT-1B-Commercial` is gated). Download it, then pass `--weights PATH` or set \
DAVGGT_WEIGHTS=PATH (or run with `--random-weights` to try the pipeline without them)";

#[derive(clap::Args, Debug, Clone)]
pub struct ModelArgs {
    /// Checkpoint (safetensors with the official key names); default $DAVGGT_WEIGHTS.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Seeded random weights of the configured shapes instead of a checkpoint.
    #[arg(long, conflicts_with = "weights")]
    pub random_weights: bool,
    /// Model description (`vggt-golden-config/1`); default VGGT-1B.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

impl ModelArgs {
    /// `--config C.json`, else VGGT-1B.
    pub fn config(&self) -> Result<Config> {
        match &self.config {
            Some(p) => Config::from_json_file(p),
            None => Ok(Config::vggt_1b()),
        }
    }

    /// The checkpoint to open (`--weights`, else `$DAVGGT_WEIGHTS`), checked to exist; `None`
    /// with `--random-weights`. Cheap, so commands call it before any long work.
    pub fn weights_file(&self) -> Result<Option<PathBuf>> {
        if self.random_weights {
            return Ok(None);
        }
        let p = match &self.weights {
            Some(p) => p.clone(),
            None => match std::env::var_os(WEIGHTS_ENV) {
                Some(p) if !p.is_empty() => PathBuf::from(p),
                _ => bail!("no VGGT weights given: {WEIGHTS_ADVICE}"),
            },
        };
        if !p.is_file() {
            bail!(
                "weights file {} does not exist (or is not a file): {WEIGHTS_ADVICE}",
                p.display()
            );
        }
        Ok(Some(p))
    }

    /// The weights of `file` (from [`ModelArgs::weights_file`]) verified against `cfg`, or
    /// random ones from `seed`.
    pub fn weights(&self, file: Option<&Path>, seed: u64, cfg: &Config) -> Result<Weights> {
        Ok(match file {
            Some(p) => Weights::open(p, cfg)?,
            None => Weights::random(cfg, seed),
        })
    }
}
