//! Recycled buffers for the renderer's big per-call vectors (fragment ids, face setups,
//! gradient accumulators).
//!
//! A 512² image with K = 50 needs a 52 MB id buffer on every call. Taking it fresh from the
//! allocator means fresh pages from the OS once glibc has trimmed the previous one, and a
//! first-touch page fault costs microseconds on a virtual machine: in a rasterize + shade +
//! backward loop the faults can take as long as the work. A pool keeps a few released buffers
//! and hands them out again, already mapped.
//!
//! Buffers come back with stale contents; every user overwrites what it reads (documented at
//! each [`Pool::take`] call).

use std::ops::{Deref, DerefMut};
use std::sync::Mutex;

/// How many released buffers a pool keeps by default (the largest ones).
pub(crate) const KEPT: usize = 4;

/// A set of released vectors of `T`, shared by all threads.
pub(crate) struct Pool<T> {
    free: Mutex<Vec<Vec<T>>>,
    /// How many released buffers it keeps.
    kept: usize,
}

impl<T: Clone> Pool<T> {
    /// An empty pool that keeps the [`KEPT`] largest released buffers (usable in a `static`).
    pub(crate) const fn new() -> Self {
        Self::keeping(KEPT)
    }

    /// An empty pool that keeps the `kept` largest released buffers.
    pub(crate) const fn keeping(kept: usize) -> Self {
        Self { free: Mutex::new(Vec::new()), kept }
    }

    /// A vector of exactly `len` elements: a released one with enough capacity if there is
    /// one (its first elements keep their stale values, only a grown tail is set to `fill`),
    /// else a new one filled with `fill`.
    pub(crate) fn take(&'static self, len: usize, fill: T) -> Recycled<T> {
        let mut v = self.reuse(len);
        if v.len() > len {
            v.truncate(len);
        } else {
            v.resize(len, fill);
        }
        Recycled { v, pool: self }
    }

    /// An empty vector with room for at least `capacity` elements (for `collect_into_vec`).
    pub(crate) fn take_empty(&'static self, capacity: usize) -> Recycled<T> {
        let mut v = self.reuse(capacity);
        v.clear();
        v.reserve(capacity);
        Recycled { v, pool: self }
    }

    /// The smallest released buffer with capacity ≥ `capacity` (so big ones stay for big
    /// requests), or a new empty one.
    fn reuse(&self, capacity: usize) -> Vec<T> {
        let mut free = self.free.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let best = free
            .iter()
            .enumerate()
            .filter(|(_, v)| v.capacity() >= capacity)
            .min_by_key(|(_, v)| v.capacity())
            .map(|(i, _)| i);
        best.map(|i| free.swap_remove(i)).unwrap_or_default()
    }

    /// Frees every released buffer.
    pub(crate) fn clear(&self) {
        self.free.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clear();
    }

    fn give(&self, v: Vec<T>) {
        if v.capacity() == 0 {
            return;
        }
        let mut free = self.free.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        free.push(v);
        if free.len() > self.kept {
            let smallest = free.iter().enumerate().min_by_key(|(_, v)| v.capacity()).map(|(i, _)| i);
            if let Some(i) = smallest {
                free.swap_remove(i);
            }
        }
    }
}

/// A vector that goes back to its pool when dropped.
pub(crate) struct Recycled<T: Clone + 'static> {
    v: Vec<T>,
    pool: &'static Pool<T>,
}

impl<T: Clone + 'static> Deref for Recycled<T> {
    type Target = Vec<T>;
    fn deref(&self) -> &Vec<T> {
        &self.v
    }
}

impl<T: Clone + 'static> DerefMut for Recycled<T> {
    fn deref_mut(&mut self) -> &mut Vec<T> {
        &mut self.v
    }
}

impl<T: Clone + 'static> Drop for Recycled<T> {
    fn drop(&mut self) {
        self.pool.give(std::mem::take(&mut self.v));
    }
}

impl<T: Clone + std::fmt::Debug + 'static> std::fmt::Debug for Recycled<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.v.fmt(f)
    }
}

/// How many released objects an [`ObjectPool`] keeps.
const KEPT_OBJECTS: usize = 16;

/// Released per-thread work objects (the rasterizer's K-list scratch), shared by all threads.
pub(crate) struct ObjectPool<T> {
    free: Mutex<Vec<T>>,
}

impl<T> ObjectPool<T> {
    /// An empty pool (usable in a `static`).
    pub(crate) const fn new() -> Self {
        Self { free: Mutex::new(Vec::new()) }
    }

    /// A released object, or a new one from `make`; it comes back when the guard drops.
    pub(crate) fn take(&'static self, make: impl FnOnce() -> T) -> Pooled<T> {
        let reused = self.free.lock().unwrap_or_else(std::sync::PoisonError::into_inner).pop();
        Pooled { obj: Some(reused.unwrap_or_else(make)), pool: self }
    }

    /// Frees every released object.
    pub(crate) fn clear(&self) {
        self.free.lock().unwrap_or_else(std::sync::PoisonError::into_inner).clear();
    }
}

/// An object that goes back to its [`ObjectPool`] when dropped.
pub(crate) struct Pooled<T: 'static> {
    obj: Option<T>,
    pool: &'static ObjectPool<T>,
}

impl<T> Deref for Pooled<T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.obj.as_ref().expect("a pooled object is present until drop")
    }
}

impl<T> DerefMut for Pooled<T> {
    fn deref_mut(&mut self) -> &mut T {
        self.obj.as_mut().expect("a pooled object is present until drop")
    }
}

impl<T> Drop for Pooled<T> {
    fn drop(&mut self) {
        if let Some(obj) = self.obj.take() {
            let mut free = self.pool.free.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            if free.len() < KEPT_OBJECTS {
                free.push(obj);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    static TEST_POOL: Pool<u16> = Pool::new();

    #[test]
    fn reuses_released_buffers_and_sizes_them() {
        let a = TEST_POOL.take(1000, 7);
        assert_eq!(a.len(), 1000);
        assert!(a.iter().all(|&x| x == 7));
        let ptr = a.as_ptr();
        drop(a);
        // A smaller request reuses the buffer (stale contents, exact length).
        let b = TEST_POOL.take(10, 0);
        assert_eq!(b.len(), 10);
        assert_eq!(b.as_ptr(), ptr);
        assert!(b.iter().all(|&x| x == 7));
        drop(b);
        // A longer one that still fits grows it; only the new tail takes the fill value.
        let c = TEST_POOL.take(500, 1);
        assert_eq!((c.len(), c.as_ptr()), (500, ptr));
        assert!(c[..10].iter().all(|&x| x == 7) && c[10..].iter().all(|&x| x == 1));
        drop(c);
        // One that doesn't fit gets a new buffer.
        let d = TEST_POOL.take_empty(5000);
        assert!(d.is_empty() && d.capacity() >= 5000);
    }

    #[test]
    fn objects_come_back() {
        static P: ObjectPool<Vec<u8>> = ObjectPool::new();
        let mut a = P.take(Vec::new);
        a.push(3);
        drop(a);
        assert_eq!(*P.take(Vec::new), vec![3]);
        P.clear();
        assert!(P.take(Vec::new).is_empty());
    }

    #[test]
    fn keeps_only_the_largest_few() {
        static P: Pool<u8> = Pool::new();
        let bufs: Vec<_> = (1..=10).map(|n| P.take(n * 100, 0)).collect();
        drop(bufs);
        let free = P.free.lock().unwrap();
        assert_eq!(free.len(), KEPT);
        assert!(free.iter().all(|v| v.capacity() >= 700));
    }
}
