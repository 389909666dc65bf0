//! Camera sets and camera paths: the cameras of `--camera-set NAME` and `--camera-path FILE`
//! (`render`, `bench`, `profile`), in the one camera model of [`super::camera`].
//!
//! - a camera set is named: `orbit:K` (K cameras on the horizontal circle through the base
//!   camera's eye around its target) or `default` (the base camera alone);
//! - a camera path is a JSON-lines file, one camera per line with the keys of the camera
//!   `SPEC` of `esvo render --camera`: `{"eye": [X,Y,Z], "target": [X,Y,Z], "up": [X,Y,Z],
//!   "fov": DEG}` (`up` and `fov` optional: +Y and 60°). Blank lines are skipped; every
//!   other line is validated, and the first bad one is reported with its line number.
//!
//! GPU-free, so the format-only build and any caller with its own budget can use it.

use super::camera::Camera;
use glam::Vec3;
use std::path::{Path, PathBuf};

/// Most cameras of a set or a path (a path is read whole before any frame is made).
pub const MAX_CAMERAS: usize = 100_000;

/// Largest camera path file read.
const MAX_PATH_BYTES: u64 = 64 << 20;

/// Errors of camera sets and paths: one line each, naming the set or the file and line.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CameraPathError {
    /// A camera set name that is not `orbit:K` or `default`.
    #[error("camera set `{0}`: expected orbit:K (1 <= K <= 1000) or default")]
    Set(String),
    /// The path file cannot be read, or holds no camera.
    #[error("{path}: {reason}")]
    File {
        /// The file as given.
        path: String,
        /// What failed.
        reason: String,
    },
    /// A bad line of a camera path.
    #[error("{path}:{line}: {reason}")]
    Line {
        /// The file as given.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        reason: String,
    },
}

/// Where the cameras of a run come from.
#[derive(Clone, Debug, PartialEq)]
pub enum CameraSource {
    /// The base camera alone (no set, no path; also the set `default`).
    Single,
    /// `orbit:K`: K cameras around the base camera's target.
    Orbit(u32),
    /// A JSON-lines camera path file.
    Path(PathBuf),
}

impl CameraSource {
    /// The source of `--camera-set SET` / `--camera-path FILE` (at most one of them).
    pub fn from_options(set: Option<&str>, path: Option<&Path>) -> Result<Self, CameraPathError> {
        match (set, path) {
            (_, Some(p)) => Ok(CameraSource::Path(p.to_path_buf())),
            (Some(name), None) => CameraSource::parse_set(name),
            (None, None) => Ok(CameraSource::Single),
        }
    }

    /// A camera set name: `orbit:K` (1 <= K <= 1000) or `default`.
    pub fn parse_set(name: &str) -> Result<Self, CameraPathError> {
        let bad = || CameraPathError::Set(name.to_string());
        let name = name.trim();
        if name == "default" {
            return Ok(CameraSource::Single);
        }
        let k: u32 = name.strip_prefix("orbit:").ok_or_else(bad)?.trim().parse().map_err(|_| bad())?;
        if k == 0 || k > 1000 {
            return Err(bad());
        }
        Ok(CameraSource::Orbit(k))
    }

    /// How reports name the source: `default`, `orbit:K` or `path:FILE`.
    pub fn name(&self) -> String {
        match self {
            CameraSource::Single => "default".into(),
            CameraSource::Orbit(k) => format!("orbit:{k}"),
            CameraSource::Path(p) => format!("path:{}", p.display()),
        }
    }
}

/// The cameras of `source`; `base` is the camera a set is built around (a path ignores it).
/// Never empty.
pub fn cameras(source: &CameraSource, base: &Camera) -> Result<Vec<Camera>, CameraPathError> {
    match source {
        CameraSource::Single => Ok(vec![*base]),
        CameraSource::Orbit(k) => Ok(orbit(*k, base)),
        CameraSource::Path(p) => read_camera_path(p),
    }
}

/// A named camera set around `base` (`orbit:K` or `default`; see the module docs).
pub fn camera_set(name: &str, base: &Camera) -> Result<Vec<Camera>, CameraPathError> {
    cameras(&CameraSource::parse_set(name)?, base)
}

/// K eyes on the horizontal circle through `base.eye` around `base.target`, at angles
/// 2πk/K (k = 0 is `base`), same target, up and field of view.
fn orbit(k: u32, base: &Camera) -> Vec<Camera> {
    let offset = base.eye - base.target;
    (0..k)
        .map(|i| {
            let a = std::f32::consts::TAU * i as f32 / k as f32;
            let (s, c) = a.sin_cos();
            let eye =
                base.target + Vec3::new(offset.x * c + offset.z * s, offset.y, -offset.x * s + offset.z * c);
            Camera { eye, ..*base }
        })
        .collect()
}

/// One line of a camera path: the keys of the camera `SPEC`.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraLine {
    eye: [f32; 3],
    target: [f32; 3],
    #[serde(default = "default_up")]
    up: [f32; 3],
    #[serde(default = "default_fov")]
    fov: f32,
}

fn default_up() -> [f32; 3] {
    [0.0, 1.0, 0.0]
}

fn default_fov() -> f32 {
    60.0
}

/// Reads a camera path file (see the module docs).
pub fn read_camera_path(path: &Path) -> Result<Vec<Camera>, CameraPathError> {
    let file_err = |reason: String| CameraPathError::File { path: path.display().to_string(), reason };
    let meta = std::fs::metadata(path).map_err(|e| file_err(format!("cannot read: {e}")))?;
    if meta.is_dir() {
        return Err(file_err("is a folder, not a camera path".into()));
    }
    if meta.len() > MAX_PATH_BYTES {
        return Err(file_err(format!("{} bytes: a camera path is at most {MAX_PATH_BYTES}", meta.len())));
    }
    let bytes = std::fs::read(path).map_err(|e| file_err(format!("cannot read: {e}")))?;
    let text = String::from_utf8(bytes).map_err(|_| file_err("not UTF-8 text".into()))?;
    parse_camera_path(&text).map_err(|e| match e {
        CameraPathError::Line { line, reason, .. } => {
            CameraPathError::Line { path: path.display().to_string(), line, reason }
        }
        CameraPathError::File { reason, .. } => file_err(reason),
        other => other,
    })
}

/// Parses the text of a camera path (errors name the file `-`).
pub fn parse_camera_path(text: &str) -> Result<Vec<Camera>, CameraPathError> {
    let mut cams = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let bad = |reason: String| CameraPathError::Line { path: "-".into(), line: i + 1, reason };
        if cams.len() == MAX_CAMERAS {
            return Err(bad(format!("more than {MAX_CAMERAS} cameras")));
        }
        let l: CameraLine = serde_json::from_str(line).map_err(|e| {
            // serde_json ends its message with its own "at line 1 column C".
            let msg = e.to_string();
            let msg = msg.split(" at line ").next().unwrap_or_default().to_string();
            bad(format!(
                "{msg} at column {} (expected {{\"eye\": [X,Y,Z], \"target\": [X,Y,Z], \"up\": [X,Y,Z], \"fov\": DEG}})",
                e.column()
            ))
        })?;
        if l.eye.iter().chain(&l.target).chain(&l.up).chain([&l.fov]).any(|v| !v.is_finite()) {
            return Err(bad("a number is not finite".into()));
        }
        let cam = Camera { eye: l.eye.into(), target: l.target.into(), up: l.up.into(), fov_deg: l.fov };
        cam.check().map_err(bad)?;
        cams.push(cam);
    }
    if cams.is_empty() {
        return Err(CameraPathError::File { path: "-".into(), reason: "no camera in the path".into() });
    }
    Ok(cams)
}

/// The camera as one line of a camera path, which [`parse_camera_path`] reads back exactly.
pub fn to_path_line(cam: &Camera) -> String {
    serde_json::json!({
        "eye": cam.eye.to_array(),
        "target": cam.target.to_array(),
        "up": cam.up.to_array(),
        "fov": cam.fov_deg,
    })
    .to_string()
}

/// The file of frame `index` of `count`: `out.png` → `out_0003.png` (the number before the
/// extension, at least 4 digits, as many as the last frame needs).
pub fn numbered_path(out: &Path, index: usize, count: usize) -> PathBuf {
    let digits = count.saturating_sub(1).to_string().len().max(4);
    let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = match out.extension() {
        Some(ext) => format!("{stem}_{index:0digits$}.{}", ext.to_string_lossy()),
        None => format!("{stem}_{index:0digits$}"),
    };
    out.with_file_name(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn base() -> Camera {
        Camera::new(Vec3::new(3.0, 2.0, 1.0), Vec3::new(0.5, 0.5, 0.5))
    }

    #[test]
    fn orbit_is_deterministic_and_keeps_distance() {
        let base = base();
        let set = camera_set("orbit:10", &base).unwrap();
        assert_eq!(set.len(), 10);
        assert!((set[0].eye - base.eye).length() < 1e-5);
        for c in &set {
            assert!(((c.eye - c.target).length() - (base.eye - base.target).length()).abs() < 1e-4);
            assert!((c.eye.y - base.eye.y).abs() < 1e-6);
        }
        assert_eq!(set, camera_set("orbit:10", &base).unwrap());
        assert_eq!(camera_set("default", &base).unwrap(), vec![base]);
        for bad in ["orbit:0", "orbit:1001", "spiral", "orbit:", "orbit:x"] {
            assert_eq!(camera_set(bad, &base), Err(CameraPathError::Set(bad.into())), "{bad}");
        }
    }

    #[test]
    fn path_lines_round_trip_and_default_up_and_fov() {
        let set = camera_set("orbit:3", &base()).unwrap();
        let text: String = set.iter().map(|c| to_path_line(c) + "\n\n").collect();
        assert_eq!(parse_camera_path(&text).unwrap(), set);
        let short = parse_camera_path(r#"{"eye": [0, 0, -3], "target": [0, 0, 0]}"#).unwrap();
        assert_eq!(short, vec![Camera::new(Vec3::new(0.0, 0.0, -3.0), Vec3::ZERO)]);
    }

    #[test]
    fn every_bad_line_is_named() {
        let good = r#"{"eye": [0, 0, -3], "target": [0, 0, 0]}"#;
        for (bad, needle) in [
            (r#"{"eye": [0, 0, -3]}"#, "target"),
            (r#"{"eye": [0, 0], "target": [0, 0, 0]}"#, "length 2"),
            (r#"{"eye": [0, 0, 0], "target": [0, 0, 0]}"#, "coincide"),
            (r#"{"eye": [0, 0, -3], "target": [0, 0, 0], "up": [0, 0, 1]}"#, "parallel"),
            (r#"{"eye": [0, 0, -3], "target": [0, 0, 0], "fov": 180}"#, "fov"),
            (r#"{"eye": [0, 0, -3], "target": [0, 0, 0], "zoom": 2}"#, "zoom"),
            (r#"{"eye": [0, 0, -3], "target": [0, 0, 1e39]}"#, "finite"),
            ("eye=0,0,-3,target=0,0,0", "expected"),
        ] {
            let text = format!("{good}\n\n{bad}\n{good}\n");
            match parse_camera_path(&text) {
                Err(CameraPathError::Line { line, reason, .. }) => {
                    assert_eq!(line, 3, "{bad}");
                    assert!(reason.contains(needle), "{bad}: {reason}");
                    assert!(!reason.contains('\n'), "{reason}");
                }
                other => panic!("{bad}: {other:?}"),
            }
        }
        assert!(matches!(parse_camera_path("\n  \n"), Err(CameraPathError::File { .. })));
    }

    #[test]
    fn frame_numbers_go_before_the_extension() {
        let p = Path::new("out/frame.png");
        assert_eq!(numbered_path(p, 3, 10), Path::new("out/frame_0003.png"));
        assert_eq!(numbered_path(p, 0, 1), Path::new("out/frame_0000.png"));
        assert_eq!(numbered_path(p, 12345, 20000), Path::new("out/frame_12345.png"));
        assert_eq!(numbered_path(Path::new("depth"), 0, 2), Path::new("depth_0000"));
    }
}
