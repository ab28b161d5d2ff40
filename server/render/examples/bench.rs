//! Frame-time benchmark: the tabletop scene with a point cloud, render + readback, JPEG, PNG.
//!
//! `cargo run --release -p attune-render --example bench -- [points] [frames] [width] [height]`
//! (defaults 8000 points, 100 frames, 960x540). `WGPU_BACKEND=gl` or `=vulkan` forces a backend.
//! `ATTUNE_BENCH_OUT=dir` also writes one frame from each preset as PNG there.

use attune_render::{CameraPreset, Renderer, bench};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<u32> = std::env::args().skip(1).map(|a| a.parse()).collect::<Result<_, _>>()?;
    let arg = |i: usize, d: u32| args.get(i).copied().unwrap_or(d);
    let (points, frames, width, height) = (arg(0, 8000), arg(1, 100), arg(2, 960), arg(3, 540));
    let t = std::time::Instant::now();
    let renderer = Renderer::new()?;
    println!("renderer ready in {:.0} ms", t.elapsed().as_secs_f64() * 1e3);
    let frame = bench::tabletop_frame(points as usize);
    println!("{} shapes, {points} points, {width}x{height}, {} samples", frame.shapes.len(), renderer.sample_count());
    if let Ok(dir) = std::env::var("ATTUNE_BENCH_OUT") {
        for name in CameraPreset::ALL {
            let img = renderer.render(&frame, &name.camera(), width, height)?;
            std::fs::write(format!("{dir}/{name}.png"), img.to_png()?)?;
        }
    }
    println!("{}", bench::frame_times(&renderer, &frame, width, height, frames as usize)?);
    Ok(())
}
