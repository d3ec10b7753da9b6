//! `davggt inspect <weights.safetensors>`: what a checkpoint holds and whether it is VGGT-1B.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::Result;
use davggt::model::Config;
use davggt::model::weights::{WeightFile, compare, expected_keys, is_ignored_key};

#[derive(clap::Args)]
pub struct Args {
    /// The checkpoint (safetensors, official key names).
    weights: PathBuf,
    /// Compare against this model description (`vggt-golden-config/1`) instead of VGGT-1B.
    #[arg(long)]
    config: Option<PathBuf>,
}

pub fn run(a: Args) -> Result<()> {
    let f = WeightFile::open(&a.weights)?;
    let mut per_module: BTreeMap<String, (usize, usize)> = BTreeMap::new();
    let mut dtypes: BTreeMap<String, usize> = BTreeMap::new();
    let mut total = 0usize;
    for (name, e) in &f.entries {
        let n: usize = e.shape.iter().product();
        total += n;
        let top = name.split('.').next().unwrap_or("").to_string();
        let m = per_module.entry(top).or_default();
        m.0 += 1;
        m.1 += n;
        *dtypes.entry(e.dtype.clone()).or_default() += 1;
    }
    println!("file:        {}", a.weights.display());
    println!("tensors:     {}", f.entries.len());
    println!("parameters:  {total}");
    println!("per top-level module:");
    for (m, (t, n)) in &per_module {
        println!("  {m:<14} {t:>5} tensors {n:>14} parameters");
    }
    let d: Vec<String> = dtypes.iter().map(|(k, v)| format!("{k} ×{v}")).collect();
    println!("dtypes:      {}", d.join(", "));
    let (label, cfg) = match &a.config {
        Some(p) => (p.display().to_string(), Config::from_json_file(p)?),
        None => ("VGGT-1B".to_string(), Config::vggt_1b()),
    };
    let expected = expected_keys(&cfg);
    let m = compare(&f, &expected);
    let track_expected = expected.iter().filter(|s| is_ignored_key(&s.name)).count();
    let track_have = f.entries.keys().filter(|k| is_ignored_key(k)).count();
    if m.is_empty() {
        println!("matches {label}: yes");
        if track_expected > 0 && track_have < track_expected {
            println!(
                "  (track head: {track_have} of {track_expected} tensors; it is not used by inference)"
            );
        }
    } else {
        println!("matches {label}: no\n{m}");
        anyhow::bail!("{} does not match {label}", a.weights.display());
    }
    Ok(())
}
