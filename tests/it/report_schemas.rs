//! Every JSON report validates against its schema in `docs/schemas/` (the schemas share
//! `common.schema.json`: provenance and the spread of repeated figures), and the schemas
//! are strict enough to reject a report that lost a field.
#![cfg(feature = "cli")]

use serde_json::Value;
use std::process::Command;

fn esvo() -> Command {
    Command::new(env!("CARGO_BIN_EXE_esvo"))
}

fn schema(name: &str) -> jsonschema::Validator {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/schemas/");
    let read = |n: &str| -> Value {
        serde_json::from_str(&std::fs::read_to_string(format!("{dir}{n}")).expect("schema file"))
            .expect("schema json")
    };
    let common = jsonschema::Resource::from_contents(read("common.schema.json")).expect("common schema");
    jsonschema::options()
        .with_resource("json-schema:///esvo/common.schema.json", common)
        .build(&read(name))
        .expect("a valid schema")
}

fn run_json(args: &[&str]) -> Value {
    let out = esvo().args(args).output().expect("run esvo");
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

fn assert_valid(v: &jsonschema::Validator, report: &Value, what: &str) {
    let errors: Vec<String> =
        v.iter_errors(report).map(|e| format!("{} at {}", e, e.instance_path)).collect();
    assert!(errors.is_empty(), "{what} does not match its schema:\n{}", errors.join("\n"));
}

fn built(dir: &std::path::Path) -> std::path::PathBuf {
    let path = dir.join("sphere.esvo");
    let out = esvo().args(["build", "sphere", "--depth", "5", "-o"]).arg(&path).output().expect("build");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    path
}

#[test]
fn info_and_cast_reports_match_their_schemas() {
    let dir = tempfile::tempdir().expect("temp dir");
    let file = built(dir.path());
    let file = file.to_str().expect("utf-8 path");
    let info = run_json(&["info", file, "--json"]);
    let info_schema = schema("info.schema.json");
    assert_valid(&info_schema, &info, "esvo info --json");
    assert!(info["provenance"]["command_line"].as_array().is_some_and(|a| a.len() >= 3));
    let cast_schema = schema("cast.schema.json");
    for (origin, dir) in [("0,0,-5", "0,0,1"), ("0,5,-5", "0,1,0")] {
        let cast = run_json(&["cast", file, "--origin", origin, "--dir", dir, "--json"]);
        assert_valid(&cast_schema, &cast, "esvo cast --json");
        assert_eq!(cast["provenance"]["validation"], Value::Null, "a CPU cast involves no GPU");
    }
    // An SVDAG file's report is the other branch of the same schema.
    let dag = dir.path().join("sphere.dag.esvo");
    let out = esvo()
        .args(["build", "sphere", "--depth", "5", "--dag", "svdag", "-o"])
        .arg(&dag)
        .output()
        .expect("build");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let dag_info = run_json(&["info", dag.to_str().expect("utf-8 path"), "--json"]);
    assert_valid(&info_schema, &dag_info, "esvo info --json on an SVDAG");
    assert_eq!(dag_info["kind"], "svdag");
    // The schemas have teeth: a report without a required field, or a hit without a
    // voxel, is rejected.
    let mut broken = info.clone();
    broken.as_object_mut().expect("object").remove("depth");
    assert!(!info_schema.is_valid(&broken));
    let mut undated = info.clone();
    undated["provenance"]["date"] = Value::from("yesterday");
    assert!(!info_schema.is_valid(&undated), "the shared provenance definition is enforced");
    let mut miss = run_json(&["cast", file, "--origin", "0,0,-5", "--dir", "0,0,1", "--json"]);
    if miss["hit"] == Value::Bool(true) {
        miss["voxel"] = Value::Null;
        assert!(!cast_schema.is_valid(&miss), "a hit without a voxel must not validate");
    }
}

#[test]
fn bench_report_matches_its_schema_and_carries_spread() {
    let bench = run_json(&[
        "bench", "--scene", "sphere", "--depth", "5", "--size", "48x32", "--frames", "3", "--json",
    ]);
    let v = schema("bench.schema.json");
    assert_valid(&v, &bench, "esvo bench --json");
    let t = &bench["timing"]["primary_trace_ms"];
    assert_eq!(t["reps"].as_u64(), Some(3));
    let (min, med, max) = (t["min"].as_f64(), t["median"].as_f64(), t["max"].as_f64());
    assert!(min <= med && med <= max, "{t}");
    assert!(
        bench["provenance"]["validation"].as_bool().is_some(),
        "a GPU report says whether validation was on"
    );
    let dag = run_json(&[
        "bench", "--scene", "sphere", "--svdag", "--depth", "5", "--size", "48x32", "--frames", "2", "--json",
    ]);
    assert_eq!(dag["kind"], "svdag");
    assert_valid(&v, &dag, "esvo bench --json on an SVDAG");
    let mut broken = bench.clone();
    broken["timing"]["frame_gpu_ms"]["reps"] = Value::from(0);
    assert!(!v.is_valid(&broken), "a summary of zero repetitions must not validate");
}

#[test]
fn bench_report_of_a_camera_set_matches_its_schema() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("cams.jsonl");
    std::fs::write(
        &path,
        "{\"eye\": [0.5, 0.8, -1.5], \"target\": [0.5, 0.5, 0.5]}\n{\"eye\": [2, 1, 0.5], \"target\": [0.5, 0.5, 0.5], \"fov\": 45}\n",
    )
    .expect("write camera path");
    let v = schema("bench.schema.json");
    let set = run_json(&[
        "bench",
        "--scene",
        "sphere",
        "--depth",
        "4",
        "--size",
        "16x16",
        "--frames",
        "2",
        "--camera-set",
        "orbit:2",
        "--json",
    ]);
    assert_valid(&v, &set, "esvo bench --camera-set --json");
    let walk = run_json(&[
        "bench",
        "--scene",
        "sphere",
        "--depth",
        "4",
        "--size",
        "16x16",
        "--frames",
        "2",
        "--camera-path",
        path.to_str().expect("utf-8 path"),
        "--json",
    ]);
    assert_valid(&v, &walk, "esvo bench --camera-path --json");
    assert_eq!(walk["cameras"].as_array().map(Vec::len), Some(2));
    assert!(walk["camera_source"].as_str().is_some_and(|s| s.starts_with("path:")));
    assert_eq!(walk["cameras"][1]["camera"], "eye=2,1,0.5,target=0.5,0.5,0.5,up=0,1,0,fov=45");
    let mut lost = set.clone();
    lost.as_object_mut().expect("object").remove("cameras");
    assert!(!v.is_valid(&lost), "an octree bench report without its cameras must not validate");
    let mut bad_camera = set.clone();
    bad_camera["cameras"][0]["timing"]["frame_gpu_ms"]["reps"] = Value::from(0);
    assert!(!v.is_valid(&bad_camera), "per-camera timing is checked like the aggregate's");
    let mut old = set;
    old["bench_version"] = Value::from(1);
    assert!(!v.is_valid(&old));
}

#[test]
fn compare_report_matches_its_schema() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = esvo()
        .args(["compare", "sphere", "--depths", "4", "--size", "16x12", "--passes", "1", "--edits", "50"])
        .args(["--memory-limit", "0", "-o"])
        .arg(dir.path())
        .env("XDG_RUNTIME_DIR", std::env::temp_dir())
        .output()
        .expect("run esvo compare");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("compare.json")).expect("compare.json"))
            .expect("json");
    let v = schema("compare.schema.json");
    assert_valid(&v, &report, "compare.json");
    // Rows of both kinds: built structures, and the ones over the (zero) memory limit.
    let rows = report["rows"].as_array().expect("rows");
    assert!(rows.iter().any(|r| r["status"] == "ok") && rows.iter().any(|r| r["status"] == "too_large"));
    let mut broken = report.clone();
    broken["rows"][0].as_object_mut().expect("row").remove("agreeing_percent");
    assert!(!v.is_valid(&broken), "a row without its agreement figure is rejected");
    let mut broken = report;
    broken["compare_version"] = Value::from(99);
    assert!(!v.is_valid(&broken));
}
