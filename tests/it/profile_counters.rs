//! The divergence counters reproduce the SIMD efficiency of a kernel with planted
//! divergence: lane i of each subgroup loops i + 1 times, so the loop event has
//! lanes = n·(W+1)/2 and subgroup executions = (n/W)·W, efficiency (W+1)/(2W), computed
//! exactly from the device's subgroup size. The event outside the loop runs at 100 %.

// GPU tests: the Vulkan renderer is behind the `vulkan` feature.
#![cfg(feature = "vulkan")]

use crate::common::gpu as gpu_common;

use esvo::constants::{EVENT_HIT, EVENT_ITERATION, EVENT_PUSH};
use esvo::profile::probe::{expected_probe_efficiency, run_divergence_probe};

#[test]
fn planted_divergence_is_measured_exactly() {
    let ctx = gpu_common::context();
    let w = ctx.info().subgroup_size;
    assert!(w >= 4, "subgroup size {w}");
    let n = 64 * 40; // whole workgroups: every subgroup full
    let c = run_divergence_probe(&ctx, n).expect("probe");
    let subgroups = (n / w) as u64;
    assert_eq!(c.lanes[EVENT_ITERATION as usize], subgroups * (w as u64 * (w as u64 + 1) / 2));
    assert_eq!(c.subgroups[EVENT_ITERATION as usize], subgroups * w as u64);
    let eff = c.simd_efficiency(EVENT_ITERATION, w).expect("loop ran");
    assert!((eff - expected_probe_efficiency(w)).abs() < 1e-12, "{eff} vs {}", expected_probe_efficiency(w));
    if w == 8 {
        assert_eq!(eff, 9.0 / 16.0);
    }
    assert_eq!(c.lanes[EVENT_HIT as usize], n as u64);
    assert_eq!(c.subgroups[EVENT_HIT as usize], subgroups);
    assert_eq!(c.simd_efficiency(EVENT_HIT, w), Some(1.0));
    assert_eq!(c.simd_efficiency(EVENT_PUSH, w), None);
    gpu_common::assert_clean(&ctx);
}
