//! Writing a results directory (exports, `--dump`, `summary.json`) from a reconstruction,
//! with the export options `reconstruct` and `merge` share.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use davggt::io::export::{self, ColmapTracks, ConfFilter, ExportOptions};
use davggt::io::tensorfile::{self, TensorData};
use davggt::pipeline::Summary;
use davggt::scene::{FrameRead, Reconstruction};

#[derive(clap::Args)]
pub struct ResultsArgs {
    /// Results directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Replace an existing non-empty results directory.
    #[arg(long)]
    pub overwrite: bool,
    /// Also write the merged `extrinsic` [N, 3, 4] and `intrinsic` [N, 3, 3] (f64, model
    /// pixels), `depth` and `depth_conf` [N, H, W] and the descriptor `similarity` [N, N] (when
    /// the run partitioned) to this safetensors file.
    #[arg(long, value_name = "FILE.safetensors")]
    pub dump: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
    /// Keep points at or above this confidence percentile (0 keeps all).
    #[arg(long, default_value_t = 50.0)]
    conf_percentile: f64,
    /// Subsample the point cloud to at most this many points.
    #[arg(long)]
    max_points: Option<usize>,
    /// Also write COLMAP `sparse/0/*.bin`.
    #[arg(long)]
    colmap_binary: bool,
    /// COLMAP observations: `geometric` links each point to the pixels of other frames whose
    /// predicted depth agrees (multi-view tracks, for `colmap bundle_adjuster`); `none` observes
    /// each point once, by the frame it came from.
    #[arg(long, value_enum, default_value_t = ColmapTracksArg::Geometric)]
    colmap_tracks: ColmapTracksArg,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ColmapTracksArg {
    /// Multi-view tracks where the predicted depths agree.
    Geometric,
    /// One observation per point, by its own frame.
    None,
}

impl From<ColmapTracksArg> for ColmapTracks {
    fn from(a: ColmapTracksArg) -> Self {
        match a {
            ColmapTracksArg::Geometric => ColmapTracks::Geometric,
            ColmapTracksArg::None => ColmapTracks::SourceFrame,
        }
    }
}

impl ResultsArgs {
    /// The cheap checks, before any long work: the output folder, the dump path, the
    /// percentile.
    pub fn check(&self) -> Result<()> {
        check_out_dir(&self.out, self.overwrite)?;
        check_creatable(&self.out, "--out")?;
        if let Some(d) = &self.dump {
            if d.is_dir() {
                bail!("--dump {} is a folder; give a file path", d.display());
            }
            check_creatable(d, "--dump")?;
        }
        if !(0.0..=100.0).contains(&self.conf_percentile) {
            bail!(
                "--conf-percentile {} is not within 0–100",
                self.conf_percentile
            );
        }
        Ok(())
    }

    /// Exports `recon` into `--out` (a staging folder renamed into place), the dump and
    /// `summary.json`, and prints the summary. `seed` subsamples the points; `started` is when
    /// the command started (the summary's total); `random_weights` adds advice to an export
    /// failure.
    pub fn write<F: FrameRead + 'static>(
        &self,
        recon: &Reconstruction<F>,
        mut summary: Summary,
        seed: u64,
        started: Option<std::time::Instant>,
        random_weights: bool,
    ) -> Result<()> {
        let t = std::time::Instant::now();
        let dump = self
            .dump
            .as_ref()
            .map(|_| dump_tensors(recon))
            .transpose()?;
        let opts = ExportOptions {
            conf_filter: if self.conf_percentile > 0.0 {
                ConfFilter::Percentile(self.conf_percentile)
            } else {
                ConfFilter::None
            },
            max_points: self.max_points,
            colmap_binary: self.colmap_binary,
            colmap_tracks: self.colmap_tracks.into(),
            seed,
            overwrite: self.overwrite,
            ..ExportOptions::default()
        };
        let written = match export::export_all_with(recon, &self.out, &opts, &mut test_pause()) {
            Ok(w) => w,
            Err(e) => {
                // The long run is done: its figures are still worth reading.
                eprint!("{}", summary.to_text_without_notes());
                let hint = if random_weights {
                    " (random weights predict arbitrary cameras; a real checkpoint is needed for usable exports)"
                } else {
                    ""
                };
                return Err(e.context(format!(
                    "exporting into {}: nothing was written{hint}",
                    self.out.display()
                )));
            }
        };
        for n in &written.notes {
            eprintln!("note: {n}");
        }
        summary.notes.extend(written.notes.iter().cloned());
        for r in &written.reclaimed {
            eprintln!("note: removed {r}, left beside the output by an interrupted run");
        }
        if let (Some(path), Some(tensors)) = (&self.dump, dump) {
            let mut meta = std::collections::BTreeMap::new();
            meta.insert("generator".into(), "davggt reconstruct".into());
            tensorfile::write_typed(path, &tensors, &meta)
                .with_context(|| format!("writing {}", path.display()))?;
        }
        let export_s = t.elapsed().as_secs_f64();
        summary.seconds.insert("export".into(), export_s);
        let t = std::time::Instant::now();
        // A picture to check the run by is worth a try, never a failed run. It opens an adapter
        // of its own (lavapipe is enough), whichever device the model ran on.
        let preview = match super::render::write_preview(&self.out, None) {
            Ok(name) => Some(name),
            Err(e) => {
                let note = format!("{} was not drawn: {e:#}", super::render::PREVIEW_FILE);
                eprintln!("note: {note}");
                summary.notes.push(note);
                None
            }
        };
        let preview_s = t.elapsed().as_secs_f64();
        summary.seconds.insert("preview".into(), preview_s);
        summary.total_seconds = match started {
            Some(t0) => t0.elapsed().as_secs_f64(),
            None => summary.total_seconds + export_s + preview_s,
        };
        let mut doc = serde_json::to_value(&summary).context("serialising the summary")?;
        doc["preview"] = preview.into();
        let doc = serde_json::to_string_pretty(&doc).context("serialising the summary")?;
        davggt::io::atomic::write_bytes(&self.out.join("summary.json"), doc.as_bytes())?;

        if self.json {
            println!("{doc}");
        } else {
            print!("{}", summary.to_text_without_notes());
            println!(
                "wrote {} file(s), {} point(s) to {}",
                written.files.len() + 1 + usize::from(preview.is_some()),
                written.points,
                self.out.display()
            );
        }
        Ok(())
    }
}

/// Debug builds only, for the interruption tests: `DAVGGT_TEST_EXPORT_PAUSE_MS=N` pauses the
/// export N ms after its first file, announcing it on stderr, so a test can signal the process
/// while the staging folder exists.
fn test_pause() -> impl FnMut(&Path) -> Result<()> {
    let pause_ms: Option<u64> = if cfg!(debug_assertions) {
        std::env::var("DAVGGT_TEST_EXPORT_PAUSE_MS")
            .ok()
            .and_then(|v| v.parse().ok())
    } else {
        None
    };
    let mut first = true;
    move |file: &Path| {
        if let Some(ms) = pause_ms
            && std::mem::take(&mut first)
        {
            eprintln!("test hook: export paused after {}", file.display());
            std::thread::sleep(std::time::Duration::from_millis(ms));
        }
        Ok(())
    }
}

/// Whether `path` can be created: its nearest existing ancestor must be a folder this user may
/// write in. Checked before the model runs, so a typo costs nothing.
pub fn check_creatable(path: &Path, flag: &str) -> Result<()> {
    let abs = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut anc = abs.parent();
    while let Some(p) = anc {
        if p.exists() {
            if !p.is_dir() {
                bail!(
                    "{flag} {}: cannot be created, {} is a file",
                    path.display(),
                    p.display()
                );
            }
            #[cfg(unix)]
            {
                use std::os::unix::ffi::OsStrExt;
                let c = std::ffi::CString::new(p.as_os_str().as_bytes())?;
                // SAFETY: a NUL-terminated path; access only reads it.
                if unsafe { libc::access(c.as_ptr(), libc::W_OK | libc::X_OK) } != 0 {
                    bail!(
                        "{flag} {}: cannot be created, {} is not writable",
                        path.display(),
                        p.display()
                    );
                }
            }
            return Ok(());
        }
        anc = p.parent();
    }
    Ok(())
}

fn check_out_dir(out: &Path, overwrite: bool) -> Result<()> {
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        bail!("output {} exists and is not a directory", out.display());
    }
    let non_empty = std::fs::read_dir(out)
        .with_context(|| format!("reading {}", out.display()))?
        .next()
        .is_some();
    if non_empty && !overwrite {
        bail!(
            "output directory {} exists and is not empty; pass --overwrite to replace it",
            out.display()
        );
    }
    Ok(())
}

/// The merged arrays under the names and shapes of the authors' merged outputs: cameras in
/// f64 (the alignment's own precision), maps in f32. One file of every frame, so it is built in
/// memory whatever the host budget.
fn dump_tensors<F: FrameRead>(
    r: &Reconstruction<F>,
) -> Result<Vec<(String, Vec<usize>, TensorData)>> {
    let n = r.frames.frame_count();
    let first = r.frames.read_frame(0)?;
    let (h, w) = (first.height, first.width);
    drop(first);
    let (mut intrinsic, mut depth, mut conf) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..n {
        let p = r.frames.read_frame(i)?;
        intrinsic.extend(p.camera.intrinsics.to_matrix().into_iter().flatten());
        depth.extend_from_slice(&p.depth);
        conf.extend_from_slice(&p.depth_conf);
    }
    let mut t = vec![
        (
            "extrinsic".to_string(),
            vec![n, 3, 4],
            TensorData::F64(
                r.chunking
                    .extrinsics_f64
                    .iter()
                    .flatten()
                    .flatten()
                    .copied()
                    .collect(),
            ),
        ),
        (
            "intrinsic".to_string(),
            vec![n, 3, 3],
            TensorData::F64(intrinsic),
        ),
        ("depth".to_string(), vec![n, h, w], TensorData::F32(depth)),
        (
            "depth_conf".to_string(),
            vec![n, h, w],
            TensorData::F32(conf),
        ),
    ];
    if let Some(s) = &r.chunking.similarity {
        t.push((
            "similarity".to_string(),
            vec![n, n],
            TensorData::F32(s.clone()),
        ));
    }
    Ok(t)
}
