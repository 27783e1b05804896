//! How the scene format's agent frames (`agents.frames`) serialise: as JSON writes them for human-readable formats,
//! and column by column for binary ones (the prepared-scene cache's MessagePack): the distinct track ids once, as
//! one UTF-8 byte string with their end offsets; then per frame its time (native frames) or none (oracle frames),
//! each box's id as an index into those, the kinds as one byte each and the eight numbers of each box
//! (`x, y, heading, length, width, height, vx, vy`) as one byte string of little-endian `f64`s. A box in JSON is
//! a map of ten named fields; in this form it costs no key comparisons, no number parsing and no UTF-8 check of
//! its own (a track's id, repeated in every frame, is checked once).
//!
//! The choice follows serde's `is_human_readable` (true for JSON, false for MessagePack), so JSON files are read
//! and written exactly as before. Columns of different lengths, a byte string of the wrong length, an id index past
//! the ids, id ends out of order or off a character boundary, an unknown kind byte, or ids whose copies would take
//! more than four times the boxes' number bytes (a long id named by many boxes) are errors; the values are checked
//! later with the rest of the scene.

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

/// All frames: the distinct track ids once (their UTF-8 concatenated, and where each ends), then each frame.
#[derive(Serialize, Deserialize)]
struct Table {
    #[serde(with = "bytes")]
    id_text: Vec<u8>,
    /// Little-endian `u32` end offsets into `id_text`, increasing.
    #[serde(with = "bytes")]
    id_ends: Vec<u8>,
    frames: Vec<Columns>,
}

/// One frame, column by column.
#[derive(Serialize, Deserialize)]
struct Columns {
    time_s: Option<f64>,
    /// Little-endian `u32` indices into the table's ids, one a box.
    #[serde(with = "bytes")]
    ids: Vec<u8>,
    #[serde(with = "bytes")]
    kinds: Vec<u8>,
    #[serde(with = "bytes")]
    values: Vec<u8>,
}

/// A little-endian `u32` of a 4-byte chunk (the binary forms' index words).
pub(crate) fn u32_le(c: &[u8]) -> u32 {
    // `c` has exactly 4 bytes (every caller takes `chunks_exact(4)`).
    u32::from_le_bytes([c[0], c[1], c[2], c[3]])
}

fn table<E: serde::ser::Error>(frames: &[RawFrame]) -> Result<Table, E> {
    let mut index: foldhash::HashMap<&str, u32> = foldhash::HashMap::default();
    let (mut id_text, mut id_ends) = (Vec::new(), Vec::new());
    let mut out = Vec::with_capacity(frames.len());
    for frame in frames {
        let (time_s, boxes) = match frame {
            RawFrame::Timed(t) => (Some(t.time_s), &t.boxes),
            RawFrame::Plain(b) => (None, b),
        };
        let mut ids = Vec::with_capacity(4 * boxes.len());
        let mut values = Vec::with_capacity(boxes.len() * VALUES * 8);
        for b in boxes {
            let next = index.len();
            let i = *index.entry(&b.id).or_insert_with(|| {
                id_text.extend_from_slice(b.id.as_bytes());
                id_ends.push(id_text.len());
                next as u32
            });
            ids.extend_from_slice(&i.to_le_bytes());
            for v in [b.x, b.y, b.heading, b.length, b.width, b.height, b.vx, b.vy] {
                values.extend_from_slice(&v.to_le_bytes());
            }
        }
        out.push(Columns { time_s, ids, kinds: boxes.iter().map(|b| kind_byte(b.kind)).collect(), values });
    }
    if index.len() > u32::MAX as usize || id_text.len() > u32::MAX as usize {
        return Err(E::custom("agent frames too large for the binary form"));
    }
    let id_ends = id_ends.iter().flat_map(|&e| (e as u32).to_le_bytes()).collect();
    Ok(Table { id_text, id_ends, frames: out })
}

/// The table's ids, checked: valid UTF-8, ends increasing within the text and each on a character boundary.
fn table_ids<E: Error>(t: &Table) -> Result<Vec<&str>, E> {
    let text = std::str::from_utf8(&t.id_text).map_err(|_| E::custom("agent ids are not UTF-8"))?;
    if t.id_ends.len() % 4 != 0 {
        return Err(E::custom(format!("{} bytes of agent id ends, not a multiple of 4", t.id_ends.len())));
    }
    let mut ids = Vec::with_capacity(t.id_ends.len() / 4);
    let mut start = 0usize;
    for c in t.id_ends.chunks_exact(4) {
        let end = u32_le(c) as usize;
        let id = text.get(start..end).ok_or_else(|| E::custom(format!("agent id ends {start}..{end} out of place")))?;
        ids.push(id);
        start = end;
    }
    if start != text.len() {
        return Err(E::custom("agent id text runs past its last id"));
    }
    Ok(ids)
}

fn frame<E: Error>(ids: &[std::sync::Arc<str>], c: Columns) -> Result<RawFrame, E> {
    let n = c.kinds.len();
    if c.ids.len() != 4 * n || c.values.len() != n * VALUES * 8 {
        return Err(E::custom(format!(
            "frame columns disagree: {} id bytes, {n} kinds, {} value bytes",
            c.ids.len(),
            c.values.len()
        )));
    }
    let mut boxes = Vec::with_capacity(n);
    for ((i, &k), row) in c.ids.chunks_exact(4).zip(&c.kinds).zip(c.values.chunks_exact(VALUES * 8)) {
        let kind = *KINDS.get(k as usize).ok_or_else(|| E::custom(format!("unknown agent kind byte {k}")))?;
        let i = u32_le(i) as usize;
        let id = ids.get(i).ok_or_else(|| E::custom(format!("agent id index {i} past the {} ids", ids.len())))?;
        // `row` has exactly 64 bytes (chunks_exact): the eight numbers.
        let v = |i: usize| crate::binary_points::f64_at(row, i);
        boxes.push(AgentBox {
            id: id.clone(),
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
    table::<S::Error>(frames)?.serialize(s)
}

/// Deserialises the frames (see the module doc).
pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<RawFrame>, D::Error> {
    if d.is_human_readable() {
        return Vec::<RawFrame>::deserialize(d);
    }
    let mut t = Table::deserialize(d)?;
    let frames = std::mem::take(&mut t.frames);
    let ids = table_ids::<D::Error>(&t)?;
    // Each box gets its own copy of its id, so a long id named by many boxes would make the frames far larger
    // than the entry: the copies may take at most [`ID_BYTES_PER_VALUE_BYTE`] times the boxes' own number bytes
    // (plus the ids' text), far above any real scene's (track tokens are ≈ 0.5 of them).
    let value_bytes: usize = frames.iter().map(|c| c.values.len()).sum();
    let budget = value_bytes.saturating_mul(ID_BYTES_PER_VALUE_BYTE).saturating_add(t.id_text.len());
    let mut copied = 0usize;
    for c in &frames {
        for i in c.ids.chunks_exact(4) {
            copied = copied.saturating_add(ids.get(u32_le(i) as usize).map_or(0, |id| id.len()));
        }
    }
    if copied > budget {
        return Err(D::Error::custom(format!("agent ids of {copied} bytes in all, more than the frames allow")));
    }
    // One shared string a track: its boxes in every frame hold it (a count each, not a copy).
    let ids: Vec<std::sync::Arc<str>> = ids.into_iter().map(std::sync::Arc::from).collect();
    frames.into_iter().map(|c| frame(&ids, c)).collect()
}

/// Bytes of box ids allowed per byte of box numbers in the binary form ([`deserialize`]).
const ID_BYTES_PER_VALUE_BYTE: usize = 4;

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
                    let v: Vec<(std::sync::Arc<str>, AgentKind, Vec<u64>)> = boxes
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
    fn disagreeing_columns_bad_ids_and_unknown_kinds_are_errors() {
        let decode = |t: Table| {
            let bytes = rmp_serde::to_vec_named(&t).unwrap();
            deserialize(&mut rmp_serde::Deserializer::new(&bytes[..])).map_err(|e| e.to_string())
        };
        let words = |w: &[u32]| w.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
        let c = |ids: &[u32], kinds: Vec<u8>, values: usize| Columns {
            time_s: None,
            ids: words(ids),
            kinds,
            values: vec![0; values],
        };
        let t = |text: &[u8], ends: &[u32], frames: Vec<Columns>| Table {
            id_text: text.to_vec(),
            id_ends: words(ends),
            frames,
        };
        let e = decode(t(b"ab", &[1, 2], vec![c(&[0, 1], vec![0], 128)])).unwrap_err();
        assert!(e.contains("disagree"), "{e}");
        let e = decode(t(b"ab", &[1, 2], vec![c(&[0], vec![0], 63)])).unwrap_err();
        assert!(e.contains("disagree"), "{e}");
        let e = decode(t(b"ab", &[1, 2], vec![c(&[0], vec![7], 64)])).unwrap_err();
        assert!(e.contains("kind byte 7"), "{e}");
        let e = decode(t(b"ab", &[1, 2], vec![c(&[2], vec![0], 64)])).unwrap_err();
        assert!(e.contains("index 2"), "{e}");
        let e = decode(t(b"ab", &[2, 1], vec![])).unwrap_err();
        assert!(e.contains("out of place"), "{e}");
        let e = decode(t(b"ab", &[1, 3], vec![])).unwrap_err();
        assert!(e.contains("out of place"), "{e}");
        let e = decode(t(b"ab", &[1], vec![])).unwrap_err();
        assert!(e.contains("runs past"), "{e}");
        let e = decode(t("é".as_bytes(), &[1, 2], vec![])).unwrap_err();
        assert!(e.contains("out of place"), "{e}");
        let e = decode(t(&[0xff], &[1], vec![])).unwrap_err();
        assert!(e.contains("UTF-8"), "{e}");
        // A long id named by many boxes: more copies than the frames allow.
        let long = vec![b'x'; 4096];
        let many: Vec<u32> = vec![0; 200];
        let e = decode(t(&long, &[4096], vec![c(&many, vec![0; 200], 200 * 64)])).unwrap_err();
        assert!(e.contains("more than the frames allow"), "{e}");
        let mut ragged = t(b"ab", &[1, 2], vec![]);
        ragged.id_ends.pop();
        assert!(decode(ragged).unwrap_err().contains("multiple of 4"));
        let ok = decode(t(b"ab", &[1, 2], vec![c(&[1, 1], vec![6, 0], 128)])).unwrap();
        assert!(
            matches!(&ok[..], [RawFrame::Plain(b)] if b[0].kind == AgentKind::GenericObject && &*b[0].id == "b" && &*b[1].id == "b")
        );
    }
}
