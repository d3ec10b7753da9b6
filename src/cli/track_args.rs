//! `--track-config`, `--track-weights` and `--track-iters`: which track head to run beside the
//! model, shared by `infer` and `track`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use davggt::model::{Config, TrackConfig, Weights};

#[derive(clap::Args, Debug, Clone, Default)]
pub struct TrackArgs {
    /// Track head description (`vggt-track-config/1`); default VGGT-1B's track head.
    #[arg(long)]
    pub track_config: Option<PathBuf>,
    /// Checkpoint holding `track_head.*` (default: the model's own checkpoint, which for
    /// VGGT-1B's `model.safetensors` carries the head).
    #[arg(long)]
    pub track_weights: Option<PathBuf>,
    /// Refinement iterations (default: the head's, 4 for VGGT-1B).
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
    pub track_iters: Option<usize>,
}

impl TrackArgs {
    /// Whether any track-head option was given.
    pub fn given(&self) -> bool {
        self.track_config.is_some() || self.track_weights.is_some() || self.track_iters.is_some()
    }

    /// The head's config, checked against the model it reads.
    pub fn config(&self, model: &Config) -> Result<TrackConfig> {
        let mut t = match &self.track_config {
            Some(p) => TrackConfig::from_json_file(p)?.0,
            None => match &model.track {
                Some(t) => t.clone(),
                None => bail!(
                    "the model's config describes no track head: give --track-config (a vggt-track-config/1 file)"
                ),
            },
        };
        if let Some(i) = self.track_iters {
            t.iters = i;
        }
        t.validate(model.aggregator.depth, model.patch_size())
            .context("the track head does not fit the model")?;
        Ok(t)
    }

    /// The weights of the head: `--track-weights`, else the model's checkpoint `model_file`;
    /// random ones (from `seed`) when the model itself runs on random weights.
    pub fn weights(
        &self,
        t: &TrackConfig,
        model_file: Option<&Path>,
        seed: u64,
    ) -> Result<Weights> {
        match (&self.track_weights, model_file) {
            (Some(p), _) => {
                if !p.is_file() {
                    bail!("track weights {} do not exist (or are not a file)", p.display());
                }
                Weights::open_track(p, t)
            }
            (None, Some(p)) => Weights::open_track(p, t).with_context(|| {
                format!(
                    "the track head's weights were looked for in the model's checkpoint {}; give --track-weights",
                    p.display()
                )
            }),
            (None, None) => Ok(Weights::random_track(t, seed)),
        }
    }
}
