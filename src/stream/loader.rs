//! The loader thread: reads requested blocks from the file (positioned reads, CRC
//! checked) while frames go on, and hands back their words (and compact attributes).

use super::{BlockFile, BlockUnit, StreamError};
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Arc;
use std::thread::JoinHandle;

/// A loaded block, or why it could not be.
pub type Loaded = (u32, Result<BlockUnit, StreamError>);

/// A background reader of blocks.
pub struct Loader {
    requests: Option<Sender<Vec<u32>>>,
    results: Receiver<Loaded>,
    thread: Option<JoinHandle<()>>,
}

impl Loader {
    /// Start the thread on `file`.
    pub fn start(file: Arc<BlockFile>) -> Result<Self, StreamError> {
        let (req_tx, req_rx) = channel::<Vec<u32>>();
        let (res_tx, res_rx) = channel::<Loaded>();
        let thread = std::thread::Builder::new()
            .name("esvo block loader".into())
            .spawn(move || {
                // Batches in the order given (the priority order); stops when either side hangs up.
                while let Ok(batch) = req_rx.recv() {
                    for id in batch {
                        if res_tx.send((id, file.read_unit(id))).is_err() {
                            return;
                        }
                    }
                }
            })
            .map_err(|e| StreamError::Unsupported(format!("cannot start the loader thread: {e}")))?;
        Ok(Loader { requests: Some(req_tx), results: res_rx, thread: Some(thread) })
    }

    /// Ask for `blocks`, in priority order.
    pub fn request(&self, blocks: Vec<u32>) {
        if let (Some(tx), false) = (&self.requests, blocks.is_empty()) {
            // A closed channel means the thread ended; the blocks then stay absent.
            let _ = tx.send(blocks);
        }
    }

    /// A finished load, if one is ready (never waits).
    pub fn try_next(&self) -> Option<Loaded> {
        self.results.try_recv().ok()
    }

    /// Wait for the next finished load (tests and `--until-converged` when a frame has
    /// nothing else to do).
    pub fn wait_next(&self, timeout: std::time::Duration) -> Option<Loaded> {
        self.results.recv_timeout(timeout).ok()
    }
}

impl Drop for Loader {
    fn drop(&mut self) {
        self.requests = None;
        // Drain so the thread's sends do not block, then join it.
        while self.results.try_recv().is_ok() {}
        if let Some(t) = self.thread.take() {
            drop(std::mem::replace(&mut self.results, channel().1));
            let _ = t.join();
        }
    }
}
