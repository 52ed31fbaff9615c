//! Adapter throughput: EgoDex HDF5 → MCAP, in frames per second, against a baseline measured in
//! the same run (reading every dataset of the file raw with HDF5, no conversion: the I/O floor).
//!
//! Run: `cargo bench -p hoiprior-datasets --bench adapters [-- FRAMES]` (default 1800 frames =
//! one minute of EgoDex at 30 Hz). Prints a table and one JSON line.

use hoiprior_datasets::fixtures::{EgodexFixture, write_egodex};
use hoiprior_datasets::{egodex, mcap_io};
use std::time::{Duration, Instant};

fn median_time(reps: usize, mut f: impl FnMut()) -> Duration {
    f(); // warm-up (page cache, allocator)
    let mut v: Vec<Duration> = (0..reps)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .collect();
    v.sort();
    v[v.len() / 2]
}

fn raw_read_all(path: &std::path::Path) -> usize {
    let f = hdf5::File::open(path).expect("open");
    let mut n = 0;
    for g in ["transforms", "confidences"] {
        let group = f.group(g).expect("group");
        for name in group.member_names().expect("names") {
            let v: Vec<f32> = group.dataset(&name).expect("ds").read_raw().expect("read");
            n += v.len();
        }
    }
    n
}

fn main() {
    let frames: usize = std::env::args().skip(1).find_map(|a| a.parse().ok()).unwrap_or(1800);
    let reps = 7;
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("bench_task");
    std::fs::create_dir_all(&dir).expect("mkdir");
    let path = dir.join("0.hdf5");
    write_egodex(&path, &EgodexFixture { frames, ..Default::default() }).expect("fixture");
    let out = tmp.path().join("0.mcap");

    let baseline = median_time(reps, || {
        std::hint::black_box(raw_read_all(&path));
    });
    let read = median_time(reps, || {
        std::hint::black_box(egodex::read(&path).expect("read"));
    });
    let loaded = egodex::read(&path).expect("read");
    let write = median_time(reps, || {
        let mut buf = std::io::Cursor::new(Vec::new());
        mcap_io::write_episode(&loaded, &mut buf, &out).expect("write");
        std::hint::black_box(buf);
    });
    let convert = median_time(reps, || {
        let l = egodex::read(&path).expect("read");
        mcap_io::write_episode_file(&l, &out).expect("write");
    });
    let stream = median_time(reps, || {
        let rec = mcap_io::McapEpisode::open(&out).expect("open");
        let mut n = 0;
        for f in rec.frames() {
            std::hint::black_box(f.expect("frame"));
            n += 1;
        }
        assert_eq!(n, frames);
    });
    let fps = |d: Duration| frames as f64 / d.as_secs_f64();
    println!("EgoDex HDF5 → MCAP, {frames} frames, median of {reps} runs (one core)");
    println!("{:<40} {:>10} {:>14} {:>12}", "step", "ms", "frames/s", "× baseline");
    for (name, d) in [
        ("baseline: raw HDF5 read of all datasets", baseline),
        ("egodex::read (parse, validate, z-up)", read),
        ("mcap write (in memory)", write),
        ("convert: read + write file", convert),
        ("mcap stream read (all frames)", stream),
    ] {
        println!("{name:<40} {:>10.2} {:>14.0} {:>12.2}", d.as_secs_f64() * 1e3, fps(d), d.as_secs_f64() / baseline.as_secs_f64());
    }
    let size = std::fs::metadata(&out).map(|m| m.len()).unwrap_or(0);
    println!("mcap size: {:.1} KiB ({:.0} B/frame)", size as f64 / 1024.0, size as f64 / frames as f64);
    println!(
        "{{\"bench\":\"egodex_to_mcap\",\"frames\":{frames},\"baseline_fps\":{:.0},\"read_fps\":{:.0},\"write_fps\":{:.0},\"convert_fps\":{:.0},\"stream_fps\":{:.0},\"convert_vs_baseline\":{:.3}}}",
        fps(baseline),
        fps(read),
        fps(write),
        fps(convert),
        fps(stream),
        convert.as_secs_f64() / baseline.as_secs_f64()
    );
}
