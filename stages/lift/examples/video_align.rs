use hoiprior_lift::source::{FrameSource, McapFrames, VideoFrames};
fn main() {
    let path = std::path::PathBuf::from(std::env::args().nth(1).unwrap());
    let loaded = hoiprior_datasets::load_episode(&path).unwrap();
    let mut src = McapFrames::open(&path, loaded.episode.timestamps_ns.clone()).unwrap();
    let mut vs = VideoFrames::new(std::path::Path::new(&std::env::args().nth(2).unwrap()), 320, 240).unwrap();
    vs.prepare(&(20..50).collect::<Vec<_>>()).unwrap();
    for f in [25usize, 40] {
        let v = vs.rgb(f).unwrap().unwrap();
        for g in f - 2..=f + 2 {
            let m = src.rgb(g).unwrap().unwrap();
            let d: f64 = v.data.iter().zip(&m.data).map(|(a, b)| (*a as f64 - *b as f64).abs()).sum::<f64>() / v.data.len() as f64;
            println!("video {f} vs png {g}: {d:.2}");
        }
    }
}
