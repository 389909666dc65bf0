//! `esvo query` as a user runs it: JSON lines in and out, in order; bad lines reported with
//! their line number and skipped; the exit status; CPU threads and the GPU agree.

#![cfg(feature = "cli")]

use std::io::Write;
use std::process::{Command, Stdio};

fn esvo() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_esvo"));
    c.env("ESVO_VALIDATION", "1");
    c
}

fn run(file: &std::path::Path, input: &str, extra: &[&str]) -> (bool, Vec<serde_json::Value>, String) {
    let mut child = esvo()
        .arg("query")
        .arg(file)
        .args(extra)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run esvo");
    child.stdin.take().expect("stdin").write_all(input.as_bytes()).expect("write stdin");
    let out = child.wait_with_output().expect("wait");
    let lines = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).expect("every output line is JSON"))
        .collect();
    (out.status.success(), lines, String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn json_lines_in_order_with_bad_lines_reported_and_skipped() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = dir.path().join("d6.esvo");
    let built = esvo().args(["build", "default", "--depth", "6", "-o"]).arg(&file).output().expect("build");
    assert!(built.status.success(), "{}", String::from_utf8_lossy(&built.stderr));

    let good = [
        r#"{"op":"occupied","p":[0.5,0.01,0.5],"id":"floor"}"#,
        r#"{"op":"occupied","p":[0.5,0.9,0.5],"level":2}"#,
        r#"{"op":"nearest","p":[0.5,0.5,0.5],"radius":1}"#,
        r#"{"op":"segment","a":[0.5,2,0.5],"b":[0.5,-1,0.5]}"#,
        r#"{"op":"ray","origin":[0.5,2,0.5],"dir":[0,-3,0],"max":10}"#,
        r#"{"op":"overlap","min":[0,0,0],"max":[1,0.05,1]}"#,
        r#"{"op":"sweep","a":[0.5,2,0.5],"b":[0.5,-1,0.5],"radius":0.05}"#,
    ];
    let ok = run(&file, &good.join("\n"), &[]);
    assert!(ok.0, "{}", ok.2);
    assert_eq!(ok.1.len(), good.len());
    for (i, v) in ok.1.iter().enumerate() {
        assert_eq!(v["line"], i + 1, "{v}");
        assert!(v.get("error").is_none(), "{v}");
    }
    assert_eq!(ok.1[0]["id"], "floor");
    assert_eq!(ok.1[3]["hit"], true);
    assert_eq!(ok.1[3]["voxel"], ok.1[4]["voxel"], "the ray and the segment hit the same voxel");
    assert!(ok.1[5]["count"].as_u64().expect("count") > 0);
    assert!(ok.2.contains("queries/s"), "throughput on stderr: {}", ok.2);

    // Bad lines among good ones: one error line each, with the line number; the rest answered.
    let mixed = format!(
        "{}\nnot json\n\n{}\n{}\n{}\n{}\n",
        good[0],
        r#"{"op":"nearest","p":[0.5,0.5,0.5],"radius":-1}"#,
        r#"{"op":"nearest","p":[0.5,0.5,1e39],"radius":1}"#,
        r#"{"op":"teleport","p":[0,0,0]}"#,
        good[3]
    );
    let (success, lines, stderr) = run(&file, &mixed, &[]);
    assert!(!success, "a failed line makes the exit status non-zero");
    let numbers: Vec<u64> = lines.iter().map(|v| v["line"].as_u64().expect("line")).collect();
    assert_eq!(numbers, [1, 2, 4, 5, 6, 7], "blank line 3 skipped, every other line answered");
    let errors: Vec<u64> =
        lines.iter().filter(|v| v.get("error").is_some()).map(|v| v["line"].as_u64().unwrap()).collect();
    assert_eq!(errors, [2, 4, 5, 6]);
    assert_eq!(lines[5]["hit"], true);
    for n in errors {
        assert!(stderr.contains(&format!("line {n}:")), "stderr names line {n}: {stderr}");
    }

    // Threads and the GPU give the same answers.
    let many: Vec<String> = (0..400)
        .map(|i| {
            let x = (i % 20) as f32 / 20.0;
            let z = (i / 20) as f32 / 20.0;
            match i % 5 {
                0 => format!(r#"{{"op":"occupied","p":[{x},0.02,{z}]}}"#),
                1 => format!(r#"{{"op":"segment","a":[{x},1.5,{z}],"b":[{z},-0.5,{x}]}}"#),
                2 => format!(
                    r#"{{"op":"overlap","min":[{x},-0.1,{z}],"max":[{},0.1,{}]}}"#,
                    x + 0.05,
                    z + 0.05
                ),
                3 => format!(r#"{{"op":"overlap","min":[{z},0.0,{x}],"max":[0.95,0.2,0.95],"count":false}}"#),
                _ => format!(r#"{{"op":"nearest","p":[{x},0.3,{z}],"radius":0.2}}"#),
            }
        })
        .collect();
    let input = many.join("\n");
    let one = run(&file, &input, &["--threads", "1"]);
    let two = run(&file, &input, &["--threads", "2"]);
    let gpu = run(&file, &input, &["--device", "gpu"]);
    assert!(one.0 && two.0 && gpu.0, "{}{}{}", one.2, two.2, gpu.2);
    assert_eq!(one.1, two.1);
    assert_eq!(one.1, gpu.1);
    let counted: u64 = gpu.1.iter().filter_map(|v| v["count"].as_u64()).sum();
    assert!(counted > 0, "the GPU overlaps count leaves");

    // Sweeps go to the GPU too: the same hits, contacts in f32 (docs/QUERY.md: within 2^-10
    // cube edges of radius; 1e-3 of these paths of about 1.5 edges bounds the gaps measured).
    let sweeps: Vec<String> = (0..100)
        .map(|i| {
            let (x, z) = ((i % 10) as f32 / 10.0, (i / 10) as f32 / 10.0);
            let r = 0.01 * (i % 4) as f32;
            format!(r#"{{"op":"sweep","a":[{x},1.2,{z}],"b":[{z},-0.2,{x}],"radius":{r}}}"#)
        })
        .collect();
    let input = sweeps.join("\n");
    let (cpu, gpu) = (run(&file, &input, &[]), run(&file, &input, &["--device", "gpu"]));
    assert!(cpu.0 && gpu.0, "{}{}", cpu.2, gpu.2);
    let mut hits = 0;
    for (c, g) in cpu.1.iter().zip(&gpu.1) {
        assert_eq!(c["hit"], g["hit"], "{c} vs {g}");
        if c["hit"] == true {
            hits += 1;
            let (tc, tg) = (c["t"].as_f64().expect("t"), g["t"].as_f64().expect("t"));
            assert!((tc - tg).abs() < 1e-3, "{c} vs {g}");
        }
    }
    assert!(hits > 20, "{hits} of 100 sweeps hit");
}
