//! `davggt bench kernels`.

pub fn run() -> anyhow::Result<()> {
    anyhow::bail!("`davggt bench kernels` is not implemented yet")
}
