//! The sweep at small scale: scenarios drawn from a seed, run headless, the figures written; two
//! shards merged give the sweep run whole, byte for byte.

use armsight::sweep::{self, Shard, SweepOptions};

fn options(out: &std::path::Path, shard: Shard) -> SweepOptions {
    SweepOptions {
        count: 3,
        seed: 5,
        duration: 1.0,
        shard,
        out: out.to_path_buf(),
        robot: None,
        progress: false,
    }
}

#[test]
fn two_shards_merged_are_the_sweep_run_whole() {
    let base = std::env::temp_dir().join(format!("armsight-sweep-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let whole = sweep::run(&options(&base.join("whole"), Shard::WHOLE)).expect("the sweep runs");
    assert_eq!(whole.len(), 3);
    for (i, row) in whole.iter().enumerate() {
        assert_eq!(row.index, i);
        let run = base.join("whole/runs").join(format!("{i:04}"));
        for file in ["scenario.ron", "summary.json", "timeseries.csv"] {
            assert!(run.join(file).is_file(), "{}", run.join(file).display());
        }
    }
    let parts: Vec<_> = (0..2)
        .map(|i| {
            let dir = base.join(format!("shard{i}"));
            let rows = sweep::run(&options(&dir, Shard { index: i, count: 2 })).unwrap();
            assert_eq!(rows.len(), [2, 1][i]);
            dir
        })
        .collect();
    sweep::merge(&parts, &base.join("merged")).expect("merges");
    let read = |d: &str| std::fs::read_to_string(base.join(d).join("sweep.csv")).unwrap();
    assert_eq!(read("merged"), read("whole"));
    let md = std::fs::read_to_string(base.join("merged/sweep.md")).unwrap();
    assert!(
        md.contains("| j2_mean_rad | 3 |") || md.contains("median"),
        "{md}"
    );
    // Every scenario estimates joint3, and its sigma's cover is tabled over their frames.
    assert!(md.contains("## The estimate's sigma"), "{md}");
    assert!(md.contains("| j3 | 3 | "), "{md}");
    let _ = std::fs::remove_dir_all(&base);
}
