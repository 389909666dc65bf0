//! Leaf counts and generation speed of the default scene (run with `--ignored --nocapture`).

use esvo::scene;
use std::time::Instant;

#[test]
#[ignore = "measurement: cargo test --test scene_measure -- --ignored --nocapture"]
fn default_scene_counts_and_speed() {
    let max: u32 = std::env::var("ESVO_MEASURE_MAX_DEPTH").ok().and_then(|v| v.parse().ok()).unwrap_or(12);
    for depth in 8..=max {
        let s = scene::by_name("default", depth).expect("scene");
        let t = Instant::now();
        let mut count = 0u64;
        let mut last = None;
        s.visit(&mut |v| {
            assert!(last < Some(v.morton));
            last = Some(v.morton);
            count += 1;
            Ok(())
        })
        .expect("visit");
        let secs = t.elapsed().as_secs_f64();
        println!(
            "default depth {depth}: {count} leaves in {secs:.2} s = {:.1} M voxels/s",
            count as f64 / secs / 1e6
        );
    }
    // The same at depth 11 on one thread, to show what the parallel descent buys.
    let s = esvo::scene::DefaultScene::new(11);
    let t = Instant::now();
    let mut count = 0u64;
    s.visit_with_threads(1, &mut |_| {
        count += 1;
        Ok(())
    })
    .expect("visit");
    let secs = t.elapsed().as_secs_f64();
    println!(
        "default depth 11, one thread: {count} leaves in {secs:.2} s = {:.1} M voxels/s",
        count as f64 / secs / 1e6
    );
}
