//! How the scene format's point lists (`polygon`, `centerline`, `route_centerline`) serialise: as JSON writes them
//! (`[[x, y], ...]`) for human-readable formats, and as one byte string of little-endian `f64` pairs for binary ones
//! (the prepared-scene cache's MessagePack), which decodes at memory speed instead of one tagged number at a time.
//!
//! The choice follows serde's `is_human_readable` (true for JSON, false for MessagePack), so JSON files are read
//! and written exactly as before. Reading a binary list also accepts the plain sequence form; a byte string whose
//! length is not a multiple of 16 is an error. The values are checked later, with everything else in the scene.
//!
//! # Examples
//!
//! ```
//! #[derive(serde::Serialize, serde::Deserialize, PartialEq, Debug)]
//! struct Ring {
//!     #[serde(with = "sim::binary_points")]
//!     polygon: Vec<[f64; 2]>,
//! }
//! let r = Ring { polygon: vec![[1.0, 2.0], [3.5, -4.0]] };
//! assert_eq!(serde_json::to_string(&r).unwrap(), r#"{"polygon":[[1.0,2.0],[3.5,-4.0]]}"#);
//! ```

use serde::de::{Error, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Serialises a point list (see the module doc).
pub fn serialize<S: Serializer>(points: &[[f64; 2]], s: S) -> Result<S::Ok, S::Error> {
    if s.is_human_readable() {
        return points.serialize(s);
    }
    let mut bytes = Vec::with_capacity(points.len() * 16);
    for p in points {
        bytes.extend_from_slice(&p[0].to_le_bytes());
        bytes.extend_from_slice(&p[1].to_le_bytes());
    }
    s.serialize_bytes(&bytes)
}

/// Deserialises a point list (see the module doc).
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<[f64; 2]>, D::Error> {
    if d.is_human_readable() {
        return Vec::<[f64; 2]>::deserialize(d);
    }
    d.deserialize_bytes(PointsVisitor)
}

/// The same for an optional list (`None` stays absent, as `skip_serializing_if` leaves it).
pub mod option {
    use super::*;

    pub fn serialize<S: Serializer>(points: &Option<Vec<[f64; 2]>>, s: S) -> Result<S::Ok, S::Error> {
        match points {
            None => s.serialize_none(),
            Some(p) => s.serialize_some(&Wrap(p)),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<[f64; 2]>>, D::Error> {
        Ok(Option::<Unwrap>::deserialize(d)?.map(|u| u.0))
    }

    struct Wrap<'a>(&'a [[f64; 2]]);

    impl Serialize for Wrap<'_> {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            super::serialize(self.0, s)
        }
    }

    struct Unwrap(Vec<[f64; 2]>);

    impl<'de> Deserialize<'de> for Unwrap {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            super::deserialize(d).map(Unwrap)
        }
    }
}

/// The `i`-th little-endian `f64` of `bytes`, which holds at least `8 · (i + 1)` bytes (callers pass chunks of a
/// known length).
#[inline]
pub(crate) fn f64_at(bytes: &[u8], i: usize) -> f64 {
    // One range check and an 8-byte load (a byte-by-byte `from_fn` checked each byte and was not inlined).
    let mut le = [0u8; 8];
    le.copy_from_slice(&bytes[8 * i..8 * i + 8]);
    f64::from_le_bytes(le)
}

struct PointsVisitor;

impl<'de> Visitor<'de> for PointsVisitor {
    type Value = Vec<[f64; 2]>;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a list of [x, y] points, or their little-endian f64 bytes")
    }

    fn visit_bytes<E: Error>(self, b: &[u8]) -> Result<Self::Value, E> {
        if b.len() % 16 != 0 {
            return Err(E::custom(format!("{} bytes of points, not a multiple of 16", b.len())));
        }
        Ok(b.chunks_exact(16)
            // `c` has exactly 16 bytes (chunks_exact): two f64s.
            .map(|c| [f64_at(c, 0), f64_at(c, 1)])
            .collect())
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut out = Vec::new();
        while let Some(p) = seq.next_element::<[f64; 2]>()? {
            out.push(p);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize, Deserialize, PartialEq, Debug)]
    struct T {
        #[serde(with = "crate::binary_points")]
        a: Vec<[f64; 2]>,
        #[serde(default, skip_serializing_if = "Option::is_none", with = "crate::binary_points::option")]
        b: Option<Vec<[f64; 2]>>,
    }

    #[test]
    fn json_is_unchanged_and_binary_round_trips_bit_for_bit() {
        let v = T { a: vec![[0.1, -0.0], [f64::MAX, 5e-324], [1e300, -7.25]], b: Some(vec![[2.0, 3.0]]) };
        let json = serde_json::to_string(&v).unwrap();
        assert_eq!(json, r#"{"a":[[0.1,-0.0],[1.7976931348623157e+308,5e-324],[1e+300,-7.25]],"b":[[2.0,3.0]]}"#);
        assert_eq!(serde_json::from_str::<T>(&json).unwrap(), v);
        let none = T { a: Vec::new(), b: None };
        assert_eq!(serde_json::to_string(&none).unwrap(), r#"{"a":[]}"#);
        assert_eq!(serde_json::from_str::<T>(r#"{"a":[]}"#).unwrap(), none);
        for t in [&v, &none] {
            let bin = rmp_serde::to_vec_named(t).unwrap();
            let back: T = rmp_serde::from_slice(&bin).unwrap();
            assert_eq!(format!("{back:?}"), format!("{t:?}"));
            let bits = |t: &T| t.a.iter().flatten().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&back), bits(t));
        }
        // The binary form is bytes (16 per point), and a plain sequence is read too.
        let bin = rmp_serde::to_vec_named(&v).unwrap();
        assert!(bin.len() < 100 + 16 * 4, "{}", bin.len());
        #[derive(Serialize)]
        struct Plain {
            a: Vec<[f64; 2]>,
        }
        let plain = rmp_serde::to_vec_named(&Plain { a: vec![[1.0, 2.0]] }).unwrap();
        assert_eq!(rmp_serde::from_slice::<T>(&plain).unwrap().a, vec![[1.0, 2.0]]);
    }

    #[test]
    fn a_ragged_byte_string_is_an_error() {
        #[derive(Serialize)]
        struct Raw {
            #[serde(with = "serde_bytes_like")]
            a: Vec<u8>,
        }
        mod serde_bytes_like {
            pub fn serialize<S: serde::Serializer>(b: &[u8], s: S) -> Result<S::Ok, S::Error> {
                s.serialize_bytes(b)
            }
        }
        let bin = rmp_serde::to_vec_named(&Raw { a: vec![0; 17] }).unwrap();
        let e = rmp_serde::from_slice::<T>(&bin).unwrap_err().to_string();
        assert!(e.contains("17 bytes"), "{e}");
    }
}
