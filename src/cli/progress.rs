//! `reconstruct`'s progress bars, drawn from the pipeline's events.

use davggt::pipeline::{Event, Stage};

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
