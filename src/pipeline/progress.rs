//! Progress events: the pipeline reports, the CLI draws (indicatif bars), tests record.

use serde::Serialize;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// DINO over all N frames, in mini-batches.
    Encode,
    /// Descriptors, similarity and the phase-1 partition.
    Partition,
    /// Aggregator + heads on the reference chunk 0.
    ReferenceChunk,
    /// Soft pose propagation and re-chunking of chunks 1..K−1.
    Refine,
    /// Every other chunk.
    Chunks,
    /// Alignment to chunk 0 and the merge.
    Merge,
}

impl Stage {
    pub fn name(self) -> &'static str {
        match self {
            Stage::Encode => "encode",
            Stage::Partition => "partition",
            Stage::ReferenceChunk => "reference_chunk",
            Stage::Refine => "refine",
            Stage::Chunks => "chunks",
            Stage::Merge => "merge",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum Event {
    /// `total` units of work (frames for Encode, chunks for Chunks), if countable.
    Started {
        stage: Stage,
        total: u64,
    },
    /// `done` of the stage's units finished so far.
    Advanced {
        stage: Stage,
        done: u64,
    },
    Finished {
        stage: Stage,
        seconds: f64,
    },
    /// Something the user should read (e.g. the one-pass fallback).
    Note(String),
}

/// Terminal progress bars for the events (what `davggt reconstruct` shows): one bar per stage
/// with countable work, drawn to stderr and hidden when stderr is not a terminal; notes are
/// printed above the bars.
pub struct Bars {
    multi: indicatif::MultiProgress,
    bars: std::collections::HashMap<Stage, indicatif::ProgressBar>,
}

impl Default for Bars {
    fn default() -> Self {
        Bars::new(false)
    }
}

impl Bars {
    /// `hidden` draws nothing (for `--json` or tests).
    pub fn new(hidden: bool) -> Bars {
        let target = if hidden {
            indicatif::ProgressDrawTarget::hidden()
        } else {
            indicatif::ProgressDrawTarget::stderr()
        };
        Bars {
            multi: indicatif::MultiProgress::with_draw_target(target),
            bars: Default::default(),
        }
    }

    pub fn handle(&mut self, e: &Event) {
        match e {
            Event::Started { stage, total } => {
                let unit = match stage {
                    Stage::Encode => "frames",
                    Stage::Chunks => "chunks",
                    _ => "",
                };
                let bar = self.multi.add(indicatif::ProgressBar::new(*total));
                let template = format!(
                    "{{prefix:>15}} [{{bar:30}}] {{pos}}/{{len}} {unit} {{elapsed_precise}} eta {{eta}}"
                );
                if let Ok(style) = indicatif::ProgressStyle::with_template(&template) {
                    bar.set_style(style.progress_chars("=> "));
                }
                bar.set_prefix(stage.name());
                self.bars.insert(*stage, bar);
            }
            Event::Advanced { stage, done } => {
                if let Some(b) = self.bars.get(stage) {
                    b.set_position(*done);
                }
            }
            Event::Finished { stage, seconds } => {
                if let Some(b) = self.bars.remove(stage) {
                    b.set_position(b.length().unwrap_or(0));
                    b.finish_with_message(format!("{seconds:.2} s"));
                }
            }
            Event::Note(n) => {
                let _ = self.multi.println(format!("note: {n}"));
            }
        }
    }
}
