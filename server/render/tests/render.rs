//! Rendering tests on whatever adapter this machine has (on CI: Mesa's lavapipe or llvmpipe).
//!
//! Golden images live in `tests/golden/`; regenerate them with `ATTUNE_BLESS=1 cargo test -p
//! attune-render` and look at them before committing. A failing comparison writes the frame and a
//! difference image to `target/golden-failures/`.

use std::path::PathBuf;
use std::sync::OnceLock;

use attune_render::{
    Camera, CameraPreset, Frame, Image, Legend, PointCloud, RenderError, Renderer, Shape, bench, linear_to_srgb,
    viridis_srgb, wgpu,
};

/// One renderer for the whole test binary, as in the server.
fn renderer() -> &'static Renderer {
    static R: OnceLock<Renderer> = OnceLock::new();
    R.get_or_init(|| match Renderer::new() {
        Ok(r) => {
            eprintln!("rendering with {} ({} samples)", r.adapter_info(), r.sample_count());
            r
        }
        Err(e) => panic!("these tests need a graphics adapter: {e}"),
    })
}

fn front() -> Camera {
    CameraPreset::Front.camera()
}

const W: u32 = 320;
const H: u32 = 180;

/// The study scene's shapes, no points.
fn scene() -> Frame {
    bench::tabletop_frame(0)
}

/// A point cloud over the bare table, with its legend.
fn cloud() -> Frame {
    let table = bench::tabletop_shapes().into_iter().take(5).collect();
    Frame { shapes: table, ..bench::tabletop_frame(1500) }
}

struct DiffStats {
    mean_abs: f64,
    far_fraction: f64,
    max: u8,
}

/// Per-channel mean absolute difference (in 0..255) and the share of pixels with any channel off
/// by more than 32.
fn diff(a: &Image, b: &Image) -> DiffStats {
    assert_eq!((a.width, a.height), (b.width, b.height), "sizes differ");
    let (mut sum, mut far, mut max) = (0u64, 0usize, 0u8);
    for (pa, pb) in a.rgba.chunks_exact(4).zip(b.rgba.chunks_exact(4)) {
        let d = (0..3).map(|k| pa[k].abs_diff(pb[k])).collect::<Vec<_>>();
        sum += d.iter().map(|&x| x as u64).sum::<u64>();
        let m = *d.iter().max().unwrap();
        max = max.max(m);
        if m > 32 {
            far += 1;
        }
    }
    let px = (a.width * a.height) as f64;
    DiffStats { mean_abs: sum as f64 / (px * 3.0), far_fraction: far as f64 / px, max }
}

fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

fn check_golden(name: &str, img: &Image) {
    let path = golden_dir().join(format!("{name}.png"));
    if std::env::var_os("ATTUNE_BLESS").is_some() {
        std::fs::create_dir_all(golden_dir()).unwrap();
        std::fs::write(&path, img.to_png().unwrap()).unwrap();
        eprintln!("blessed {}", path.display());
        return;
    }
    let bytes = std::fs::read(&path)
        .unwrap_or_else(|e| panic!("{}: {e}; run with ATTUNE_BLESS=1 to create it", path.display()));
    let want = Image::read_png(&bytes).unwrap();
    let d = diff(img, &want);
    let ok = d.mean_abs < 2.0 && d.far_fraction < 0.01;
    if !ok {
        let out = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/golden-failures");
        std::fs::create_dir_all(&out).unwrap();
        std::fs::write(out.join(format!("{name}.png")), img.to_png().unwrap()).unwrap();
        let delta = Image {
            width: img.width,
            height: img.height,
            rgba: img
                .rgba
                .chunks_exact(4)
                .zip(want.rgba.chunks_exact(4))
                .flat_map(|(a, b)| {
                    let m = (0..3).map(|k| a[k].abs_diff(b[k])).max().unwrap().saturating_mul(4);
                    [m, m, m, 255]
                })
                .collect(),
        };
        std::fs::write(out.join(format!("{name}-diff.png")), delta.to_png().unwrap()).unwrap();
        panic!(
            "{name} differs from its golden image: mean abs diff {:.3}/255 (limit 2), {:.3}% of pixels off by > 32 (limit 1%), max {}; \
             frame and diff written to {}, adapter {}",
            d.mean_abs,
            d.far_fraction * 100.0,
            d.max,
            out.display(),
            renderer().adapter_info()
        );
    }
}

#[test]
fn golden_scene_front() {
    check_golden("scene_front", &renderer().render(&scene(), &front(), W, H).unwrap());
}

#[test]
fn golden_scene_top() {
    check_golden("scene_top", &renderer().render(&scene(), &CameraPreset::Top.camera(), W, H).unwrap());
}

#[test]
fn golden_cloud_with_legend() {
    check_golden("cloud_legend", &renderer().render(&cloud(), &CameraPreset::Side.camera(), W, H).unwrap());
}

#[test]
fn camera_change_changes_the_image() {
    let r = renderer();
    let a = r.render(&scene(), &front(), W, H).unwrap();
    let b = r.render(&scene(), &Camera { yaw: front().yaw + 25.0, ..front() }, W, H).unwrap();
    let d = diff(&a, &b);
    assert!(d.far_fraction > 0.05, "only {:.3}% of pixels changed", d.far_fraction * 100.0);
}

#[test]
fn same_input_gives_the_same_image_across_sizes_and_threads() {
    let r = renderer();
    let a = r.render(&cloud(), &front(), W, H).unwrap();
    // Other sizes in between use other cached targets; the same size reuses its own.
    r.render(&cloud(), &front(), 200, 100).unwrap();
    let images: Vec<Image> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..3).map(|_| s.spawn(|| r.render(&cloud(), &front(), W, H).unwrap())).collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for img in images {
        let d = diff(&a, &img);
        assert!(d.max <= 1, "repeat render differs by up to {}", d.max);
    }
}

#[test]
fn empty_frame_is_the_background() {
    let bg = [0.2, 0.5, 0.9];
    let img = renderer().render(&Frame { background: bg, ..Frame::default() }, &front(), 64, 48).unwrap();
    assert_eq!(img.rgba.len(), 64 * 48 * 4);
    let want = bg.map(|c| (linear_to_srgb(c) * 255.0).round() as i32);
    for p in img.rgba.chunks_exact(4) {
        for k in 0..3 {
            assert!((p[k] as i32 - want[k]).abs() <= 1, "pixel {p:?}, want {want:?}");
        }
        assert_eq!(p[3], 255);
    }
}

#[test]
fn points_take_the_viridis_colour_of_their_value() {
    let r = renderer();
    let camera = Camera { target: [0.0, 0.0, 0.3], yaw: 0.0, pitch: 20.0, distance: 1.0, fov_y: 40.0 };
    for v in [0.0, 0.25, 0.5, 0.75, 1.0] {
        let frame = Frame {
            points: Some(PointCloud { positions: vec![[0.0, 0.0, 0.3]], values: vec![v], radius: 0.08 }),
            ..Frame::default()
        };
        let img = r.render(&frame, &camera, 64, 64).unwrap();
        let got = img.pixel(32, 32);
        let want = viridis_srgb(v).map(|c| (c * 255.0).round() as i32);
        for k in 0..3 {
            assert!((got[k] as i32 - want[k]).abs() <= 4, "value {v}: pixel {got:?}, viridis {want:?}");
        }
    }
}

#[test]
fn shapes_are_lit_and_coloured() {
    let frame = Frame {
        shapes: vec![Shape::Sphere { center: [0.0, 0.0, 0.3], radius: 0.2, color: [0.9, 0.1, 0.1] }],
        ..Frame::default()
    };
    let camera = Camera { target: [0.0, 0.0, 0.3], yaw: 0.0, pitch: 10.0, distance: 1.5, fov_y: 40.0 };
    let p = renderer().render(&frame, &camera, 64, 64).unwrap().pixel(32, 32);
    // Output is sRGB: linear 0.1 encodes to ~89, so "red" means red well above equal green and blue.
    assert!(p[0] > p[1] + 80 && p[1].abs_diff(p[2]) < 4, "{p:?}");
}

#[test]
fn shadow_darkens_the_ground_under_a_shape() {
    let ground = Shape::Box {
        center: [0.0, 0.0, -0.05],
        half_extents: [1.0, 1.0, 0.05],
        rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        color: [0.7; 3],
    };
    let ball = Shape::Sphere { center: [0.3, 0.0, 0.2], radius: 0.05, color: [0.2, 0.2, 0.9] };
    let top = Camera { target: [0.0, 0.0, 0.0], yaw: 0.0, pitch: 89.0, distance: 2.0, fov_y: 40.0 };
    let with = renderer()
        .render(&Frame { shapes: vec![ground.clone(), ball], ground_z: 0.0, ..Frame::default() }, &top, 128, 128)
        .unwrap();
    let without =
        renderer().render(&Frame { shapes: vec![ground], ground_z: 0.0, ..Frame::default() }, &top, 128, 128).unwrap();
    // Perspective shows the raised ball a little outwards of its shadow: at x = 0.26 m the ground
    // is in the shadow's soft edge, not behind the ball; far away it is untouched.
    let half = (top.vertical_fov(1.0).to_radians() / 2.0).tan(); // a square image widens fov_y
    let px = |x: f32| (64.0 + x / (2.0 * 2.0 * half) * 128.0) as u32;
    let (a, b) = (with.pixel(px(0.26), 64), without.pixel(px(0.26), 64));
    assert!(a[0] + 8 < b[0], "with ball {a:?}, without {b:?}");
    assert_eq!(with.pixel(px(-0.3), 64), without.pixel(px(-0.3), 64));
}

#[test]
fn legend_only_when_asked_for() {
    let r = renderer();
    let mut frame = cloud();
    let with = r.render(&frame, &front(), W, H).unwrap();
    frame.legend = None;
    let without = r.render(&frame, &front(), W, H).unwrap();
    let changed: Vec<(u32, u32)> = (0..H)
        .flat_map(|y| (0..W).map(move |x| (x, y)))
        .filter(|&(x, y)| with.pixel(x, y) != without.pixel(x, y))
        .collect();
    assert!(!changed.is_empty());
    assert!(changed.iter().all(|&(x, _)| x > W / 2), "legend drawn outside the right half");
    frame.legend = Some(Legend { title: String::new(), min_label: String::new(), max_label: String::new() });
    r.render(&frame, &front(), 16, 16).unwrap();
}

#[test]
fn jpeg_and_png_decode_to_the_right_size() {
    let img = renderer().render(&scene(), &front(), 200, 120).unwrap();
    let png = Image::read_png(&img.to_png().unwrap()).unwrap();
    assert_eq!(png, img);
    let jpeg = img.to_jpeg(80).unwrap();
    let mut dec = jpeg_decoder::Decoder::new(std::io::Cursor::new(&jpeg));
    let pixels = dec.decode().unwrap();
    let info = dec.info().unwrap();
    assert_eq!((info.width, info.height), (200, 120));
    assert_eq!(pixels.len(), 200 * 120 * 3);
    // Lossy but close: mean error small.
    let err: u64 = pixels
        .chunks_exact(3)
        .zip(img.rgba.chunks_exact(4))
        .map(|(j, p)| (0..3).map(|k| j[k].abs_diff(p[k]) as u64).sum::<u64>())
        .sum();
    assert!((err as f64 / (200.0 * 120.0 * 3.0)) < 6.0);
}

#[test]
fn bad_requests_are_errors() {
    let r = renderer();
    assert!(matches!(r.render(&scene(), &front(), 0, 10), Err(RenderError::InvalidSize { .. })));
    assert!(matches!(r.render(&scene(), &front(), 100_000, 10), Err(RenderError::InvalidSize { .. })));
    let bad = Frame {
        points: Some(PointCloud { positions: vec![[0.0; 3]; 2], values: vec![0.5], radius: 0.01 }),
        ..Frame::default()
    };
    assert!(matches!(r.render(&bad, &front(), 10, 10), Err(RenderError::InvalidFrame(_))));
    // Degenerate and non-finite shapes draw nothing rather than failing.
    let odd = Frame {
        shapes: vec![
            Shape::Capsule { a: [0.0; 3], b: [0.0; 3], radius: 0.0, color: [1.0; 3] },
            Shape::Box {
                center: [0.0; 3],
                half_extents: [0.0; 3],
                rotation: [[0.0; 3]; 3],
                color: [2.0, -1.0, f32::NAN],
            },
            Shape::Sphere { center: [f32::NAN; 3], radius: 1.0, color: [1.0; 3] },
            Shape::Glow { center: [0.0; 3], radius: 0.1, intensity: 5.0 },
        ],
        ..Frame::default()
    };
    r.render(&odd, &front(), 32, 32).unwrap();
}

#[test]
fn absent_backend_gives_no_adapter_with_the_install_hint() {
    for backends in [wgpu::Backends::METAL, wgpu::Backends::empty()] {
        match Renderer::with_backends(backends) {
            Err(RenderError::NoAdapter { hint }) => {
                assert!(hint.contains("libegl1 libegl-mesa0 libgl1-mesa-dri"), "{hint}");
                assert!(hint.contains("mesa-vulkan-drivers"), "{hint}");
            }
            other => panic!("expected NoAdapter, got {other:?}"),
        }
    }
}

#[test]
fn fxaa_softens_the_scenes_edges_and_nothing_else() {
    use attune_render::{Antialiasing, RendererOptions};
    let with = |antialiasing| {
        let backends = RendererOptions::from_env().backends;
        Renderer::with_options(RendererOptions { backends, antialiasing }).unwrap()
    };
    let (plain, smoothed) = (with(Antialiasing::Off), with(Antialiasing::Fxaa));
    assert_eq!(plain.antialiasing(), Antialiasing::Off);
    assert_eq!((smoothed.antialiasing(), smoothed.sample_count()), (Antialiasing::Fxaa, 1));
    let (a, b) = (plain.render(&scene(), &front(), W, H).unwrap(), smoothed.render(&scene(), &front(), W, H).unwrap());
    let changed: Vec<usize> =
        (0..a.rgba.len() / 4).filter(|&i| a.rgba[i * 4..i * 4 + 3] != b.rgba[i * 4..i * 4 + 3]).collect();
    let share = changed.len() as f64 / (W * H) as f64;
    assert!(share > 0.005 && share < 0.25, "edges only: {:.1}% of pixels changed", share * 100.0);
    // what changed lies on an edge of the unsmoothed frame: a neighbour differs from it clearly
    let px = |img: &Image, x: i64, y: i64| img.pixel(x.clamp(0, W as i64 - 1) as u32, y.clamp(0, H as i64 - 1) as u32);
    let on_edge = changed
        .iter()
        .filter(|&&i| {
            let (x, y) = ((i % W as usize) as i64, (i / W as usize) as i64);
            let p = px(&a, x, y);
            [(-1, -1), (1, -1), (-1, 1), (1, 1), (0, 1), (1, 0), (0, -1), (-1, 0)]
                .iter()
                .any(|&(dx, dy)| (0..3).any(|k| px(&a, x + dx, y + dy)[k].abs_diff(p[k]) > 8))
        })
        .count();
    assert_eq!(on_edge, changed.len(), "FXAA changed pixels away from any edge");
    let d = diff(&a, &b);
    assert!(d.mean_abs < 2.0, "a soft touch overall: mean difference {:.2}/255", d.mean_abs);
    // a CPU rasteriser's default: FXAA on every frame, a query's states and point clouds alike
    if renderer().is_software() {
        assert_eq!(renderer().antialiasing(), Antialiasing::Fxaa);
        assert_eq!(renderer().render(&scene(), &front(), W, H).unwrap().rgba, b.rgba, "states are smoothed");
        let side = CameraPreset::Side.camera();
        let (cloud_default, cloud_plain, cloud_smoothed) = (
            renderer().render(&cloud(), &side, W, H).unwrap(),
            plain.render(&cloud(), &side, W, H).unwrap(),
            smoothed.render(&cloud(), &side, W, H).unwrap(),
        );
        assert_ne!(cloud_default.rgba, cloud_plain.rgba, "point clouds are smoothed too");
        assert_eq!(cloud_default.rgba, cloud_smoothed.rgba);
    }
}
