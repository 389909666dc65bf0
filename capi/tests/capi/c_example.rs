//! `examples/render.c` compiled with the system's C compiler against `libesvo_capi.so` and
//! run on the Vulkan driver here (lavapipe), with the validation layer when
//! `ESVO_VALIDATION=1`: its PNG equals the frame of `esvo render` within 1/255.

use super::{default_scene_file, max_difference, read_png, target_dir};
use esvo::gpu::{ContextOptions, GpuContext};
use esvo::render::{FrameSettings, GpuScene, Renderer};
use std::path::{Path, PathBuf};
use std::process::Command;

const W: u32 = 160;
const H: u32 = 120;

fn compile_example(out_dir: &Path) -> PathBuf {
    let crate_dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    // `cargo build` puts the library in the target folder; `cargo test` leaves it in `deps/`.
    let target = target_dir();
    let lib_dir = [target.clone(), target.join("deps")]
        .into_iter()
        .find(|d| d.join("libesvo_capi.so").is_file())
        .unwrap_or_else(|| panic!("no libesvo_capi.so in {} or its deps/", target.display()));
    let exe = out_dir.join("render");
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let out = Command::new(&cc)
        .args([
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Wno-missing-field-initializers",
            "-Werror",
            "-pedantic",
            "-O1",
        ])
        .arg("-I")
        .arg(crate_dir.join("include"))
        .arg(crate_dir.join("examples/render.c"))
        .arg("-o")
        .arg(&exe)
        .arg(format!("-L{}", lib_dir.display()))
        .arg(format!("-Wl,-rpath,{}", lib_dir.display()))
        .args(["-lesvo_capi", "-lvulkan"])
        .output()
        .unwrap_or_else(|e| panic!("running the C compiler `{cc}`: {e}"));
    assert!(out.status.success(), "compiling render.c failed:\n{}", String::from_utf8_lossy(&out.stderr));
    exe
}

fn run(exe: &Path, args: &[&str]) {
    let out = Command::new(exe).args(args).env("XDG_RUNTIME_DIR", "/tmp").output().expect("run render");
    assert!(
        out.status.success(),
        "render {args:?} failed ({}):\n{}{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The frame `esvo render` produces for the file: its own context, the scene's camera, the
/// default settings (the same calls as `src/cli/render.rs`).
fn rust_reference(scene_file: &Path) -> Vec<u8> {
    let octree = esvo::format::file::load(scene_file).expect("load");
    let ctx = GpuContext::new(&ContextOptions::default()).expect("context");
    let scene = GpuScene::upload(&ctx, &octree).expect("upload");
    let camera = esvo::scene::by_name("default", 6).expect("scene").camera();
    let mut settings = FrameSettings::new(camera);
    settings.lighting.ao_rays = 4;
    let mut renderer = Renderer::new(&ctx, &scene, W, H, 4).expect("renderer");
    let frame = renderer.render(&scene, &settings).expect("render");
    assert!(ctx.take_validation_messages().is_empty(), "validation messages in the reference render");
    frame.rgba
}

/// `esvo render FILE --size WxH`, when the program is built (scripts/test builds it first and
/// sets ESVO_CAPI_REQUIRE_CLI=1 so that it cannot be skipped there).
fn cli_reference(scene_file: &Path, dir: &Path) -> Option<Vec<u8>> {
    let esvo = target_dir().join("esvo");
    if !esvo.is_file() {
        assert!(
            std::env::var_os("ESVO_CAPI_REQUIRE_CLI").is_none(),
            "{} is missing (build it with `cargo build`)",
            esvo.display()
        );
        eprintln!("note: {} is not built; comparing with the library's render only", esvo.display());
        return None;
    }
    let png = dir.join("cli.png");
    let out = Command::new(&esvo)
        .arg("render")
        .arg(scene_file)
        .arg("-o")
        .arg(&png)
        .arg("--size")
        .arg(format!("{W}x{H}"))
        .env("XDG_RUNTIME_DIR", "/tmp")
        .output()
        .expect("run esvo render");
    assert!(out.status.success(), "esvo render failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let (w, h, rgba) = read_png(&png);
    assert_eq!((w, h), (W, H));
    Some(rgba)
}

#[test]
fn c_example_renders_what_esvo_render_renders() {
    let dir = tempfile::tempdir().expect("temp dir");
    let exe = compile_example(dir.path());
    let scene = default_scene_file(dir.path());
    let scene_arg = scene.to_str().expect("UTF-8 temp path");
    let size = [W.to_string(), H.to_string()];
    let outputs = [
        ("borrowed", vec![scene_arg]),
        ("builtin", vec!["--scene", "default:6"]),
        ("standalone", vec!["--standalone", scene_arg]),
    ];
    let reference = rust_reference(&scene);
    let cli = cli_reference(&scene, dir.path());
    if let Some(cli) = &cli {
        assert!(max_difference(cli, &reference) <= 1, "esvo render and the library disagree");
    }
    let lit = reference.chunks(4).filter(|p| p[..3] != reference[..3]).count();
    assert!(
        lit > (W * H / 10) as usize,
        "the reference frame is nearly uniform: {lit} pixels differ from the corner"
    );
    for (name, mut args) in outputs {
        let png = dir.path().join(format!("{name}.png"));
        let png_arg = png.to_str().expect("UTF-8 temp path").to_string();
        args.extend([png_arg.as_str(), size[0].as_str(), size[1].as_str()]);
        run(&exe, &args);
        let (w, h, rgba) = read_png(&png);
        assert_eq!((w, h), (W, H), "{name}: size");
        let d = max_difference(&rgba, cli.as_deref().unwrap_or(&reference));
        assert!(d <= 1, "{name}: the C example's image differs from esvo render's by {d}/255");
    }
}
