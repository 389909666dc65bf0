//! The ray-cast test vectors of spec §7.6 on the hand-built trees T1, T1far, T2, T2b, T3.
//!
//! Expected values are the spec's table, typed in from it (9 significant digits, which
//! identify an f32). Everything must agree exactly: the nearest f32 of every printed
//! float is the cast's result bit for bit (0 ulps), and so are the discrete fields and the
//! P/W/A/Pop counts. (The spec's tolerances of §10 are for the GPU, not for this
//! reference against the spec's own float32 transliteration.)

// The spec prints 9 significant digits; keep them as written rather than round them.
#![allow(clippy::excessive_precision)]

use esvo::format::raycast::{cast_ray, cast_ray_with_stack, CastOptions, CastResult, Ray, RaycastError};

/// A buffer of `len` zero words with the listed words set (spec §7.6 "Trees").
fn tree(len: usize, set: &[(usize, u32)]) -> Vec<u32> {
    let mut w = vec![0u32; len];
    for &(i, v) in set {
        w[i] = v;
    }
    w
}

fn t1() -> Vec<u32> {
    tree(16, &[(2, 0x0002_8180), (4, 0x0000_0100)])
}
fn t1far() -> Vec<u32> {
    tree(80_016, &[(2, 0x0003_8180), (4, 40_000), (80_002, 0x0000_0100)])
}
fn t2() -> Vec<u32> {
    tree(16, &[(2, 0x0000_0100), (3, 0x0000_0401), (6, 0x0201_F000)])
}
fn t2b() -> Vec<u32> {
    tree(16, &[(2, 0x0000_0100), (3, 0x0000_0401), (6, 0x17F9_F7C0)])
}
fn t3() -> Vec<u32> {
    tree(16, &[(2, 0x0002_8181), (4, 0x0004_8080), (6, 0x0000_0100), (8, 0x0000_8100)])
}

/// Distance in ulps between two finite f32 of the same sign.
fn ulps(a: f32, b: f32) -> u32 {
    (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs() as u32
}

struct Expect {
    t: f32,
    /// None on a miss (the spec gives no position, node or c).
    hit: Option<([f32; 3], u32, u32)>,
    scale: u32,
    iter: u32,
    /// P/W/A/Pop.
    counts: [u32; 4],
}

fn hit(t: f32, pos: [f32; 3], node: u32, c: u32, scale: u32, iter: u32, counts: [u32; 4]) -> Expect {
    Expect { t, hit: Some((pos, node, c)), scale, iter, counts }
}

fn miss(iter: u32, counts: [u32; 4]) -> Expect {
    Expect { t: 2.0, hit: None, scale: 23, iter, counts }
}

fn run(words: &[u32], o: [f32; 3], d: [f32; 3], sz: (f32, f32), options: CastOptions) -> CastResult {
    let ray = Ray { o, d, orig_sz: sz.0, dir_sz: sz.1 };
    cast_ray(words, 2, &ray, &options).expect("cast")
}

fn check(id: &str, r: &CastResult, e: &Expect) {
    let counts = [r.counters.push, r.counters.stack_writes, r.counters.advance, r.counters.pop];
    assert!(ulps(r.t, e.t) == 0, "{id}: t = {:.9} (bits {:#x}), expected {:.9}", r.t, r.t.to_bits(), e.t);
    assert_eq!(r.scale, e.scale, "{id}: scale");
    assert_eq!(r.iterations, e.iter, "{id}: iterations");
    assert_eq!(counts, e.counts, "{id}: P/W/A/Pop");
    match e.hit {
        Some((pos, node, c)) => {
            assert!(r.hit, "{id}: expected a hit, got {r:?}");
            for (a, (&got, &want)) in r.pos.iter().zip(pos.iter()).enumerate() {
                assert!(ulps(got, want) == 0, "{id}: pos[{a}] = {got:.9}, expected {want:.9}");
            }
            assert_eq!(r.node, node, "{id}: node");
            assert_eq!(r.child, c, "{id}: c");
        }
        None => {
            assert!(!r.hit, "{id}: expected a miss, got {r:?}");
            assert_eq!(r.t.to_bits(), 2.0f32.to_bits(), "{id}: miss t must be exactly 2");
        }
    }
}

fn on() -> CastOptions {
    CastOptions::default()
}
fn no_push_opt() -> CastOptions {
    CastOptions { push_optimisation: false, ..CastOptions::default() }
}
fn p3(v: f32) -> [f32; 3] {
    [v; 3]
}

#[test]
fn r_vectors_on_t1() {
    let w = t1();
    let z = (0.0, 0.0);
    check("R1", &run(&w, p3(0.5), p3(2.0), z, on()), &hit(0.25, p3(1.000_000_12), 2, 0, 22, 1, [0, 0, 0, 0]));
    check(
        "R2",
        &run(&w, p3(2.5), p3(-2.0), z, on()),
        &hit(0.375, p3(1.749_999_88), 4, 0, 21, 3, [1, 1, 1, 0]),
    );
    check(
        "R3",
        &run(&w, [0.5, 1.6, 1.6], [2.0, 0.0, 0.0], z, on()),
        &hit(0.5, [1.500_000_12, 1.600_000_14, 1.600_000_14], 4, 0, 21, 3, [1, 0, 1, 0]),
    );
    check(
        "R4",
        &run(&w, [0.5, 1.6, 1.6], [2.0, -0.0, -0.0], z, on()),
        &hit(0.5, [1.500_000_12, 1.599_999_9, 1.599_999_9], 4, 0, 21, 3, [1, 0, 1, 0]),
    );
    check("R5", &run(&w, [0.5, 1.25, 1.9], [2.0, 0.0, 0.0], z, on()), &miss(2, [0, 0, 2, 1]));
    check("R6", &run(&w, p3(1.2), p3(1.0), z, on()), &hit(0.0, p3(1.200_000_05), 2, 0, 22, 1, [0, 0, 0, 0]));
    check("R7", &run(&w, p3(0.5), p3(0.2), z, on()), &miss(2, [0, 0, 2, 1]));
    check(
        "R8",
        &run(&w, p3(2.5), p3(-2.0), (0.0, 1.0), on()),
        &hit(0.25, p3(1.999_999_88), 2, 7, 22, 1, [0, 0, 0, 0]),
    );
    check(
        "R9",
        &run(&w, [2.5, 1.6, 1.6], [-2.0, 0.0, 0.0], z, on()),
        &hit(0.375, [1.749_999_88, 1.600_000_02, 1.600_000_02], 4, 0, 21, 3, [1, 1, 1, 0]),
    );
    check(
        "R10",
        &run(&w, [1.3, 2.5, 1.1], [0.1, -2.0, 0.05], z, on()),
        &hit(0.5, [1.349_999_9, 1.499_999_88, 1.125], 2, 0, 22, 2, [0, 0, 1, 0]),
    );
}

#[test]
fn r3_r4_differ_only_by_the_sign_of_zero() {
    let w = t1();
    let a = run(&w, [0.5, 1.6, 1.6], [2.0, 0.0, 0.0], (0.0, 0.0), on());
    let b = run(&w, [0.5, 1.6, 1.6], [2.0, -0.0, -0.0], (0.0, 0.0), on());
    assert!(a.hit && b.hit);
    // +0 moves up by ε per unit t and -0 down: the clamped positions straddle 1.6.
    assert!(a.pos[1] > 1.6 && b.pos[1] < 1.6, "{:?} {:?}", a.pos, b.pos);
}

#[test]
fn f2_far_pointer() {
    let w = t1far();
    check(
        "F2",
        &run(&w, p3(2.5), p3(-2.0), (0.0, 0.0), on()),
        &hit(0.375, p3(1.749_999_88), 80_002, 0, 21, 3, [1, 1, 1, 0]),
    );
}

#[test]
fn c_vectors_contours() {
    let z = (0.0, 0.0);
    let off = CastOptions { contours: false, ..CastOptions::default() };
    let w = t2();
    check(
        "C1",
        &run(&w, [0.5, 1.25, 1.25], [2.0, 0.0, 0.0], z, on()),
        &hit(0.374_894_053, [1.249_788_05, 1.25, 1.25], 2, 0, 22, 1, [0, 0, 0, 0]),
    );
    check(
        "C1'",
        &run(&w, [0.5, 1.25, 1.25], [2.0, 0.0, 0.0], z, off),
        &hit(0.25, [1.000_000_12, 1.25, 1.25], 2, 0, 22, 1, [0, 0, 0, 0]),
    );
    check(
        "C2",
        &run(&w, [2.5, 1.25, 1.25], [-2.0, 0.0, 0.0], z, on()),
        &hit(0.619_034_648, [1.261_930_7, 1.250_000_12, 1.250_000_12], 2, 0, 22, 2, [0, 0, 1, 0]),
    );
    check(
        "C3",
        &run(&w, [1.25, 0.5, 1.25], [0.0, 2.0, 0.0], z, on()),
        &hit(0.25, [1.25, 1.000_000_12, 1.25], 2, 0, 22, 1, [0, 0, 0, 0]),
    );
    let w = t2b();
    check(
        "C4",
        &run(&w, [0.5, 1.25, 1.25], [2.0, 0.0, 0.0], z, on()),
        &hit(0.330_322_057, [1.160_644_05, 1.25, 1.25], 2, 0, 22, 1, [0, 0, 0, 0]),
    );
    check(
        "C5",
        &run(&w, [0.5, 0.5, 1.25], [2.0, 2.0, 0.0], z, on()),
        &hit(0.352_487_892, [1.204_975_84, 1.204_975_84, 1.25], 2, 0, 22, 1, [0, 0, 0, 0]),
    );
}

#[test]
fn contour_slab_spans_the_documented_interval() {
    // Spec §7.6 note: the T2 slab spans x ≈ [1.24979, 1.26193]; C1 and C2 see its two faces.
    let w = t2();
    let c1 = run(&w, [0.5, 1.25, 1.25], [2.0, 0.0, 0.0], (0.0, 0.0), on());
    let c2 = run(&w, [2.5, 1.25, 1.25], [-2.0, 0.0, 0.0], (0.0, 0.0), on());
    assert!((c1.pos[0] - 1.24979).abs() < 1e-5 && (c2.pos[0] - 1.26193).abs() < 1e-5);
}

#[test]
fn d_and_s_vectors_on_t3() {
    let w = t3();
    let z = (0.0, 0.0);
    check(
        "D1",
        &run(&w, p3(0.5), p3(2.0), z, on()),
        &hit(0.375, p3(1.250_000_12), 8, 0, 20, 4, [2, 1, 1, 0]),
    );
    check(
        "D3",
        &run(&w, [1.45, 1.45, 0.5], [0.0, 0.0, 2.0], z, on()),
        &hit(0.4375, [1.450_000_05, 1.450_000_05, 1.375_000_12], 8, 7, 20, 5, [2, 1, 2, 0]),
    );
    check(
        "D4",
        &run(&w, [2.5, 1.45, 1.45], [-2.0, 0.0, 0.0], z, on()),
        &hit(0.5, [1.499_999_88, 1.450_000_05, 1.450_000_05], 8, 7, 20, 4, [2, 1, 1, 0]),
    );
    let d7 = hit(0.5, [1.500_000_12, 1.559_999_94, 1.559_999_94], 6, 0, 21, 3, [1, 0, 1, 0]);
    check("D7", &run(&w, [0.5, 1.55, 1.55], [2.0, 0.02, 0.02], z, on()), &d7);
    let d7_np = Expect { counts: [1, 1, 1, 0], ..d7 };
    check("D7 (no push opt)", &run(&w, [0.5, 1.55, 1.55], [2.0, 0.02, 0.02], z, no_push_opt()), &d7_np);
    check(
        "D10",
        &run(&w, p3(0.5), p3(2.0), (0.0, 0.6), on()),
        &hit(0.375, p3(1.250_000_12), 4, 7, 21, 3, [1, 1, 1, 0]),
    );

    let s1_o = [57.0 / 64.0, 75.0 / 64.0, 37.0 / 64.0];
    let s1_d = [1.9375, 1.125, 2.343_75];
    let s1 = hit(0.393_333_316, [1.652_708_29, 1.614_375, 1.500_000_12], 6, 0, 21, 9, [3, 1, 5, 1]);
    check("S1", &run(&w, s1_o, s1_d, z, on()), &s1);
    check("S1 (no push opt)", &run(&w, s1_o, s1_d, z, no_push_opt()), &Expect { counts: [3, 3, 5, 1], ..s1 });

    let s2_o = [1.109_375, 0.75, 0.843_75];
    let s2_d = [1.25, 2.0, 2.156_25];
    let s2 = hit(0.375, [1.578_125, 1.500_000_12, 1.652_343_75], 6, 0, 21, 9, [3, 1, 5, 1]);
    check("S2", &run(&w, s2_o, s2_d, z, on()), &s2);
    check("S2 (no push opt)", &run(&w, s2_o, s2_d, z, no_push_opt()), &Expect { counts: [3, 3, 5, 1], ..s2 });
}

#[test]
fn push_optimisation_changes_only_stack_writes() {
    // The optimisation must never change the outcome, only skip writes.
    let w = t3();
    for (o, d) in [
        ([57.0 / 64.0, 75.0 / 64.0, 37.0 / 64.0], [1.9375, 1.125, 2.343_75]),
        ([1.109_375, 0.75, 0.843_75], [1.25, 2.0, 2.156_25]),
        ([0.5, 1.55, 1.55], [2.0, 0.02, 0.02]),
    ] {
        let a = run(&w, o, d, (0.0, 0.0), on());
        let b = run(&w, o, d, (0.0, 0.0), no_push_opt());
        assert_eq!(
            (a.t, a.pos, a.node, a.child, a.scale, a.iterations),
            (b.t, b.pos, b.node, b.child, b.scale, b.iterations)
        );
        assert!(b.counters.stack_writes >= a.counters.stack_writes);
    }
}

#[test]
fn recorded_stack_holds_the_path_without_push_optimisation() {
    // D1 descends root (scale 22) -> A (scale 21) -> C: entries 22 and 21 are the root and
    // node A, and entry 23 keeps its initial value.
    let w = t3();
    let ray = Ray::new(p3(0.5), p3(2.0));
    let (r, stack) = cast_ray_with_stack(&w, 2, &ray, &no_push_opt()).expect("cast");
    assert!(r.hit && r.node == 8 && r.scale == 20);
    assert_eq!(stack[22].node, 2);
    assert_eq!(stack[21].node, 4);
    assert_eq!(stack[23].node, 0);
    assert_eq!(stack[23].t_max, 2.0);
}

#[test]
fn iteration_cap_is_a_miss() {
    // S1 needs 9 iterations; a cap of 5 must turn it into a miss at t = 2.
    let w = t3();
    let options = CastOptions { max_iterations: 5, ..CastOptions::default() };
    let r = run(&w, [57.0 / 64.0, 75.0 / 64.0, 37.0 / 64.0], [1.9375, 1.125, 2.343_75], (0.0, 0.0), options);
    assert!(!r.hit);
    assert_eq!(r.t, 2.0);
    assert_eq!(r.iterations, 6);
}

#[test]
fn malformed_words_are_errors_not_panics() {
    // A root whose child pointer leaves the buffer.
    let w = tree(4, &[(2, 0x00FF_8180)]);
    let r = cast_ray(&w, 2, &Ray::new(p3(2.5), p3(-2.0)), &on());
    assert!(matches!(r, Err(RaycastError::OutOfBounds { .. })), "{r:?}");
    // A root index outside the buffer.
    let r = cast_ray(&w, 1000, &Ray::new(p3(2.5), p3(-2.0)), &on());
    assert!(matches!(r, Err(RaycastError::OutOfBounds { .. })), "{r:?}");
    // A node whose only child (7, non-leaf, childPtr 0, rank 0) is itself is deeper than 23 levels.
    let w = tree(4, &[(2, 0x0000_8080)]);
    let r = cast_ray(&w, 2, &Ray::new(p3(2.5), p3(-2.0)), &on());
    assert!(matches!(r, Err(RaycastError::TooDeep { .. })), "{r:?}");
}
