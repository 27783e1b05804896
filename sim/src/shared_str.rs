//! Serde for a shared string (`Arc<str>`, the track token of every box of a track): written as a string, read
//! from one in a single allocation (serde's own `Arc<str>` support reads a `Box<str>` and copies it again).
//!
//! # Examples
//!
//! ```
//! #[derive(serde::Serialize, serde::Deserialize)]
//! struct Box_ {
//!     #[serde(with = "sim::shared_str")]
//!     id: std::sync::Arc<str>,
//! }
//! let b: Box_ = serde_json::from_str(r#"{"id": "car_3"}"#).unwrap();
//! assert_eq!(&*b.id, "car_3");
//! assert_eq!(serde_json::to_string(&b).unwrap(), r#"{"id":"car_3"}"#);
//! ```

use std::sync::Arc;

use serde::de::{Error, Visitor};
use serde::{Deserializer, Serializer};

/// Writes the string.
pub fn serialize<S: Serializer>(s: &Arc<str>, ser: S) -> Result<S::Ok, S::Error> {
    ser.serialize_str(s)
}

/// Reads a string into a new shared one.
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Arc<str>, D::Error> {
    struct V;
    impl Visitor<'_> for V {
        type Value = Arc<str>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a string")
        }
        fn visit_str<E: Error>(self, s: &str) -> Result<Arc<str>, E> {
            Ok(Arc::from(s))
        }
    }
    d.deserialize_str(V)
}

#[cfg(test)]
mod tests {
    #[derive(serde::Serialize, serde::Deserialize, Debug, PartialEq)]
    struct T {
        #[serde(with = "crate::shared_str")]
        id: std::sync::Arc<str>,
    }

    #[test]
    fn strings_round_trip_and_other_types_are_errors() {
        for s in ["", "ped_12", "é\"\\\n", &"x".repeat(5000)] {
            let t = T { id: s.into() };
            let json = serde_json::to_string(&t).unwrap();
            assert_eq!(serde_json::from_str::<T>(&json).unwrap(), t);
        }
        let e = serde_json::from_str::<T>(r#"{"id": 5}"#).unwrap_err().to_string();
        assert!(e.contains("expected a string"), "{e}");
    }
}
