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
use std::io::BufWriter;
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

/// One scene message: the timestamp and the native JSON.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneMessage {
    pub time_ns: u64,
    pub json: Vec<u8>,
}

/// Writes scenes (in order) to `path` as one MCAP file; `source` goes into the `s2sim` metadata record.
pub fn write_scenes(path: &Path, scenes: &[SceneMessage], source: &str) -> Result<(), String> {
    let err = |e: mcap::McapError| format!("{}: cannot write MCAP: {e}", path.display());
    let file = std::fs::File::create(path).map_err(|e| format!("{}: cannot create: {e}", path.display()))?;
    let mut w = mcap::WriteOptions::new()
        .profile(PROFILE)
        .library(format!("s2sim/{}", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .create(BufWriter::new(file))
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
pub fn read_scenes(path: &Path) -> Result<Vec<SceneMessage>, String> {
    let buf = std::fs::read(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    read_scenes_from(&buf).map_err(|e| format!("{}: {e}", path.display()))
}

/// [`read_scenes`] on bytes.
pub fn read_scenes_from(buf: &[u8]) -> Result<Vec<SceneMessage>, String> {
    let stream = mcap::MessageStream::new(buf).map_err(|e| format!("not a readable MCAP file: {e}"))?;
    let mut out = Vec::new();
    for (i, m) in stream.enumerate() {
        let m = m.map_err(|e| format!("corrupt MCAP record after {i} messages: {e}"))?;
        if m.channel.topic != SCENE_TOPIC {
            continue;
        }
        if m.channel.message_encoding != SCENE_ENCODING {
            return Err(format!(
                "channel {SCENE_TOPIC} has message encoding `{}`, expected `{SCENE_ENCODING}`",
                m.channel.message_encoding
            ));
        }
        out.push(SceneMessage { time_ns: m.log_time, json: m.data.into_owned() });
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
            .map(|i| SceneMessage { time_ns: 1000 * (5 - i), json: format!("{{\"token\": \"s{i}\", \"x\": 0.1}}").into_bytes() })
            .collect();
        write_scenes(&p, &scenes, "test").unwrap();
        assert_eq!(read_scenes(&p).unwrap(), scenes);
        std::fs::remove_dir_all(&d).ok();
    }

    #[test]
    fn failures_name_the_file() {
        let d = tmp("bad");
        let p = d.join("garbage.mcap");
        std::fs::write(&p, b"this is not an mcap file at all").unwrap();
        let e = read_scenes(&p).unwrap_err();
        assert!(e.contains("garbage.mcap") && e.contains("MCAP"), "{e}");
        let e = read_scenes(&d.join("missing.mcap")).unwrap_err();
        assert!(e.contains("missing.mcap") && e.contains("cannot read"), "{e}");
        // Truncated file.
        let good = d.join("good.mcap");
        write_scenes(&good, &[SceneMessage { time_ns: 0, json: b"{}".to_vec() }], "t").unwrap();
        let bytes = std::fs::read(&good).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
        assert!(read_scenes(&p).is_err());
        // Empty log.
        write_scenes(&good, &[], "t").unwrap();
        let e = read_scenes(&good).unwrap_err();
        assert!(e.contains("no messages on topic /s2sim/scene"), "{e}");
        std::fs::remove_dir_all(&d).ok();
    }
}
