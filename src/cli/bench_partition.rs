//! `davggt bench partition`: [`davggt::bench::partition`], with the fixture sets from
//! `$DAVGGT_FIXTURES/partition` when that is set.

use std::path::PathBuf;

use davggt::bench::partition::PartitionOptions;

pub fn run() -> anyhow::Result<()> {
    let mut opts = PartitionOptions {
        gpu: super::device::gpu_options(None).unwrap_or_default(),
        ..Default::default()
    };
    if let Some(base) = std::env::var_os("DAVGGT_FIXTURES") {
        opts.fixtures = PathBuf::from(base).join("partition");
    }
    davggt::bench::partition::run(&opts)
}
