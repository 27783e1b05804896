//! Equality of two ids (track tokens, map object ids): the answer of `==` on their bytes, without a call into the
//! C library's `memcmp` for the short ids scenes are made of.
//!
//! Scheme: equal lengths first; then ids of up to 16 bytes are compared as two overlapping words (4 or 8 bytes
//! from each end, which together cover every byte) or, below 4 bytes, byte by byte at both ends and the middle;
//! longer ids fall back to the slice comparison. A frame's boxes are matched to their tracks by id in every frame
//! of a scene, and for ids of 2–16 bytes the library call cost more than the comparison.
//!
//! # Examples
//!
//! ```
//! use sim::same_id::{same_id, IdKey};
//! assert!(same_id("ped_12", "ped_12"));
//! assert!(!same_id("ped_12", "ped_13"));
//! let mut tracks = std::collections::HashMap::new();
//! tracks.insert(IdKey("car_3"), 0usize);
//! assert_eq!(tracks.get(&IdKey("car_3")), Some(&0));
//! ```

use std::hash::{Hash, Hasher};

/// Whether `a` and `b` are the same id (byte for byte, as `a == b`).
#[inline]
pub fn same_id(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    let n = a.len();
    if n != b.len() {
        return false;
    }
    match n {
        0 => true,
        1..=3 => a[0] == b[0] && a[n / 2] == b[n / 2] && a[n - 1] == b[n - 1],
        4..=7 => word4(a, 0) == word4(b, 0) && word4(a, n - 4) == word4(b, n - 4),
        8..=16 => word8(a, 0) == word8(b, 0) && word8(a, n - 8) == word8(b, n - 8),
        _ => a == b,
    }
}

#[inline(always)]
fn word4(s: &[u8], at: usize) -> u32 {
    let mut w = [0u8; 4];
    w.copy_from_slice(&s[at..at + 4]);
    u32::from_ne_bytes(w)
}

#[inline(always)]
fn word8(s: &[u8], at: usize) -> u64 {
    let mut w = [0u8; 8];
    w.copy_from_slice(&s[at..at + 8]);
    u64::from_ne_bytes(w)
}

/// An id as a hash-map key compared with [`same_id`] (hashed as the `str` it holds, so equal ids hash alike).
#[derive(Clone, Copy, Debug)]
pub struct IdKey<'a>(pub &'a str);

impl PartialEq for IdKey<'_> {
    #[inline]
    fn eq(&self, other: &Self) -> bool {
        same_id(self.0, other.0)
    }
}

impl Eq for IdKey<'_> {}

impl Hash for IdKey<'_> {
    #[inline]
    fn hash<H: Hasher>(&self, h: &mut H) {
        self.0.hash(h);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_answer_is_that_of_the_bytes_for_every_length_and_every_differing_byte() {
        for n in 0..40usize {
            let a: String = (0..n).map(|i| (b'a' + (i % 26) as u8) as char).collect();
            assert!(same_id(&a, &a.clone()), "{n}");
            for at in 0..n {
                let mut b = a.clone().into_bytes();
                b[at] = b'Z';
                let b = String::from_utf8(b).unwrap();
                assert!(!same_id(&a, &b) && a != b, "{n} {at}");
            }
            let longer = format!("{a}x");
            assert!(!same_id(&a, &longer) && !same_id(&longer, &a));
        }
        // Multi-byte characters: bytes, not characters, are compared.
        assert!(same_id("é_1", "é_1") && !same_id("é_1", "è_1"));
    }

    #[test]
    fn keys_find_what_was_inserted() {
        let ids = ["a", "ab", "abc", "abcd", "ped_12", "0123456789abcdef", "0123456789abcdef0", ""];
        let map: std::collections::HashMap<IdKey, usize> = ids.iter().enumerate().map(|(i, s)| (IdKey(s), i)).collect();
        for (i, s) in ids.iter().enumerate() {
            let owned = s.to_string();
            assert_eq!(map.get(&IdKey(&owned)), Some(&i));
        }
        assert_eq!(map.get(&IdKey("ped_13")), None);
    }
}
