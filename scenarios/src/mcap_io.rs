//! Scenario logs as MCAP files (layout documented in `docs/mcap.md`).
//!
//! * One channel, topic [`SCENE_TOPIC`] (`/s2sim/scene`), message encoding `json`, schema [`SCENE_SCHEMA_NAME`]
//!   (`s2sim-scenario/1`, encoding `jsonschema`, data = [`SCENE_JSON_SCHEMA`]).
//! * One message per scene: the scene's complete native JSON (`s2sim-scenario/1`), byte for byte as
//!   `s2sim convert` would write it to `TOKEN.json`. `sequence` = scene index (0, 1, …), `log_time` =
//!   `publish_time` = the scene's recorded start time in ns (AV2: the sensor timestamp; CommonRoad: step × 0.1 s).
//! * A metadata record `s2sim` with `format`, `scenes` (count) and `source`.
//! * Profile `s2sim`, library `s2sim/<version>`, zstd-compressed chunks.
//!
//! Readers take messages on [`SCENE_TOPIC`] in file order (other topics are ignored), so the scene order of a file is
//! the order it was written in.

use std::collections::BTreeMap;
use std::path::Path;

/// Topic of the scene channel.
pub const SCENE_TOPIC: &str = "/s2sim/scene";
/// Schema name of the scene channel (the native format's schema id).
pub const SCENE_SCHEMA_NAME: &str = sim::format::NATIVE_SCHEMA;
/// Message encoding of the scene channel.
pub const SCENE_ENCODING: &str = "json";
/// Profile written in the MCAP header.
pub const PROFILE: &str = "s2sim";

/// A minimal JSON Schema for the scene messages (the full format is documented in the README; `s2sim score`
/// validates every field).
pub const SCENE_JSON_SCHEMA: &str = r#"{
  "$schema": "https://json-schema.org/draft/2020-12/schema",
  "title": "s2sim-scenario/1",
  "description": "One s2sim scene (native format, see the s2sim README).",
  "type": "object",
  "required": ["schema", "token", "ego", "map", "agents", "reference"],
  "properties": {
    "schema": {"const": "s2sim-scenario/1"},
    "token": {"type": "string"},
    "log_id": {"type": "string"},
    "ego": {"type": "object", "required": ["x", "y", "heading", "vx", "vy", "ax", "ay"]},
    "map": {"type": "object"},
    "agents": {"type": "object", "required": ["frames"]},
    "candidates": {"type": "array"},
    "driving_command": {"enum": ["left", "straight", "right", "unknown"]},
    "reference": {"type": "object", "required": ["mode"]}
  }
}"#;

/// Why a scene log could not be read or written.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum McapIoError {
    /// The bytes are not a readable scene log (the message says which record and why).
    #[error("{0}")]
    Corrupt(String),
    /// The file could not be read or written.
    #[error("{0}")]
    Io(String),
    /// Either of the above, in the named file.
    #[error("{path}: {inner}")]
    InFile { path: String, inner: Box<McapIoError> },
}

impl McapIoError {
    fn in_file(self, path: &Path) -> Self {
        McapIoError::InFile { path: path.display().to_string(), inner: Box::new(self) }
    }
}

/// One scene message: the timestamp and the native JSON.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneMessage {
    pub time_ns: u64,
    pub json: Vec<u8>,
}

/// Writes scenes (in order) to `path` as one MCAP file; `source` goes into the `s2sim` metadata record.
pub fn write_scenes(path: &Path, scenes: &[SceneMessage], source: &str) -> Result<(), McapIoError> {
    // Through the safe writer: atomic, never over a non-regular file.
    let mut failure: Option<String> = None;
    sim::output::write_atomic_with(path, |out| {
        write_scenes_to(out, scenes, source).map_err(|e| {
            let message = format!("cannot write MCAP: {e}");
            failure = Some(message.clone());
            std::io::Error::other(message)
        })
    })
    .map_err(|e| McapIoError::Io(failure.unwrap_or_else(|| format!("cannot write: {e}"))).in_file(path))
}

fn write_scenes_to<W: std::io::Write + std::io::Seek>(
    out: W,
    scenes: &[SceneMessage],
    source: &str,
) -> Result<(), mcap::McapError> {
    let err = |e: mcap::McapError| e;
    let mut w = mcap::WriteOptions::new()
        .profile(PROFILE)
        .library(format!("s2sim/{}", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .create(out)
        .map_err(err)?;
    let schema = w.add_schema(SCENE_SCHEMA_NAME, "jsonschema", SCENE_JSON_SCHEMA.as_bytes()).map_err(err)?;
    let channel = w.add_channel(schema, SCENE_TOPIC, SCENE_ENCODING, &BTreeMap::new()).map_err(err)?;
    for (i, s) in scenes.iter().enumerate() {
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: i as u32,
            log_time: s.time_ns,
            publish_time: s.time_ns,
        };
        w.write_to_known_channel(&header, &s.json).map_err(err)?;
    }
    let mut meta = BTreeMap::new();
    meta.insert("format".to_string(), SCENE_SCHEMA_NAME.to_string());
    meta.insert("scenes".to_string(), scenes.len().to_string());
    meta.insert("source".to_string(), source.to_string());
    w.write_metadata(&mcap::records::Metadata { name: "s2sim".into(), metadata: meta }).map_err(err)?;
    w.finish().map_err(err)?;
    Ok(())
}

/// Reads the scene messages of an MCAP file in file order. Errors name the file; a file without any message on
/// [`SCENE_TOPIC`] is an error too.
pub fn read_scenes(path: &Path) -> Result<Vec<SceneMessage>, McapIoError> {
    let buf = sim::limits::read_file(path).map_err(|e| McapIoError::Io(e.to_string()).in_file(path))?;
    read_scenes_from(&buf).map_err(|e| e.in_file(path))
}

/// Checks the top-level record lengths of an MCAP file before the `mcap` crate reads it: every record fits in the
/// file, and every chunk's uncompressed size is at most the file size limit ([`sim::limits::max_file_bytes`]), so a
/// corrupt length field cannot make the reader reserve gigabytes.
pub fn check_record_lengths(buf: &[u8]) -> Result<(), McapIoError> {
    record_lengths(buf).map_err(McapIoError::Corrupt)
}

fn record_lengths(buf: &[u8]) -> Result<(), String> {
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    if buf.len() < MAGIC.len() || &buf[..MAGIC.len()] != MAGIC {
        return Err("not a readable MCAP file: bad magic".into());
    }
    let limit = sim::limits::max_file_bytes();
    let u64_at =
        |at: usize| -> Option<u64> { buf.get(at..at + 8).map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8]))) };
    let mut at = MAGIC.len();
    while at < buf.len() {
        let op = buf[at];
        let Some(len) = u64_at(at + 1) else {
            return Err(format!("corrupt MCAP record at byte {at}: truncated header"));
        };
        let content = at + 9;
        let remaining = (buf.len() - content.min(buf.len())) as u64;
        if len > remaining {
            return Err(format!(
                "corrupt MCAP record at byte {at}: length {len} runs past the end of the file ({remaining} bytes left)"
            ));
        }
        if op == 0x0F {
            // Footer: the trailing magic follows.
            return Ok(());
        }
        if op == 0x06 {
            // Chunk: message_start_time, message_end_time, uncompressed_size, ...
            let size = u64_at(content + 16).ok_or_else(|| format!("corrupt MCAP chunk at byte {at}: truncated"))?;
            if size > limit {
                return Err(format!(
                    "corrupt or oversized MCAP chunk at byte {at}: uncompressed size {size} bytes is over the size limit of {limit} bytes (--max-file-mb)"
                ));
            }
        }
        at = content + len as usize;
    }
    Ok(())
}

/// [`read_scenes`] on bytes. Read with `mcap`'s sans-io reader and a record length limit (the size of the file
/// or the file size limit, whichever is larger: chunk contents may exceed the file), because its `MessageStream`
/// sets none inside chunks and so trusts any length field it decompresses.
pub fn read_scenes_from(buf: &[u8]) -> Result<Vec<SceneMessage>, McapIoError> {
    read_scene_messages(buf).map_err(McapIoError::Corrupt)
}

fn read_scene_messages(buf: &[u8]) -> Result<Vec<SceneMessage>, String> {
    use mcap::records::Record;
    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
    record_lengths(buf)?;
    let limit = (sim::limits::max_file_bytes().min(usize::MAX as u64) as usize).max(buf.len());
    let mut reader = LinearReader::new_with_options(LinearReaderOptions::default().with_record_length_limit(limit));
    let mut rest = buf;
    let mut channels: BTreeMap<u16, (String, String)> = BTreeMap::new();
    let mut out = Vec::new();
    let mut records = 0usize;
    while let Some(event) = reader.next_event() {
        let event = event.map_err(|e| format!("corrupt MCAP record after {} messages: {e}", out.len()))?;
        match event {
            LinearReadEvent::ReadRequest(need) => {
                let len = need.min(rest.len());
                reader.insert(len).copy_from_slice(&rest[..len]);
                reader.notify_read(len);
                rest = &rest[len..];
            }
            LinearReadEvent::Record { data, opcode } => {
                records += 1;
                let record = mcap::parse_record(opcode, data)
                    .map_err(|e| format!("corrupt MCAP record {records} (after {} messages): {e}", out.len()))?;
                match record {
                    Record::Channel(c) => {
                        channels.insert(c.id, (c.topic, c.message_encoding));
                    }
                    Record::Message { header, data } => {
                        let (topic, encoding) = channels.get(&header.channel_id).ok_or_else(|| {
                            format!(
                                "corrupt MCAP record after {} messages: message on unknown channel {}",
                                out.len(),
                                header.channel_id
                            )
                        })?;
                        if topic != SCENE_TOPIC {
                            continue;
                        }
                        if encoding != SCENE_ENCODING {
                            return Err(format!(
                                "channel {SCENE_TOPIC} has message encoding `{encoding}`, expected `{SCENE_ENCODING}`"
                            ));
                        }
                        out.push(SceneMessage { time_ns: header.log_time, json: data.into_owned() });
                    }
                    _ => {}
                }
            }
        }
    }
    if out.is_empty() {
        return Err(format!("no messages on topic {SCENE_TOPIC} (not an s2sim scenario log)"));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("s2sim-mcap-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn round_trip_keeps_bytes_order_and_times() {
        let d = tmp("rt");
        let p = d.join("a.mcap");
        let scenes: Vec<SceneMessage> = (0..5)
            .map(|i| SceneMessage {
                time_ns: 1000 * (5 - i),
                json: format!("{{\"token\": \"s{i}\", \"x\": 0.1}}").into_bytes(),
            })
            .collect();
        write_scenes(&p, &scenes, "test").unwrap();
        assert_eq!(read_scenes(&p).unwrap(), scenes);
        std::fs::remove_dir_all(&d).ok();
    }

    /// A chunk whose uncompressed-size field claims 4 GiB, or a record whose length runs past the end, is refused
    /// before anything is reserved.
    #[test]
    fn corrupt_length_fields_are_refused() {
        let d = tmp("lengths");
        let p = d.join("a.mcap");
        write_scenes(&p, &[SceneMessage { time_ns: 0, json: b"{}".to_vec() }], "t").unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert!(check_record_lengths(&bytes).is_ok());
        // Find the chunk record (opcode 0x06) by walking the records.
        let mut at = 8;
        while bytes[at] != 0x06 {
            at += 9 + u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        }
        let mut big = bytes.clone();
        big[at + 9 + 16..at + 9 + 24].copy_from_slice(&(4u64 << 30).to_le_bytes());
        let e = read_scenes_from(&big).unwrap_err();
        assert!(matches!(e, McapIoError::Corrupt(_)), "{e:?}");
        let e = e.to_string();
        assert!(e.contains("uncompressed size 4294967296"), "{e}");
        let mut long = bytes.clone();
        long[at + 1..at + 9].copy_from_slice(&(1u64 << 40).to_le_bytes());
        let e = read_scenes_from(&long).unwrap_err().to_string();
        assert!(e.contains("runs past the end"), "{e}");
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn failures_name_the_file() {
        let d = tmp("bad");
        let p = d.join("garbage.mcap");
        std::fs::write(&p, b"this is not an mcap file at all").unwrap();
        let e = read_scenes(&p).unwrap_err().to_string();
        assert!(e.contains("garbage.mcap") && e.contains("MCAP"), "{e}");
        let e = read_scenes(&d.join("missing.mcap")).unwrap_err();
        assert!(matches!(&e, McapIoError::InFile { inner, .. } if matches!(**inner, McapIoError::Io(_))), "{e:?}");
        let e = e.to_string();
        assert!(e.contains("missing.mcap") && e.contains("cannot read"), "{e}");
        // Truncated file.
        let good = d.join("good.mcap");
        write_scenes(&good, &[SceneMessage { time_ns: 0, json: b"{}".to_vec() }], "t").unwrap();
        let bytes = std::fs::read(&good).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        assert!(read_scenes(&p).is_err());
        // Empty log.
        write_scenes(&good, &[], "t").unwrap();
        let e = read_scenes(&good).unwrap_err().to_string();
        assert!(e.contains("no messages on topic /s2sim/scene"), "{e}");
        std::fs::remove_dir_all(&d).ok();
    }
}
