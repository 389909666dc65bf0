//! Stable-Rust stand-in for the `read_esvo` fuzz target: thousands of random and mutated
//! byte strings through `read_from_bytes`; it must return (Ok or Err), never panic.
//! Half of the mutants get their header, table and section CRCs recomputed so that the
//! structural checks behind the checksums are exercised too.

use crate::common::file as file_common;

use esvo::format::file;
use esvo::format::AttributeMode;
use rand::{Rng, SeedableRng};

fn le32(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}

/// Recompute every checksum a mutant's (possibly nonsensical) table allows.
fn reseal(b: &mut [u8]) {
    if b.len() < 64 {
        return;
    }
    let count = le32(b, 16) as usize;
    let table_end = 64 + 32 * count.min(64);
    if table_end > b.len() {
        return;
    }
    for i in 0..count.min(64) {
        let e = 64 + 32 * i;
        let off = u64::from_le_bytes(b[e + 8..e + 16].try_into().unwrap());
        let len = u64::from_le_bytes(b[e + 16..e + 24].try_into().unwrap());
        if let Some(end) = off.checked_add(len).filter(|&end| end <= b.len() as u64) {
            let crc = crc32fast::hash(&b[off as usize..end as usize]);
            b[e + 24..e + 28].copy_from_slice(&crc.to_le_bytes());
        }
    }
    let t = crc32fast::hash(&b[64..table_end]);
    b[56..60].copy_from_slice(&t.to_le_bytes());
    let h = crc32fast::hash(&b[..60]);
    b[60..64].copy_from_slice(&h.to_le_bytes());
}

fn mutate(rng: &mut impl Rng, seed: &[u8]) -> Vec<u8> {
    let mut m = seed.to_vec();
    for _ in 0..rng.gen_range(1..8) {
        if m.is_empty() {
            m.push(rng.gen());
            continue;
        }
        let i = rng.gen_range(0..m.len());
        match rng.gen_range(0..7) {
            0 => m[i] ^= 1 << rng.gen_range(0..8),
            1 => m[i] = rng.gen(),
            2 => m.truncate(i),
            3 => m.insert(i, rng.gen()),
            4 => {
                m.remove(i);
            }
            5 => {
                // An interesting integer into a header or table field.
                let at = (rng.gen_range(0..64.min(m.len() + 1)) / 4 * 4).min(m.len().saturating_sub(8));
                let v: u64 = [0, 1, u32::MAX as u64, u64::MAX, 8192, 1 << 40, rng.gen()][rng.gen_range(0..7)];
                let n = 8.min(m.len() - at);
                m[at..at + n].copy_from_slice(&v.to_le_bytes()[..n]);
            }
            _ => {
                // Damage the metadata JSON specifically: flip a byte inside it.
                if let Some(p) = m.windows(8).position(|w| w == b"\"depth\":") {
                    let j = p + rng.gen_range(0..8);
                    m[j] = rng.gen();
                }
            }
        }
    }
    if rng.gen_bool(0.5) {
        reseal(&mut m);
    }
    m
}

#[test]
fn random_and_mutated_inputs_never_panic() {
    let seeds: Vec<Vec<u8>> = [AttributeMode::Palette, AttributeMode::Compact]
        .iter()
        .map(|&m| file::to_bytes(&file_common::sample(m, 11)).expect("serialise"))
        .collect();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(0xE5F0);
    let mut accepted = 0;
    for round in 0..6000 {
        let input = if round % 10 == 0 {
            // Pure noise, sometimes behind a valid magic and version.
            let mut v: Vec<u8> = (0..rng.gen_range(0..300)).map(|_| rng.gen()).collect();
            if rng.gen_bool(0.5) && v.len() >= 12 {
                v[..8].copy_from_slice(&file::MAGIC);
                v[8..12].copy_from_slice(&1u32.to_le_bytes());
                reseal(&mut v);
            }
            v
        } else {
            mutate(&mut rng, &seeds[round % 2])
        };
        match file::read_from_bytes(&input) {
            Ok(o) => {
                accepted += 1;
                // Whatever is accepted must be writable again (the same rules both ways).
                assert!(file::to_bytes(&o).is_ok());
            }
            Err(e) => {
                let s = e.to_string();
                assert!(!s.contains('\n'));
                if std::env::var_os("ESVO_FUZZ_VERBOSE").is_some() {
                    eprintln!("{}", s.split('(').next().unwrap_or(""));
                }
            }
        }
    }
    // Resealed mutants of padding-free parts may read back; most must not.
    assert!(accepted < 600, "{accepted} mutants accepted");
}
