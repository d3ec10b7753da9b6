//! Frames for `scripts/soak.sh`: `N` PNGs cut from the sample photos, each a crop of 55–100% of
//! each side at a seeded random offset, so every frame differs and their shapes vary.
//! Run: `cargo run --release --example soak_frames -- SRC_DIR OUT_DIR N SEED`.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() -> anyhow::Result<()> {
    let a: Vec<String> = std::env::args().skip(1).collect();
    let [src, out, n, seed] = a.as_slice() else {
        anyhow::bail!("usage: soak_frames SRC_DIR OUT_DIR N SEED");
    };
    let mut photos: Vec<_> = std::fs::read_dir(src)?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<_, _>>()?;
    photos.retain(|p| p.extension().is_some_and(|e| e == "png"));
    photos.sort();
    anyhow::ensure!(!photos.is_empty(), "no PNG in {src}");
    let images: Vec<_> = photos
        .iter()
        .map(|p| image::open(p).map(|i| i.to_rgb8()))
        .collect::<Result<_, _>>()?;
    std::fs::create_dir_all(out)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed.parse()?);
    for i in 0..n.parse::<usize>()? {
        let img = &images[rng.random_range(0..images.len())];
        let (w, h) = img.dimensions();
        let cw = w * rng.random_range(55..=100) / 100;
        let ch = h * rng.random_range(55..=100) / 100;
        let (x, y) = (rng.random_range(0..=w - cw), rng.random_range(0..=h - ch));
        let crop = image::imageops::crop_imm(img, x, y, cw, ch).to_image();
        crop.save(std::path::Path::new(out).join(format!("{i:05}.png")))?;
    }
    Ok(())
}
