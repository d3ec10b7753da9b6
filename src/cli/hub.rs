//! The Hugging Face Hub as the environment describes it, the variables the Python tools read:
//! `HF_HOME` (the cache is `$HF_HOME/hub`, its token file `$HF_HOME/token`), `HF_ENDPOINT`,
//! `HF_TOKEN`, `HF_HUB_OFFLINE`; and a download's line and progress bar on stderr.

use std::path::PathBuf;

use anyhow::Result;
use davggt::io::hub::{self, DEFAULT_ENDPOINT, DownloadEvent, HubAccess, HubFile};

/// The access the environment gives.
pub fn access_from_env() -> HubAccess {
    let cache = hf_hub::Cache::from_env();
    let var = |name: &str| std::env::var(name).ok().filter(|v| !v.trim().is_empty());
    let endpoint = var("HF_ENDPOINT")
        .map(|e| e.trim().trim_end_matches('/').to_string())
        .unwrap_or_else(|| DEFAULT_ENDPOINT.to_string());
    let token = var("HF_TOKEN")
        .map(|t| t.trim().to_string())
        .or_else(|| cache.token());
    // The values huggingface_hub takes as true.
    let offline = var("HF_HUB_OFFLINE").is_some_and(|v| {
        matches!(
            v.trim().to_ascii_uppercase().as_str(),
            "1" | "ON" | "YES" | "TRUE"
        )
    });
    HubAccess {
        endpoint,
        cache_dir: cache.path().clone(),
        token,
        offline,
    }
}

/// `file`'s local path (cached, else downloaded with a line and a bar on stderr).
pub fn fetch(file: &HubFile) -> Result<PathBuf> {
    let access = access_from_env();
    let mut bar: Option<indicatif::ProgressBar> = None;
    let got = hub::fetch(&access, file, &mut |e| match e {
        DownloadEvent::Started {
            file,
            size,
            resumed_at,
            into,
        } => {
            let resume = if resumed_at > 0 {
                format!(", resuming after {}", human_bytes(resumed_at))
            } else {
                String::new()
            };
            eprintln!(
                "downloading {} {} ({}{resume}) into {}",
                file.repo,
                file.file,
                human_bytes(size),
                into.display()
            );
            // Drawn only when stderr is a terminal (indicatif hides it otherwise).
            let b = indicatif::ProgressBar::with_draw_target(
                Some(size),
                indicatif::ProgressDrawTarget::stderr(),
            );
            if let Ok(style) = indicatif::ProgressStyle::with_template(
                "[{bar:30}] {decimal_bytes}/{decimal_total_bytes} {decimal_bytes_per_sec} eta {eta}",
            ) {
                b.set_style(style.progress_chars("=> "));
            }
            bar = Some(b);
        }
        DownloadEvent::Advanced { done } => {
            if let Some(b) = &bar {
                b.set_position(done);
            }
        }
        DownloadEvent::Finished => {}
    });
    // Cleared whether or not the download completed, so that what follows (the run, or the
    // error saying how far it got) starts on a line of its own.
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    got
}

/// `5.03 GB`, `35.7 MB`: decimal units, as the Hub shows sizes.
pub fn human_bytes(n: u64) -> String {
    let x = n as f64;
    if x >= 1e9 {
        format!("{:.2} GB", x / 1e9)
    } else if x >= 1e6 {
        format!("{:.1} MB", x / 1e6)
    } else if x >= 1e3 {
        format!("{:.1} kB", x / 1e3)
    } else {
        format!("{n} B")
    }
}
