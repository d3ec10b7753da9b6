//! `davggt bench model`.

pub fn run() -> anyhow::Result<()> {
    anyhow::bail!("`davggt bench model` is not implemented yet")
}
