//! `cargo bench --bench partition`: the code of `davggt bench partition`, with the fixture sets
//! from `$DAVGGT_FIXTURES/partition` when that is set.

use std::path::PathBuf;

use davggt::bench::partition::PartitionOptions;

fn main() -> anyhow::Result<()> {
    let mut opts = PartitionOptions::default();
    if let Some(base) = std::env::var_os("DAVGGT_FIXTURES") {
        opts.fixtures = PathBuf::from(base).join("partition");
    }
    davggt::bench::partition::run(&opts)
}
