//! The README gallery: every command under a picture runs as written (at a small size, into
//! a temporary folder), every picture it names exists at the size the command asks for,
//! and the pictures stay small.
#![cfg(feature = "cli")]

use crate::common::cli::{esvo, text};
use std::path::{Path, PathBuf};

const ROOT: &str = env!("CARGO_MANIFEST_DIR");
/// Where the README says the models are.
const ASSETS: &str = "~/.cache/esvo-assets/";
/// The gallery's pictures together stay under this many bytes.
const MAX_GALLERY_BYTES: u64 = 1_500_000;

/// The `## Gallery` section of the README.
fn gallery() -> String {
    let readme = std::fs::read_to_string(Path::new(ROOT).join("README.md")).expect("README.md");
    let start = readme.find("\n## Gallery\n").expect("a Gallery section");
    let rest = &readme[start + 1..];
    let end = rest[3..].find("\n## ").map_or(rest.len(), |e| e + 3);
    rest[..end].to_string()
}

/// Repository-relative paths of the pictures the section shows.
fn images(section: &str) -> Vec<String> {
    section
        .split("](")
        .skip(1)
        .filter_map(|s| s.split(')').next())
        .filter(|p| p.ends_with(".png"))
        .map(str::to_string)
        .collect()
}

/// The `esvo ...` lines of the section's code blocks, without the program name.
fn commands(section: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let mut in_block = false;
    for line in section.lines() {
        if line.starts_with("```") {
            in_block = !in_block;
        } else if in_block {
            let words: Vec<String> = line.split_whitespace().map(str::to_string).collect();
            assert_eq!(words.first().map(String::as_str), Some("esvo"), "gallery command {line:?}");
            out.push(words[1..].to_vec());
        }
    }
    out
}

fn value<'a>(args: &'a [String], flag: &str) -> Option<&'a str> {
    args.iter().position(|a| a == flag).and_then(|i| args.get(i + 1)).map(String::as_str)
}

fn set_value(args: &mut [String], flag: &str, v: &str) {
    let i = args.iter().position(|a| a == flag).unwrap_or_else(|| panic!("{flag} in {args:?}"));
    args[i + 1] = v.to_string();
}

fn size(args: &[String]) -> (u32, u32) {
    let s = value(args, "--size").expect("every gallery command names its size");
    let (w, h) = s.split_once('x').expect("WxH");
    (w.parse().expect("width"), h.parse().expect("height"))
}

fn png_size(path: &Path) -> (u32, u32) {
    image::image_dimensions(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The files `-o OUT` names: numbered frames for a camera set.
fn outputs(args: &[String], out: &str) -> Vec<PathBuf> {
    let count = match value(args, "--camera-set") {
        Some(set) => set.strip_prefix("orbit:").map_or(1, |k| k.parse().expect("orbit:K")),
        None => return vec![PathBuf::from(out)],
    };
    (0..count).map(|k| esvo::render::camera_path::numbered_path(Path::new(out), k, count)).collect()
}

#[test]
fn every_gallery_command_runs_and_every_picture_exists() {
    let section = gallery();
    let shown = images(&section);
    let cmds = commands(&section);
    assert!(shown.len() >= 5 && cmds.len() >= 5, "a gallery of a few pictures: {shown:?}");
    let mut bytes = 0;
    for img in &shown {
        let path = Path::new(ROOT).join(img);
        assert!(img.starts_with("docs/images/") && path.is_file(), "{img} is missing");
        bytes += std::fs::metadata(&path).expect("metadata").len();
    }
    assert!(bytes < MAX_GALLERY_BYTES, "the gallery's pictures are {bytes} bytes");
    let dir = tempfile::tempdir().expect("tempdir");
    let mut covered = 0;
    'commands: for (n, cmd) in cmds.iter().enumerate() {
        let mut args = cmd.clone();
        for a in &mut args {
            if let Some(name) = a.strip_prefix(ASSETS) {
                let Some(p) = crate::common::voxelize::asset(name) else { continue 'commands };
                *a = p.display().to_string();
            }
        }
        let (w, h) = size(&args);
        set_value(&mut args, "--size", "40x30");
        let run_out = dir.path().join(format!("run{n}"));
        let made: Vec<PathBuf> = match args[0].as_str() {
            "render" => {
                let out = value(&args, "-o").expect("-o").to_string();
                // The pictures the command writes are the ones the gallery shows, at its size.
                for file in outputs(&args, &out) {
                    let img = file.to_str().expect("utf-8").to_string();
                    assert!(
                        shown.contains(&img),
                        "{img} is written by `esvo {}` but not shown",
                        cmd.join(" ")
                    );
                    assert_eq!(png_size(&Path::new(ROOT).join(&img)), (w, h), "{img}");
                    covered += 1;
                }
                let tmp = run_out.with_extension("png");
                set_value(&mut args, "-o", tmp.to_str().expect("utf-8"));
                outputs(&args, tmp.to_str().expect("utf-8"))
            }
            "profile" => {
                let out = value(&args, "--out").expect("--out").to_string();
                // The note under the picture names the file of the study it shows.
                let note = section.split(&format!("`{out}/")).nth(1).expect("the file the picture is");
                let name = note.split('`').next().expect("file name").to_string();
                covered += 1;
                set_value(&mut args, "--out", run_out.to_str().expect("utf-8"));
                vec![run_out.join("report.json"), run_out.join(name)]
            }
            other => panic!("gallery command `esvo {other}`: render or profile"),
        };
        let run = esvo().args(&args).output().expect("run esvo");
        assert!(run.status.success(), "esvo {}: {}", args.join(" "), text(&run.stderr));
        for file in made {
            assert!(file.is_file(), "esvo {} did not write {}", args.join(" "), file.display());
        }
    }
    assert!(covered > 0);
}
