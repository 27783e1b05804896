//! How the scene format's agent frames (`agents.frames`) serialise: as JSON writes them for human-readable formats,
//! and column by column for binary ones (the prepared-scene cache's MessagePack): per frame its time (native
//! frames) or none (oracle frames), the track ids, the kinds as one byte each and the eight numbers of each box
//! (`x, y, heading, length, width, height, vx, vy`) as one byte string of little-endian `f64`s. A box in JSON is
//! a map of ten named fields; in this form it costs no key comparisons and no number parsing.
//!
//! The choice follows serde's `is_human_readable` (true for JSON, false for MessagePack), so JSON files are read
//! and written exactly as before. Columns of different lengths, a byte string of the wrong length or an unknown
//! kind byte are errors; the values are checked later with the rest of the scene.

use serde::de::Error;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::format::{RawFrame, RawTimedFrame};
use crate::scenario::{AgentBox, AgentKind};

/// The kinds in the order of their byte.
const KINDS: [AgentKind; 7] = [
    AgentKind::Vehicle,
    AgentKind::Pedestrian,
    AgentKind::Bicycle,
    AgentKind::TrafficCone,
    AgentKind::Barrier,
    AgentKind::CzoneSign,
    AgentKind::GenericObject,
];

fn kind_byte(k: AgentKind) -> u8 {
    // Every kind is in KINDS (the list names all seven variants), so the search always finds it.
    KINDS.iter().position(|&x| x == k).unwrap_or(0) as u8
}

/// Numbers per box.
const VALUES: usize = 8;

/// One frame, column by column.
#[derive(Serialize, Deserialize)]
struct Columns {
    time_s: Option<f64>,
    ids: Vec<String>,
    #[serde(with = "bytes")]
    kinds: Vec<u8>,
    #[serde(with = "bytes")]
    values: Vec<u8>,
}

fn columns(frame: &RawFrame) -> Columns {
    let (time_s, boxes) = match frame {
        RawFrame::Timed(t) => (Some(t.time_s), &t.boxes),
        RawFrame::Plain(b) => (None, b),
    };
    let mut values = Vec::with_capacity(boxes.len() * VALUES * 8);
    for b in boxes {
        for v in [b.x, b.y, b.heading, b.length, b.width, b.height, b.vx, b.vy] {
            values.extend_from_slice(&v.to_le_bytes());
        }
    }
    Columns {
        time_s,
        ids: boxes.iter().map(|b| b.id.clone()).collect(),
        kinds: boxes.iter().map(|b| kind_byte(b.kind)).collect(),
        values,
    }
}

fn frame<E: Error>(c: Columns) -> Result<RawFrame, E> {
    let n = c.ids.len();
    if c.kinds.len() != n || c.values.len() != n * VALUES * 8 {
        return Err(E::custom(format!(
            "frame columns disagree: {n} ids, {} kinds, {} value bytes",
            c.kinds.len(),
            c.values.len()
        )));
    }
    let mut boxes = Vec::with_capacity(n);
    for ((id, &k), row) in c.ids.into_iter().zip(&c.kinds).zip(c.values.chunks_exact(VALUES * 8)) {
        let kind = *KINDS.get(k as usize).ok_or_else(|| E::custom(format!("unknown agent kind byte {k}")))?;
        // `row` has exactly 64 bytes (chunks_exact): the eight numbers.
        let v = |i: usize| crate::binary_points::f64_at(row, i);
        boxes.push(AgentBox {
            id,
            kind,
            x: v(0),
            y: v(1),
            heading: v(2),
            length: v(3),
            width: v(4),
            height: v(5),
            vx: v(6),
            vy: v(7),
        });
    }
    Ok(match c.time_s {
        Some(time_s) => RawFrame::Timed(RawTimedFrame { time_s, boxes }),
        None => RawFrame::Plain(boxes),
    })
}

/// Serialises the frames (see the module doc).
pub fn serialize<S: Serializer>(frames: &[RawFrame], s: S) -> Result<S::Ok, S::Error> {
    if s.is_human_readable() {
        return frames.serialize(s);
    }
    s.collect_seq(frames.iter().map(columns))
}

/// Deserialises the frames (see the module doc).
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<RawFrame>, D::Error> {
    if d.is_human_readable() {
        return Vec::<RawFrame>::deserialize(d);
    }
    Vec::<Columns>::deserialize(d)?.into_iter().map(frame).collect()
}

/// A byte string field (serde writes `Vec<u8>` as a list of numbers unless told).
pub(crate) mod bytes {
    use serde::de::{Error, SeqAccess, Visitor};
    use serde::{Deserializer, Serializer};

    pub fn serialize<S: Serializer>(b: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(b)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Vec<u8>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a byte string")
            }
            fn visit_bytes<E: Error>(self, b: &[u8]) -> Result<Vec<u8>, E> {
                Ok(b.to_vec())
            }
            fn visit_byte_buf<E: Error>(self, b: Vec<u8>) -> Result<Vec<u8>, E> {
                Ok(b)
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<u8>, A::Error> {
                let mut out = Vec::new();
                while let Some(x) = seq.next_element::<u8>()? {
                    out.push(x);
                }
                Ok(out)
            }
        }
        d.deserialize_bytes(V)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize, Deserialize)]
    struct T {
        #[serde(with = "crate::binary_frames")]
        frames: Vec<RawFrame>,
    }

    fn b(id: &str, kind: AgentKind, x: f64) -> AgentBox {
        AgentBox {
            id: id.into(),
            kind,
            x,
            y: -0.0,
            heading: 0.3,
            length: 4.5,
            width: 1.9,
            height: 1.6,
            vx: 5e-324,
            vy: -2.0,
        }
    }

    fn frames() -> Vec<RawFrame> {
        vec![
            RawFrame::Plain(vec![b("a", AgentKind::Vehicle, 1.0), b("cone", AgentKind::TrafficCone, 1e300)]),
            RawFrame::Plain(Vec::new()),
            RawFrame::Timed(RawTimedFrame { time_s: 0.5, boxes: KINDS.iter().map(|&k| b("k", k, 0.1)).collect() }),
        ]
    }

    #[test]
    fn json_is_unchanged_and_binary_round_trips_bit_for_bit() {
        let t = T { frames: frames() };
        let json = serde_json::to_string(&t).unwrap();
        assert_eq!(json, format!("{{\"frames\":{}}}", serde_json::to_string(&frames()).unwrap()));
        let from_json: T = serde_json::from_str(&json).unwrap();
        let bin = rmp_serde::to_vec_named(&t).unwrap();
        let from_bin: T = rmp_serde::from_slice(&bin).unwrap();
        let bits = |t: &T| {
            t.frames
                .iter()
                .map(|f| match f {
                    RawFrame::Timed(t) => (Some(t.time_s.to_bits()), t.boxes.clone()),
                    RawFrame::Plain(b) => (None, b.clone()),
                })
                .map(|(time, boxes)| {
                    let v: Vec<(String, AgentKind, Vec<u64>)> = boxes
                        .iter()
                        .map(|b| {
                            let n = [b.x, b.y, b.heading, b.length, b.width, b.height, b.vx, b.vy];
                            (b.id.clone(), b.kind, n.iter().map(|x| x.to_bits()).collect())
                        })
                        .collect();
                    (time, v)
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&from_bin), bits(&t));
        assert_eq!(bits(&from_json), bits(&t));
    }

    #[test]
    fn disagreeing_columns_and_unknown_kinds_are_errors() {
        let decode = |c: Columns| {
            let bytes = rmp_serde::to_vec_named(&vec![c]).unwrap();
            deserialize(&mut rmp_serde::Deserializer::new(&bytes[..])).map_err(|e| e.to_string())
        };
        let c = |ids: usize, kinds: Vec<u8>, values: usize| Columns {
            time_s: None,
            ids: (0..ids).map(|i| i.to_string()).collect(),
            kinds,
            values: vec![0; values],
        };
        let e = decode(c(2, vec![0], 128)).unwrap_err();
        assert!(e.contains("disagree"), "{e}");
        let e = decode(c(1, vec![0], 63)).unwrap_err();
        assert!(e.contains("disagree"), "{e}");
        let e = decode(c(1, vec![7], 64)).unwrap_err();
        assert!(e.contains("kind byte 7"), "{e}");
        assert!(
            matches!(&decode(c(1, vec![6], 64)).unwrap()[..], [RawFrame::Plain(b)] if b[0].kind == AgentKind::GenericObject)
        );
    }
}
