//! Scratch buffers for the kernels (padded images, product accumulators), owned by a session.
//!
//! A kernel takes a buffer for the duration of one piece of work (one image, one window batch)
//! and gives it back when the [`Scratch`] is dropped; buffers are recycled within the session, so
//! after the first run no pass faults in fresh pages. The workspace never holds more than the
//! largest set of buffers in use at one time, and dropping the session frees it.

use std::ops::{Deref, DerefMut};
use std::sync::Mutex;

/// A session's pool of scratch buffers (shared by the worker threads of one run).
#[derive(Default, Debug)]
pub(crate) struct Workspace {
    free: Mutex<Vec<Vec<f32>>>,
}

impl Workspace {
    pub fn new() -> Self {
        Self::default()
    }

    /// A zeroed buffer of `n` values: the smallest free one that holds `n`, grown if none does.
    pub fn take(&self, n: usize) -> Scratch<'_> {
        let mut buf = {
            let mut free = self.free.lock().unwrap_or_else(|e| e.into_inner());
            let best = (0..free.len()).filter(|&i| free[i].capacity() >= n).min_by_key(|&i| free[i].capacity());
            match best.or_else(|| (0..free.len()).max_by_key(|&i| free[i].capacity())) {
                Some(i) => free.swap_remove(i),
                None => Vec::new(),
            }
        };
        buf.clear();
        buf.resize(n, 0.0);
        Scratch { buf, home: self }
    }

    /// Total capacity of the buffers the workspace holds now (values).
    #[cfg(test)]
    pub fn held(&self) -> usize {
        self.free.lock().unwrap_or_else(|e| e.into_inner()).iter().map(|b| b.capacity()).sum()
    }
}

/// A scratch buffer on loan from a [`Workspace`]; returned when dropped.
pub(crate) struct Scratch<'a> {
    buf: Vec<f32>,
    home: &'a Workspace,
}

impl Deref for Scratch<'_> {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.buf
    }
}

impl DerefMut for Scratch<'_> {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.buf
    }
}

impl Drop for Scratch<'_> {
    fn drop(&mut self) {
        let buf = std::mem::take(&mut self.buf);
        self.home.free.lock().unwrap_or_else(|e| e.into_inner()).push(buf);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_are_zeroed_and_recycled() {
        let ws = Workspace::new();
        {
            let mut a = ws.take(1000);
            a[3] = 5.0;
            let b = ws.take(10);
            assert_eq!(b.len(), 10);
        }
        assert!(ws.held() >= 1010);
        let held = ws.held();
        let a = ws.take(1000);
        assert!(a.iter().all(|&v| v == 0.0), "a recycled buffer comes back zeroed");
        drop(a);
        assert_eq!(ws.held(), held, "no new allocation for a size that fits");
    }
}
