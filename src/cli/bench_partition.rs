//! `davggt bench partition`.

pub fn run() -> anyhow::Result<()> {
    anyhow::bail!("`davggt bench partition` is not implemented yet")
}
