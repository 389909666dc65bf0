//! A staging ring: one host-visible buffer that uploads are written into and copied from
//! by commands recorded into the host's command buffer, shared by N frames in flight.
//!
//! The ring hands out contiguous regions in order. Each region belongs to the frame slot
//! that was current when it was taken; [`StagingRing::begin_frame`] with a slot says the
//! GPU is done with everything that slot recorded before (the host waited for its fence),
//! which frees those regions and every older one (frames complete in submission order on
//! one queue). No submission and no wait of esvo's own is involved.

use ash::vk;

use super::buffer::{Buffer, MemoryKind};
use super::context::GpuContext;
use super::error::{GpuError, GpuResult};
use super::submit::Recorder;

/// Offsets in the ring are multiples of this (`vkCmdCopyBuffer` needs none, but it keeps
/// every region aligned for any 16-byte data).
const ALIGN: u64 = 16;

/// The ring's bookkeeping (no device): which bytes each frame slot still uses.
#[derive(Debug, Clone)]
struct Cursor {
    capacity: u64,
    /// Bytes ever handed out (monotonic); `head % capacity` is the next offset.
    head: u64,
    /// Bytes ever freed (monotonic): everything before `tail` is free again.
    tail: u64,
    /// Per slot: `head` after the last region taken in that slot.
    marks: Vec<u64>,
    slot: usize,
}

impl Cursor {
    fn new(capacity: u64, slots: usize) -> Self {
        Cursor { capacity, head: 0, tail: 0, marks: vec![0; slots], slot: 0 }
    }

    fn begin(&mut self, slot: usize) -> bool {
        let Some(&mark) = self.marks.get(slot) else { return false };
        self.tail = self.tail.max(mark);
        self.slot = slot;
        true
    }

    /// A contiguous region of `bytes` for the current slot (skipping the buffer's end when
    /// it does not fit there), or `None` while frames in flight hold too much.
    fn take(&mut self, bytes: u64) -> Option<u64> {
        let cap = self.capacity;
        let size = bytes.next_multiple_of(ALIGN);
        let at = self.head % cap;
        let skip = if at + size > cap { cap - at } else { 0 };
        if size > cap || self.head + skip + size - self.tail > cap {
            return None;
        }
        self.head += skip;
        let offset = self.head % cap;
        self.head += size;
        self.marks[self.slot] = self.head;
        Some(offset)
    }
}

/// A host-visible upload buffer used as a ring by frames in flight.
pub struct StagingRing {
    buffer: Buffer,
    cursor: Cursor,
}

impl std::fmt::Debug for StagingRing {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StagingRing")
            .field("capacity", &self.capacity())
            .field("free", &self.free_bytes())
            .field("slot", &self.slot())
            .finish()
    }
}

impl StagingRing {
    /// A ring of `capacity` bytes (rounded up to 16) for `frames_in_flight` slots (>= 1).
    /// Slot 0 is current.
    pub fn new(ctx: &GpuContext, name: &str, capacity: u64, frames_in_flight: usize) -> GpuResult<Self> {
        if frames_in_flight == 0 {
            return Err(GpuError::InvalidArgument(format!("staging ring `{name}` for 0 frames in flight")));
        }
        let capacity = capacity.max(1).next_multiple_of(ALIGN);
        let buffer = ctx.create_buffer(name, capacity, vk::BufferUsageFlags::empty(), MemoryKind::Upload)?;
        Ok(StagingRing { buffer, cursor: Cursor::new(capacity, frames_in_flight) })
    }

    /// Size of the ring in bytes.
    pub fn capacity(&self) -> u64 {
        self.cursor.capacity
    }
    /// Frame slots it serves.
    pub fn frames_in_flight(&self) -> usize {
        self.cursor.marks.len()
    }
    /// The slot whose frame is being recorded.
    pub fn slot(&self) -> usize {
        self.cursor.slot
    }
    /// Bytes not in use by any frame in flight (a region also needs them contiguous).
    pub fn free_bytes(&self) -> u64 {
        self.cursor.capacity - (self.cursor.head - self.cursor.tail)
    }
    /// The ring's buffer.
    pub fn buffer(&self) -> &Buffer {
        &self.buffer
    }

    /// Starts recording the frame of `slot`: the host has waited for the last submission
    /// that recorded uploads in this slot, so its regions (and all older ones) are free.
    pub fn begin_frame(&mut self, slot: usize) -> GpuResult<()> {
        if self.cursor.begin(slot) {
            Ok(())
        } else {
            Err(GpuError::InvalidArgument(format!(
                "frame slot {slot} of a staging ring for {} frames in flight",
                self.frames_in_flight()
            )))
        }
    }

    /// Writes `data` into a region of the ring and records its copy to `dst` at
    /// `dst_offset`. Returns `false` (and records nothing) when the ring has no room this
    /// frame. The caller orders the copy's `TRANSFER_WRITE` against later reads of `dst`.
    pub fn record_copy(
        &mut self,
        rec: &mut Recorder<'_>,
        data: &[u8],
        dst: &Buffer,
        dst_offset: u64,
    ) -> GpuResult<bool> {
        if data.is_empty() {
            return Ok(true);
        }
        if dst_offset.checked_add(data.len() as u64).is_none_or(|e| e > dst.size()) {
            return Err(GpuError::InvalidArgument(format!(
                "upload of {} bytes at {dst_offset} overruns `{}` ({} bytes)",
                data.len(),
                dst.name(),
                dst.size()
            )));
        }
        let Some(offset) = self.cursor.take(data.len() as u64) else { return Ok(false) };
        self.buffer.write(offset, data)?;
        rec.copy_buffer_region(&self.buffer, offset, dst, dst_offset, data.len() as u64)?;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::Cursor;

    #[test]
    fn regions_are_freed_only_when_their_slot_comes_round() {
        let mut r = Cursor::new(64, 2);
        assert_eq!(r.take(20), Some(0)); // slot 0: [0, 32)
        assert!(r.begin(1));
        assert_eq!(r.take(16), Some(32)); // slot 1: [32, 48)
        assert_eq!(r.take(32), None, "16 bytes left at the end, [0, 32) still in flight");
        assert!(r.begin(0)); // slot 0's frame is done: [0, 32) free
        assert_eq!(r.take(32), Some(0), "skips the end, wraps to the start");
        assert_eq!(r.take(16), None, "[32, 48) is slot 1's until it comes round");
        assert!(r.begin(1));
        assert_eq!(r.take(16), Some(32));
        assert_eq!(r.take(16), None, "the skipped end counts as slot 0's until it comes round");
        assert!(r.begin(0));
        assert_eq!(r.take(16), Some(48));
        assert_eq!(r.take(48), None, "[32, 48) is still slot 1's");
        assert_eq!(r.take(32), Some(0));
        assert_eq!(r.take(65), None, "larger than the ring");
        assert!(!r.begin(2), "no slot 2");
    }
}
