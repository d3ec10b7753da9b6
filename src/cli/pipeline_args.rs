//! The options that shape a reconstruction's results (partition, alignment, preprocessing),
//! shared by `reconstruct` and `plan`, which must read them alike.

use davggt::geometry::align::Sim3FitOptions;
use davggt::io::preprocess::PreprocessOptions;
use davggt::partition::PartitionConfig;
use davggt::pipeline::{AlignMode, ReconstructOptions, TokenDtype};

use super::args::{ModeArg, PartitionArg, RngArg};

#[derive(clap::Args)]
pub struct PipelineArgs {
    #[arg(long, value_enum, default_value_t = PartitionArg::Da)]
    partition: PartitionArg,
    /// Frames per chunk (c); K = ⌊N / c⌋ chunks.
    #[arg(long, default_value_t = PartitionConfig::default().chunk_size)]
    chunk_size: usize,
    /// Seed of the partition, of the point subsampling and of `--random-weights` (the
    /// authors' default: 42).
    #[arg(long, default_value_t = PartitionConfig::default().seed)]
    pub seed: u64,
    /// Generator of the initial random split. `numpy` is NumPy's legacy MT19937
    /// `RandomState(seed).permutation`, the authors' split exactly; with `--align authors` it
    /// reproduces their partition.
    #[arg(long, value_enum, default_value_t = RngArg::Chacha)]
    rng: RngArg,
    /// Outer passes of both swap searches; 0 disables them (the authors' default: 5).
    #[arg(long, default_value_t = PartitionConfig::default().iters)]
    iters: usize,
    #[command(flatten)]
    pose: super::partition::PoseWeighting,
    /// Which chunks the pose-aware re-chunking searches: `remaining` freezes chunk 0 and reuses
    /// its results (the authors' scripts: `--rechunk_remaining_only`); `all` re-searches every
    /// chunk and runs chunk 0 again when its frames changed (their Python default).
    #[arg(long, value_enum, default_value_t = RechunkArg::Remaining)]
    rechunk: RechunkArg,
    /// The primary anchor frame (input index), at position 0 of every chunk. The authors'
    /// anchor selection (`select_anchors(N, 1, ...)`, any mode) is frame 0, the default.
    #[arg(long, default_value_t = 0)]
    pub anchor: usize,
    /// Anchors in total (farthest-point picks on dissimilarity), pooled in the Sim(3) fit.
    /// `--align authors` takes one, as released.
    #[arg(long, default_value_t = 1)]
    anchors: usize,
    #[arg(long, value_enum, default_value_t = AlignArg::Sim3)]
    align: AlignArg,
    /// Preprocessing mode (the official `crop` or `pad`).
    #[arg(long, value_enum, default_value_t = ModeArg::Crop)]
    mode: ModeArg,
    /// Model input side (a multiple of 14; 518 officially).
    #[arg(long, default_value_t = 518)]
    size: usize,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum AlignArg {
    /// Confidence-weighted robust Sim(3) on the anchors' depth (rotation, translation, scale).
    Sim3,
    /// The released DA-VGGT code end to end (for reproducing the paper): T_k = A_r·A_k⁻¹ on
    /// the left of the camera-from-world matrices, depth × the lower-median anchor-depth ratio,
    /// translations unscaled, f32 token cache. Add `--rng numpy` for the authors' split.
    Authors,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum RechunkArg {
    /// Chunks 1..K−1 only; chunk 0 and its results are kept.
    Remaining,
    /// Every chunk, chunk 0 included.
    All,
}

impl PipelineArgs {
    /// The checks on the photos that need no model, for the commands that start a run
    /// (`reconstruct`, `plan`): the preprocessing options, the photos found, the anchor among
    /// them. Returns the preprocessing and the photos in input order.
    pub fn checked_inputs(
        &self,
        images: &[String],
    ) -> anyhow::Result<(PreprocessOptions, Vec<std::path::PathBuf>)> {
        let pre = self.preprocess();
        pre.validate()?;
        let paths = davggt::io::images::discover(images)?;
        if self.anchor >= paths.len() {
            anyhow::bail!(
                "--anchor {} is out of range for {} image(s)",
                self.anchor,
                paths.len()
            );
        }
        Ok((pre, paths))
    }

    pub fn preprocess(&self) -> PreprocessOptions {
        PreprocessOptions {
            mode: self.mode.into(),
            size: self.size,
        }
    }

    pub fn options(&self) -> ReconstructOptions {
        ReconstructOptions {
            partition: self.partition.into(),
            chunk_size: self.chunk_size,
            seed: self.seed,
            iters: self.iters,
            rng: self.rng.into(),
            gamma: self.pose.gamma,
            epsilon: self.pose.epsilon,
            tau: self.pose.tau,
            rechunk_all: self.rechunk == RechunkArg::All,
            anchor: self.anchor,
            anchors: self.anchors,
            align: match self.align {
                AlignArg::Sim3 => AlignMode::Sim3,
                AlignArg::Authors => AlignMode::Authors,
            },
            fit: Sim3FitOptions::default(),
            // The authors keep the patch tokens at full precision between the DINO pass and the
            // chunks; the f16 cache's rounding would show in every chunk's output.
            token_dtype: if self.align == AlignArg::Authors {
                TokenDtype::F32
            } else {
                ReconstructOptions::default().token_dtype
            },
            ..ReconstructOptions::default()
        }
    }
}
