//! Limits that keep an untrusted model from exhausting time or memory.
//!
//! Every limit has a command-line flag on `esvo build` that raises it; the error that a
//! limit produces names both, so a legitimate large model is one flag away.

/// Bounds on what loading and voxelising one model may use.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Nodes in a glTF document or transforms/groups/shapes in a `.vox` scene graph
    /// (`--max-nodes`).
    pub max_nodes: usize,
    /// Node visits while walking a scene graph: every mesh or model instance and every
    /// group reached, counted once per path that reaches it (`--max-instances`).
    pub max_instances: usize,
    /// Triangles of the world-space mesh, all instances together (`--max-triangles`).
    pub max_triangles: usize,
    /// Voxels placed by a `.vox` scene graph, all instances together (`--max-voxels`).
    pub max_voxels: usize,
    /// Size of the model file and of every file it refers to (`--max-file-size`).
    pub max_file_bytes: u64,
    /// Estimated peak memory of a build (`--max-memory`).
    pub max_memory_bytes: u64,
    /// Let external references leave the model's folder (`--allow-outside`); they must
    /// still be regular files within `max_file_bytes`.
    pub allow_outside: bool,
}

/// Bytes in a gibibyte.
pub const GIB: u64 = 1 << 30;

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_nodes: 1_000_000,
            max_instances: 1_000_000,
            max_triangles: 100_000_000,
            max_voxels: 100_000_000,
            max_file_bytes: 4 * GIB,
            max_memory_bytes: default_memory_limit(),
            allow_outside: false,
        }
    }
}

/// The machine's physical memory when it can be read (Linux), else 16 GiB.
pub fn default_memory_limit() -> u64 {
    let total = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| {
        let line = t.lines().find(|l| l.starts_with("MemTotal:"))?;
        let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kib.saturating_mul(1024))
    });
    total.filter(|&b| b > 0).unwrap_or(16 * GIB)
}

/// A byte count for a message: "2.0 TiB", "3.2 GiB", "512 MiB", "700 bytes".
pub fn human_bytes(bytes: u64) -> String {
    let b = bytes as f64;
    if b >= (GIB << 10) as f64 {
        format!("{:.1} TiB", b / (GIB << 10) as f64)
    } else if b >= GIB as f64 {
        format!("{:.1} GiB", b / GIB as f64)
    } else if b >= (1u64 << 20) as f64 {
        format!("{:.0} MiB", b / (1u64 << 20) as f64)
    } else {
        format!("{bytes} bytes")
    }
}

/// The message of an exceeded count limit: what went over, the limit and its flag.
pub fn over(what: &str, limit: usize, flag: &str) -> String {
    format!("more than {limit} {what} (the limit; {flag} raises it)")
}

/// The message of a build refused by its memory estimate.
pub fn over_memory(what: &str, needed: u64, limit: u64) -> String {
    format!(
        "{what} needs ~{} of memory, over the limit of {} (lower --depth, or raise --max-memory)",
        human_bytes(needed),
        human_bytes(limit)
    )
}

/// Peak bytes per leaf of the octree builder (output plus working set, measured by
/// `benches/format.rs`: ~1.4 × 16.6 bytes in palette mode, ~1.14 × 12.3 in compact mode).
pub fn build_bytes_per_leaf(mode: crate::format::AttributeMode) -> u64 {
    match mode {
        crate::format::AttributeMode::Palette => 24,
        crate::format::AttributeMode::Compact => 14,
        crate::format::AttributeMode::Compact6 => 15,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_flag() {
        assert_eq!(
            over("triangles", 5, "--max-triangles"),
            "more than 5 triangles (the limit; --max-triangles raises it)"
        );
        assert!(over_memory("depth 16", 40 * GIB, 16 * GIB).contains("~40.0 GiB"));
        assert_eq!(human_bytes(700), "700 bytes");
        assert!(default_memory_limit() > 0);
    }
}
