//! A per-scene index that is built only once the scene has been used enough times to pay for it.
//!
//! Shared scene structures (the drivable map's point grid, the observation's per-frame object order) cost more to
//! build than they save on the two rollouts NAVSIM scores per scene (the grid: on PDM-Closed's sixteen too), and
//! far less than they save on a vocabulary's thousands. [`BuiltAfter`] counts uses and builds the value on the first use after
//! the given number; every caller gets the same answers either way, so which use builds it (and on which thread)
//! never changes a result.
//!
//! # Examples
//!
//! ```
//! use sim::built_after::BuiltAfter;
//! let index: BuiltAfter<Vec<u32>> = BuiltAfter::default();
//! assert!(index.get_after(2, || vec![1, 2, 3]).is_none()); // use 1
//! assert!(index.get_after(2, || vec![1, 2, 3]).is_none()); // use 2
//! assert_eq!(index.get_after(2, || vec![1, 2, 3]), Some(&vec![1, 2, 3])); // built
//! ```

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

/// A value built on the first use after `n` uses (see the module documentation).
#[derive(Debug, Default)]
pub struct BuiltAfter<T> {
    uses: AtomicUsize,
    value: OnceLock<T>,
}

impl<T> BuiltAfter<T> {
    /// Counts a use; returns the value, building it first when this is use `n + 1`, and `None` for the first `n`
    /// uses (the caller then works without it).
    pub fn get_after(&self, n: usize, build: impl FnOnce() -> T) -> Option<&T> {
        if let Some(v) = self.value.get() {
            return Some(v);
        }
        if self.uses.fetch_add(1, Ordering::Relaxed) < n {
            return None;
        }
        Some(self.value.get_or_init(build))
    }
}

/// A clone keeps a built value and starts counting afresh.
impl<T: Clone> Clone for BuiltAfter<T> {
    fn clone(&self) -> Self {
        BuiltAfter { uses: AtomicUsize::new(0), value: self.value.clone() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builds_once_on_the_use_after_n() {
        let b: BuiltAfter<usize> = BuiltAfter::default();
        let mut builds = 0;
        for i in 0..5 {
            let got = b.get_after(1, || {
                builds += 1;
                7
            });
            assert_eq!(got.is_some(), i >= 1);
        }
        assert_eq!(builds, 1);
        assert_eq!(b.clone().get_after(100, || 0), Some(&7));
    }
}
