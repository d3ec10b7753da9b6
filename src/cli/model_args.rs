//! `--weights`, `--random-weights` and `--config`: which VGGT to run, shared by every command
//! that runs the model.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use davggt::io::hub::{DEFAULT_REPO, HubFile, WeightsRef};
use davggt::model::{Config, Weights};

/// The environment variable naming the checkpoint when `--weights` is not given.
pub const WEIGHTS_ENV: &str = "DAVGGT_WEIGHTS";

const WEIGHTS_ADVICE: &str = "the official VGGT weights are `model.safetensors` of the Hugging \
Face model `facebook/VGGT-1B` (https://huggingface.co/facebook/VGGT-1B, about 5.03 GB, f32; \
non-commercial licence, CC BY-NC 4.0 per the model card; a commercial variant, \
`facebook/VGGT-1B-Commercial`, is gated: accept its licence on its model page and set HF_TOKEN). \
Without `--weights` or DAVGGT_WEIGHTS, davggt downloads `facebook/VGGT-1B` into the Hugging Face \
cache ($HF_HOME/hub) on first use; `--weights PATH` or DAVGGT_WEIGHTS=PATH names a local file, \
`--weights owner/name[/file]` another Hub model, and `--random-weights` tries the pipeline \
without them";

#[derive(clap::Args, Debug, Clone)]
pub struct ModelArgs {
    /// Checkpoint (safetensors with the official key names): a file, or a Hugging Face Hub model
    /// `owner/name[@revision][/file]` (file `model.safetensors` unless named), downloaded into
    /// the Hub cache on first use; default $DAVGGT_WEIGHTS, else facebook/VGGT-1B.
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

    /// The checkpoint to open (`--weights`, else `$DAVGGT_WEIGHTS`, else the Hub model
    /// facebook/VGGT-1B), checked to exist, a Hub model resolved to its cached file (downloaded
    /// first when it is not cached); `None` with `--random-weights`. Cheap but for that one
    /// download, so commands call it before any long work and a failure comes before the model.
    pub fn weights_file(&self) -> Result<Option<PathBuf>> {
        if self.random_weights {
            return Ok(None);
        }
        let arg: OsString = match &self.weights {
            Some(p) => p.clone().into(),
            None => match std::env::var_os(WEIGHTS_ENV) {
                Some(p) if !p.is_empty() => p,
                _ => return self.default_weights().map(Some),
            },
        };
        match WeightsRef::from_arg(&arg)? {
            WeightsRef::Local(p) => {
                if !p.is_file() {
                    bail!(
                        "weights file {} does not exist (or is not a file): {WEIGHTS_ADVICE}",
                        p.display()
                    );
                }
                Ok(Some(p))
            }
            WeightsRef::Hub(h) => super::hub::fetch(&h).map(Some),
        }
    }

    /// The checkpoint when it is already a local file (`--weights` or `$DAVGGT_WEIGHTS` naming
    /// one), without resolving or downloading anything.
    pub fn local_weights(&self) -> Option<PathBuf> {
        if self.random_weights {
            return None;
        }
        let arg: OsString = match &self.weights {
            Some(p) => p.clone().into(),
            None => std::env::var_os(WEIGHTS_ENV).filter(|p| !p.is_empty())?,
        };
        match WeightsRef::from_arg(&arg).ok()? {
            WeightsRef::Local(p) if p.is_file() => Some(p),
            _ => None,
        }
    }

    /// facebook/VGGT-1B from the Hub, for VGGT-1B's config only (its weights fit no other).
    fn default_weights(&self) -> Result<PathBuf> {
        if let Some(c) = &self.config
            && Config::from_json_file(c)? != Config::vggt_1b()
        {
            bail!(
                "no VGGT weights given for the model of --config {} (the default, {DEFAULT_REPO}, \
                 fits only VGGT-1B): pass `--weights`; {WEIGHTS_ADVICE}",
                c.display()
            );
        }
        super::hub::fetch(&HubFile::new(DEFAULT_REPO)).map_err(|e| {
            anyhow::anyhow!(
                "no VGGT weights given, so davggt takes {DEFAULT_REPO} from the Hugging Face \
                     Hub: {e}; {WEIGHTS_ADVICE}"
            )
        })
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
