//! The viewer (`examples/viewer.rs`, compiled into this test) under Xvfb, validation and
//! synchronization validation on: its first frame, read from the swapchain image before it
//! is presented, equals esvo's headless render of the same camera within 2/255. Also the
//! fly camera's arithmetic.
//!
//! Without an `Xvfb` program the window test says so and passes, unless
//! `ESVO_REQUIRE_XVFB=1` (scripts/test sets it, so CI runs it).

// GPU tests: the Vulkan renderer is behind the `vulkan` feature.
#![cfg(feature = "vulkan")]

#[path = "../../examples/viewer.rs"]
#[allow(dead_code)]
mod viewer_example;

use crate::common::gpu as gpu_common;
use esvo::format::{build, BuildOptions};
use esvo::render::{render_to_rgba8, GpuScene};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use viewer_example::{Options, SceneChoice};

/// An X server of its own, killed when dropped.
struct Xvfb {
    child: Child,
    display: String,
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts Xvfb on a free display number; `None` when there is no Xvfb program.
fn start_xvfb() -> Option<Xvfb> {
    let base = 100 + std::process::id() % 400;
    for n in base..base + 8 {
        if Path::new(&format!("/tmp/.X11-unix/X{n}")).exists()
            || Path::new(&format!("/tmp/.X{n}-lock")).exists()
        {
            continue;
        }
        let display = format!(":{n}");
        let spawned = Command::new("Xvfb")
            .args([display.as_str(), "-screen", "0", "320x240x24", "-nolisten", "tcp"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn();
        let mut child = match spawned {
            Ok(c) => c,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None,
            Err(e) => panic!("starting Xvfb: {e}"),
        };
        let start = Instant::now();
        while start.elapsed() < Duration::from_secs(20) {
            if Path::new(&format!("/tmp/.X11-unix/X{n}")).exists() {
                return Some(Xvfb { child, display });
            }
            if child.try_wait().ok().flatten().is_some() {
                break; // taken meanwhile: the next number
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let _ = child.kill();
        let _ = child.wait();
    }
    panic!("Xvfb did not start on any of displays :{base}..:{}", base + 7);
}

#[test]
fn first_frame_under_xvfb_equals_the_headless_render() {
    let Some(x) = start_xvfb() else {
        assert!(
            std::env::var_os("ESVO_REQUIRE_XVFB").is_none(),
            "ESVO_REQUIRE_XVFB is set but there is no Xvfb program (scripts/setup installs xvfb)"
        );
        eprintln!("skipped: no Xvfb program (install xvfb to run the viewer test)");
        return;
    };
    let (w, h) = (160, 120);
    let dir = tempfile::tempdir().expect("temp dir");
    let shot = dir.path().join("viewer.png");
    let options = Options {
        display: Some(x.display.clone()),
        width: w,
        height: h,
        scene: SceneChoice::Builtin("default".into(), 6),
        camera: None,
        frames: Some(3),
        screenshot: Some(shot.clone()),
        validation: true,
    };
    let report = viewer_example::run(&options).expect("the viewer runs under Xvfb");
    assert!(report.messages.is_empty(), "validation messages: {:#?}", report.messages);
    assert_eq!((report.width, report.height, report.frames), (w, h, 3));
    assert!(report.hud.contains("Mrays/s") && report.hud.contains("iterations"), "HUD: {}", report.hud);

    // The same camera and settings through esvo's own device, headless.
    let ctx = gpu_common::context();
    let source = esvo::scene::by_name("default", 6).expect("scene");
    let octree =
        build(source.as_ref(), &BuildOptions { cube: source.cube(), ..Default::default() }).expect("build");
    let scene = GpuScene::upload(&ctx, &octree).expect("upload");
    assert_eq!(report.first_settings.camera, source.camera(), "the first frame uses the scene's camera");
    let headless = render_to_rgba8(&ctx, &scene, &report.first_settings, w, h).expect("headless render");
    gpu_common::assert_clean(&ctx);
    let diff = report.first_frame.iter().zip(&headless.rgba).map(|(a, b)| a.abs_diff(*b)).max();
    assert_eq!(report.first_frame.len(), headless.rgba.len());
    assert!(
        diff.is_some_and(|d| d <= 2),
        "the swapchain frame differs from the headless one by {diff:?}/255"
    );
    let colours: std::collections::HashSet<_> =
        headless.rgba.chunks_exact(4).map(|p| [p[0], p[1], p[2]]).collect();
    assert!(colours.len() > 20, "a blank frame ({} colours)", colours.len());

    // --screenshot wrote that frame.
    let png = image::open(&shot).expect("the screenshot PNG").to_rgba8();
    assert_eq!(png.dimensions(), (w, h));
    assert_eq!(png.into_raw(), report.first_frame, "the PNG is the first frame");
}

#[test]
fn the_fly_camera_moves_and_turns_about_the_eye() {
    use x11_dl::keysym::{XK_d, XK_w};
    let start = esvo::render::Camera::new(glam::Vec3::ZERO, glam::Vec3::new(0.0, 0.0, -2.0));
    let mut input = viewer_example::Input::default();
    // No input: the camera is exactly what it was.
    let mut cam = start;
    viewer_example::fly(&mut cam, &mut input, 0.5, 1.0);
    assert_eq!(cam, start);
    // W for 1 s at scale 2 moves 1 unit forward, eye and target together.
    input.key(XK_w, true);
    viewer_example::fly(&mut cam, &mut input, 1.0, 2.0);
    assert!((cam.eye - glam::Vec3::new(0.0, 0.0, -1.0)).length() < 1e-5, "eye {:?}", cam.eye);
    assert!((cam.target - glam::Vec3::new(0.0, 0.0, -3.0)).length() < 1e-5, "target {:?}", cam.target);
    input.key(XK_w, false);
    input.key(XK_d, true);
    viewer_example::fly(&mut cam, &mut input, 1.0, 2.0);
    assert!((cam.eye - glam::Vec3::new(1.0, 0.0, -1.0)).length() < 1e-5, "D moves right: {:?}", cam.eye);
    input.key(XK_d, false);
    // 450 px of mouse movement to the right turns the view 90 degrees right, the distance kept.
    input.look = (450.0, 0.0);
    let eye = cam.eye;
    viewer_example::fly(&mut cam, &mut input, 0.016, 2.0);
    assert_eq!(cam.eye, eye, "looking does not move the eye");
    let dir = cam.target - cam.eye;
    assert!((dir.length() - 2.0).abs() < 1e-4, "distance {}", dir.length());
    assert!((dir.normalize() - glam::Vec3::X).length() < 1e-4, "now looking along {dir:?}");
}
