//! A fixed-size pool of frame buffers, allocated once at start-up.
//!
//! [`FramePool::try_take`] hands out a [`PooledFrame`] (a guard that derefs to
//! [`RgbdFrame`]); dropping the guard puts the buffer back. Taking and returning never
//! allocates: the free list's capacity is reserved for every frame. When all frames are
//! out, `try_take` returns `None` instead of growing: the caller decides what to drop.

use super::{FrameFormat, RgbdFrame};
use std::ops::{Deref, DerefMut};
use std::sync::{Arc, Mutex, PoisonError};

/// A shared, fixed-size set of frame buffers (clones share the same frames).
#[derive(Clone, Debug)]
pub struct FramePool {
    inner: Arc<Inner>,
}

#[derive(Debug)]
struct Inner {
    free: Mutex<Vec<RgbdFrame>>,
    size: usize,
}

impl FramePool {
    /// Allocates `size` frames for `format`.
    pub fn new(size: usize, format: &FrameFormat) -> Self {
        let mut free = Vec::with_capacity(size);
        free.extend((0..size).map(|_| RgbdFrame::for_format(format)));
        Self {
            inner: Arc::new(Inner {
                free: Mutex::new(free),
                size,
            }),
        }
    }

    /// A free frame, or `None` when every frame is in use.
    pub fn try_take(&self) -> Option<PooledFrame> {
        let frame = self.lock().pop()?;
        Some(PooledFrame {
            frame: Some(frame),
            pool: Arc::clone(&self.inner),
        })
    }

    /// Number of frames the pool was made with.
    pub fn size(&self) -> usize {
        self.inner.size
    }

    /// Number of frames not in use.
    pub fn available(&self) -> usize {
        self.lock().len()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<RgbdFrame>> {
        self.inner
            .free
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
    }
}

/// A frame taken from a [`FramePool`]; it goes back to the pool when dropped.
#[derive(Debug)]
pub struct PooledFrame {
    frame: Option<RgbdFrame>,
    pool: Arc<Inner>,
}

impl Deref for PooledFrame {
    type Target = RgbdFrame;
    fn deref(&self) -> &RgbdFrame {
        self.frame.as_ref().expect("frame present until drop")
    }
}

impl DerefMut for PooledFrame {
    fn deref_mut(&mut self) -> &mut RgbdFrame {
        self.frame.as_mut().expect("frame present until drop")
    }
}

impl Drop for PooledFrame {
    fn drop(&mut self) {
        if let Some(frame) = self.frame.take() {
            let mut free = self
                .pool
                .free
                .lock()
                .unwrap_or_else(PoisonError::into_inner);
            // Capacity was reserved for every frame, so this push never reallocates.
            if free.len() < free.capacity() {
                free.push(frame);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dcspose_vision::Intrinsics;

    #[test]
    fn pool_hands_out_each_frame_once_and_takes_it_back_on_drop() {
        let fmt = FrameFormat {
            intrinsics: Intrinsics::new(100.0, 100.0, 3.5, 2.5, 8, 6),
            depth_scale: 1.0,
        };
        let pool = FramePool::new(2, &fmt);
        let mut a = pool.try_take().unwrap();
        let b = pool.try_take().unwrap();
        assert!(pool.try_take().is_none());
        assert_eq!(pool.available(), 0);
        assert_eq!((a.rgb.width, a.depth.height, a.depth.len()), (8, 6, 48));
        a.seq = 42;
        let ptr = a.depth.data.as_ptr();
        drop(a);
        assert_eq!(pool.available(), 1);
        let again = pool.try_take().unwrap();
        // The same buffer comes back (no reallocation).
        assert_eq!(again.seq, 42);
        assert_eq!(again.depth.data.as_ptr(), ptr);
        drop((again, b));
        assert_eq!((pool.available(), pool.size()), (2, 2));
    }
}
