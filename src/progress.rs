//! How long library operations (voxelising, contour building) report progress, without the
//! library choosing a display: the `esvo` program adapts a terminal progress bar to it.

use std::sync::Arc;

/// A receiver of progress reports; called from worker threads.
pub trait Progress: Send + Sync {
    /// A stage of `total` steps begins; `stage` names it for display.
    fn start(&self, stage: &str, total: u64);
    /// `steps` more steps of the current stage are done.
    fn advance(&self, steps: u64);
}

/// A shared progress receiver, as option structs hold it.
pub type ProgressRef = Arc<dyn Progress>;

impl std::fmt::Debug for dyn Progress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("dyn Progress")
    }
}
