//! Renders kept for reuse within one frame ([`RenderCache`]).
//!
//! The joint selection verifies every candidate again, at the pose and in the window it
//! was last verified in, with other terms (the outline's evidence, its claimed pixels).
//! The model's render there is the same, so a verifier given a cache looks it up before
//! it renders and keeps it after. Only renders at the cache's step are kept (the full
//! step; the coarse stage's renders are not looked at again), and at most
//! [`RenderCache::MAX_BYTES`] of them. The key is the mesh (its address and face count:
//! the cache lives no longer than one frame, while the meshes stay loaded), the pose and
//! the window's camera, bit for bit: a hit is the render that rendering would give.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Mutex;

use crate::geometry::{Intrinsics, Pose};
use crate::image::DepthImage;
use crate::mesh::Mesh;

/// What a render depends on, bit for bit.
type Key = [u64; 19];

/// Renders of one frame's verifications, shared by the verifiers of its threads.
#[derive(Debug, Default)]
pub struct RenderCache {
    /// The step whose renders are kept (0: none): read on every verification, without
    /// the lock.
    step: AtomicU32,
    inner: Mutex<Inner>,
}

#[derive(Debug, Default)]
struct Inner {
    map: HashMap<Key, Vec<f32>>,
    bytes: usize,
}

impl RenderCache {
    /// The most the kept renders may hold (bytes); beyond it nothing more is kept.
    pub const MAX_BYTES: usize = 64 << 20;

    /// An empty cache that keeps nothing until [`Self::reset`] names a step.
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets every render; from now on renders at `step` are kept (0: none).
    pub fn reset(&self, step: u32) {
        let mut g = self.lock();
        self.step.store(step, Ordering::Relaxed);
        g.map.clear();
        g.bytes = 0;
    }

    /// Renders kept.
    pub fn len(&self) -> usize {
        self.lock().map.len()
    }

    /// Whether no render is kept.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether renders at `step` are kept.
    pub(crate) fn keeps(&self, step: u32) -> bool {
        step != 0 && self.step.load(Ordering::Relaxed) == step
    }

    /// The kept render of `key` into `out` (sized `kl`'s window); whether there was one.
    pub(crate) fn get_into(&self, key: &Key, kl: &Intrinsics, out: &mut DepthImage) -> bool {
        let g = self.lock();
        let Some(d) = g.map.get(key) else {
            return false;
        };
        out.width = kl.width;
        out.height = kl.height;
        out.data.clear();
        out.data.extend_from_slice(d);
        true
    }

    /// Keeps `render` under `key` while the cache has room.
    pub(crate) fn put(&self, key: Key, render: &DepthImage) {
        let mut g = self.lock();
        let bytes = render.data.len() * std::mem::size_of::<f32>();
        if g.bytes + bytes > Self::MAX_BYTES || g.map.contains_key(&key) {
            return;
        }
        g.bytes += bytes;
        g.map.insert(key, render.data.clone());
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // A panic while holding the lock leaves only renders behind: still valid.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The key of rendering `mesh` at `pose` with the window camera `kl`.
pub(crate) fn key(mesh: &Mesh, pose: &Pose, kl: &Intrinsics) -> Key {
    let r = pose.r.to_cols_array();
    let t = pose.t.to_array();
    let mut k = [0u64; 19];
    k[0] = mesh as *const Mesh as usize as u64;
    k[1] = mesh.faces.len() as u64;
    for (slot, v) in k[2..11].iter_mut().zip(r) {
        *slot = v.to_bits();
    }
    for (slot, v) in k[11..14].iter_mut().zip(t) {
        *slot = v.to_bits();
    }
    k[14] = kl.fx.to_bits();
    k[15] = kl.fy.to_bits();
    k[16] = kl.cx.to_bits();
    k[17] = kl.cy.to_bits();
    k[18] = (u64::from(kl.width) << 32) | u64::from(kl.height);
    k
}
