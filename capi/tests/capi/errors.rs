//! Hostile arguments through the C functions (called from Rust through the rlib): every one
//! gets a status and a one-line message naming the problem; nothing crashes.

use esvo_capi::*;
use std::ffi::{c_char, CStr, CString};
use std::ptr::{null, null_mut};

fn message() -> String {
    // SAFETY: never NULL, valid until the next call on this thread.
    unsafe { CStr::from_ptr(esvo_last_error_message()) }.to_string_lossy().into_owned()
}

fn expect(status: EsvoStatus, want: EsvoStatus, needle: &str) {
    assert_eq!(status, want, "message: {}", message());
    let m = message();
    assert!(m.contains(needle), "message `{m}` does not mention `{needle}`");
    assert!(!m.contains('\n'), "message `{m}` is not one line");
}

fn context() -> *mut EsvoContext {
    let mut ctx = null_mut();
    // SAFETY: a valid out pointer.
    let s = unsafe { esvo_context_create(&mut ctx) };
    assert_eq!(s, EsvoStatus::EsvoOk, "{}", message());
    assert!(!ctx.is_null());
    ctx
}

#[test]
fn null_pointers_are_refused_by_name() {
    let mut ctx = null_mut();
    let mut scene = null_mut();
    let path = CString::new("x.esvo").expect("path");
    // SAFETY: every pointer is NULL or valid; the functions must check the NULL ones.
    unsafe {
        expect(esvo_context_create(null_mut()), EsvoStatus::EsvoErrorNullPointer, "out is NULL");
        expect(esvo_context_create_borrowed(null(), &mut ctx), EsvoStatus::EsvoErrorNullPointer, "device");
        expect(esvo_scene_load(null(), path.as_ptr(), &mut scene), EsvoStatus::EsvoErrorNullPointer, "ctx");
        expect(esvo_scene_camera(null(), null_mut()), EsvoStatus::EsvoErrorNullPointer, "out");
        expect(
            esvo_renderer_record(null_mut(), null(), null_mut(), 0, 1, 1, null()),
            EsvoStatus::EsvoErrorNullPointer,
            "renderer",
        );
        expect(
            esvo_render_file_rgba8(null(), null(), 1, 1, null_mut(), 0),
            EsvoStatus::EsvoErrorNullPointer,
            "path",
        );
        // Destroying NULL does nothing.
        esvo_renderer_destroy(null_mut());
        esvo_scene_destroy(null_mut());
        esvo_context_destroy(null_mut());
    }
    assert!(ctx.is_null() && scene.is_null(), "a failed call wrote its out pointer");
}

#[test]
fn a_borrowed_device_without_handles_is_refused() {
    let lent = EsvoBorrowedDevice {
        get_instance_proc_addr: None,
        instance: null_mut(),
        physical_device: null_mut(),
        device: null_mut(),
        queue_family_index: 0,
        queue: null_mut(),
        debug_utils: false,
        enabled_features: esvo_required_features(),
    };
    let mut ctx = null_mut();
    // SAFETY: valid pointers; the function must refuse the NULL handles inside.
    let s = unsafe { esvo_context_create_borrowed(&lent, &mut ctx) };
    expect(s, EsvoStatus::EsvoErrorNullPointer, "get_instance_proc_addr");
}

#[test]
fn bad_files_settings_and_buffers_get_a_status_and_a_message() {
    let dir = tempfile::tempdir().expect("temp dir");
    let ctx = context();
    let mut scene = null_mut();
    let missing = CString::new(dir.path().join("missing.esvo").to_str().expect("UTF-8")).expect("path");
    let text = dir.path().join("text.esvo");
    std::fs::write(&text, "not an octree").expect("write");
    let text_c = CString::new(text.to_str().expect("UTF-8")).expect("path");
    let scene_file = super::default_scene_file(dir.path());
    let scene_c = CString::new(scene_file.to_str().expect("UTF-8")).expect("path");
    let bad_name = CString::new("no-such-scene").expect("name");
    // SAFETY: valid pointers throughout; handles are destroyed once at the end.
    unsafe {
        expect(esvo_scene_load(ctx, missing.as_ptr(), &mut scene), EsvoStatus::EsvoErrorIo, "missing.esvo");
        expect(esvo_scene_load(ctx, text_c.as_ptr(), &mut scene), EsvoStatus::EsvoErrorFormat, "text.esvo");
        expect(esvo_scene_load(ctx, c"".as_ptr(), &mut scene), EsvoStatus::EsvoErrorInvalidArgument, "empty");
        expect(
            esvo_scene_create_builtin(ctx, bad_name.as_ptr(), 0, &mut scene),
            EsvoStatus::EsvoErrorInvalidArgument,
            "no-such-scene",
        );
        let bytes: &[u8] = b"\xff\xfe\0";
        expect(
            esvo_scene_create_builtin(ctx, bytes.as_ptr() as *const c_char, 0, &mut scene),
            EsvoStatus::EsvoErrorInvalidArgument,
            "UTF-8",
        );
        assert!(scene.is_null());
        assert_eq!(esvo_scene_load(ctx, scene_c.as_ptr(), &mut scene), EsvoStatus::EsvoOk, "{}", message());
        assert_eq!(message(), "", "a successful call clears the message");

        let mut camera = EsvoCamera { eye: [0.0; 3], target: [0.0; 3], up: [0.0; 3], fov_deg: 0.0 };
        assert_eq!(esvo_scene_camera(scene, &mut camera), EsvoStatus::EsvoOk);
        let mut settings = std::mem::zeroed::<EsvoFrameSettings>();
        assert_eq!(esvo_frame_settings_default(&camera, &mut settings), EsvoStatus::EsvoOk);
        assert_eq!(settings.ao_rays, 4);
        assert!(settings.beam);

        let mut renderer = null_mut();
        expect(
            esvo_renderer_create(ctx, scene, 0, 8, 4, &mut renderer),
            EsvoStatus::EsvoErrorInvalidArgument,
            "image size",
        );
        assert_eq!(
            esvo_renderer_create(ctx, scene, 16, 8, 4, &mut renderer),
            EsvoStatus::EsvoOk,
            "{}",
            message()
        );
        let mut pixels = vec![0u8; 16 * 8 * 4];
        let render = |s: &EsvoFrameSettings, px: &mut [u8]| {
            esvo_renderer_render_rgba8(renderer, scene, s, px.as_mut_ptr(), px.len())
        };
        expect(render(&settings, &mut pixels[..100]), EsvoStatus::EsvoErrorInvalidArgument, "needs 512");
        let hostile = [
            (EsvoFrameSettings { shading: 9, ..settings }, "shading mode 9"),
            (EsvoFrameSettings { binning: 7, ..settings }, "binning mode 7"),
            (
                EsvoFrameSettings { binning: ESVO_BINNING_DIRECTION, dir_res: 3, ..settings },
                "direction resolution 3",
            ),
            (EsvoFrameSettings { ao_rays: 9, ..settings }, "9 AO rays"),
            (EsvoFrameSettings { lod_scale: f32::NAN, ..settings }, "LOD scale"),
            (
                EsvoFrameSettings { camera: EsvoCamera { target: camera.eye, ..camera }, ..settings },
                "coincide",
            ),
            (EsvoFrameSettings { camera: EsvoCamera { fov_deg: 180.0, ..camera }, ..settings }, "fov"),
            (
                EsvoFrameSettings { camera: EsvoCamera { eye: [f32::INFINITY; 3], ..camera }, ..settings },
                "finite",
            ),
        ];
        for (s, needle) in hostile {
            expect(render(&s, &mut pixels), EsvoStatus::EsvoErrorInvalidArgument, needle);
        }
        // Every mode and binning renders.
        for shading in [ESVO_SHADING_ALBEDO, ESVO_SHADING_ITERATIONS] {
            for binning in [ESVO_BINNING_NONE, ESVO_BINNING_TILE] {
                let s = EsvoFrameSettings { shading, binning, ..settings };
                assert_eq!(render(&s, &mut pixels), EsvoStatus::EsvoOk, "{}", message());
            }
        }
        assert!(pixels.chunks(4).any(|p| p[..3] != pixels[..3]), "the frame is uniform");
        assert_eq!(esvo_context_check_validation(ctx), EsvoStatus::EsvoOk, "{}", message());
        esvo_renderer_destroy(renderer);
        esvo_scene_destroy(scene);
        esvo_context_destroy(ctx);
    }
}

#[test]
fn status_names_cover_every_value() {
    let name = |v: i32| {
        // SAFETY: static strings.
        unsafe { CStr::from_ptr(esvo_status_name(v)) }.to_string_lossy().into_owned()
    };
    assert_eq!(name(0), "ESVO_OK");
    assert_eq!(name(EsvoStatus::EsvoErrorInternal as i32), "ESVO_ERROR_INTERNAL");
    assert_eq!(name(-3), "ESVO_UNKNOWN_STATUS");
    assert_eq!(name(99), "ESVO_UNKNOWN_STATUS");
    // SAFETY: a static string.
    let v = unsafe { CStr::from_ptr(esvo_version()) };
    assert_eq!(v.to_str().ok(), Some(env!("CARGO_PKG_VERSION")));
}
