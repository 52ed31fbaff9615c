use hoiprior_lift::depth::MvsConfig;
use hoiprior_lift::geometry::Pinhole;
use hoiprior_lift::provider::{DepthProvider, DepthRequest, MvsDepth};
use hoiprior_lift::source::{FrameSource, McapFrames, VideoFrames};
use nalgebra::Vector3;
fn main() {
    let path = std::path::PathBuf::from(std::env::args().nth(1).unwrap());
    let frame: usize = std::env::args().nth(2).unwrap().parse().unwrap();
    let video = std::env::args().nth(3).unwrap();
    let loaded = hoiprior_datasets::load_episode(&path).unwrap();
    let ep = &loaded.episode;
    let k = Pinhole::from_calibration(&ep.meta.cameras[0]);
    let mut src = McapFrames::open(&path, ep.timestamps_ns.clone()).unwrap();
    let mut vs = VideoFrames::new(std::path::Path::new(if video == "png" { "/tmp/le2/synthetic/0.mp4" } else { &video }), 320, 240).unwrap();
    let window: Vec<(usize, nalgebra::Isometry3<f64>)> =
        (frame.saturating_sub(45)..=frame).map(|f| (f, hoiprior_core::frames::iso_from_pose(&ep.camera_poses[f].unwrap()))).collect();
    let tips: Vec<Vector3<f64>> = [4, 8, 12, 16, 20].iter().map(|&i| Vector3::from(ep.right[frame].keypoints[i].unwrap())).collect();
    let r: usize = std::env::var("R").map(|v| v.parse().unwrap()).unwrap_or(4);
    let mb: f64 = std::env::var("MB").map(|v| v.parse().unwrap()).unwrap_or(0.06);
    let mut mvs = MvsDepth::new(MvsConfig { window: r, max_baseline_m: mb, ..MvsConfig::default() });
    let mut depths = Vec::new();
    for i in 0..10 {
        let w = window[i * (window.len() - 1) / 9];
        let req = DepthRequest { frame: w.0, k: &k, world_from_camera: w.1, window: &window, anchors: &tips };
        depths.push((w.0, w.1, if video == "png" { mvs.depth(&req, &mut src).unwrap() } else { mvs.depth(&req, &mut vs).unwrap() }));
    }
    let stats = |depths: &[(usize, nalgebra::Isometry3<f64>, hoiprior_lift::image::Depth)], src: &mut McapFrames| {
        for (f, _, d) in depths {
            let truth = src.depth(*f).unwrap().unwrap();
            let m = src.read_mask(*f);
            let mut errs = Vec::new();
            let mut obj = 0;
            for i in 0..d.data.len() {
                if m[i] == 10 { obj += 1; }
                if d.data[i] > 0.0 && truth.data[i] > 0.0 && m[i] == 10 {
                    errs.push((d.data[i] - truth.data[i]).abs());
                }
            }
            errs.sort_by(f32::total_cmp);
            let n = errs.len();
            if n > 0 {
                println!("frame {f}: object px {obj}, valid {n}, median {:.4}, p90 {:.4}", errs[n / 2], errs[n * 9 / 10]);
            } else {
                println!("frame {f}: object px {obj}, none valid");
            }
        }
    };
    stats(&depths, &mut src);
    hoiprior_lift::consistency_filter(&k, &mut depths, 2, 0.01);
    println!("after consistency");
    stats(&depths, &mut src);
}
