//! A compact, stable JSON layout for the shipped scenes: objects of scalars (boxes, the ego) on one line, arrays of
//! numbers on one line, lists of points packed several to a line. Numbers are printed by serde_json (shortest
//! round-trip form), so parsing the text gives back exactly the values written.

use serde_json::Value;

const WIDTH: usize = 110;

/// Keys in this order first (whatever order the map holds them in), then the rest alphabetically.
const KEY_ORDER: [&str; 43] = [
    "schema",
    "token",
    "name",
    "log_id",
    "category",
    "description",
    "seed",
    "mode",
    "id",
    "type",
    "connector",
    "time_s",
    "x",
    "y",
    "heading",
    "length",
    "width",
    "height",
    "vx",
    "vy",
    "ax",
    "ay",
    "interval_length",
    "speed_limit_mps",
    "outgoing",
    "ego",
    "ego_history_xyh_2hz",
    "driving_command",
    "vehicle",
    "map",
    "roadblocks",
    "intersections",
    "carparks",
    "route_roadblock_ids",
    "lanes",
    "centerline",
    "polygon",
    "agents",
    "dt",
    "frames",
    "boxes",
    "candidates",
    "poses",
];

fn ordered(o: &serde_json::Map<String, Value>) -> Vec<(&String, &Value)> {
    let mut v: Vec<_> = o.iter().collect();
    v.sort_by_key(|(k, _)| (KEY_ORDER.iter().position(|x| x == k).unwrap_or(KEY_ORDER.len()), (*k).clone()));
    v
}

fn is_scalar(v: &Value) -> bool {
    !matches!(v, Value::Array(_) | Value::Object(_))
}

fn scalar(v: &Value) -> String {
    serde_json::to_string(v).expect("scalars always serialise")
}

/// An object or array written on one line, if it holds only scalars.
fn inline(v: &Value) -> Option<String> {
    match v {
        Value::Array(a) if a.iter().all(is_scalar) => {
            Some(format!("[{}]", a.iter().map(scalar).collect::<Vec<_>>().join(", ")))
        }
        Value::Object(o) if o.values().all(is_scalar) => Some(format!(
            "{{{}}}",
            ordered(o)
                .into_iter()
                .map(|(k, v)| format!("{}: {}", scalar(&Value::String(k.clone())), scalar(v)))
                .collect::<Vec<_>>()
                .join(", ")
        )),
        v if is_scalar(v) => Some(scalar(v)),
        _ => None,
    }
}

fn write(v: &Value, indent: usize, out: &mut String) {
    if let Some(s) = inline(v) {
        out.push_str(&s);
        return;
    }
    let pad = "  ".repeat(indent + 1);
    match v {
        Value::Object(o) => {
            out.push_str("{\n");
            for (i, (k, x)) in ordered(o).into_iter().enumerate() {
                out.push_str(&pad);
                out.push_str(&scalar(&Value::String(k.clone())));
                out.push_str(": ");
                write(x, indent + 1, out);
                if i + 1 < o.len() {
                    out.push(',');
                }
                out.push('\n');
            }
        }
        Value::Array(a) => {
            out.push_str("[\n");
            let items: Option<Vec<String>> = a.iter().map(inline).collect();
            let all_arrays = a.iter().all(|x| matches!(x, Value::Array(_)));
            match items {
                // Points, poses: packed into lines of at most WIDTH characters.
                Some(items) if all_arrays => {
                    let mut line = String::new();
                    for (i, s) in items.iter().enumerate() {
                        let piece = if i + 1 < items.len() { format!("{s},") } else { s.clone() };
                        if !line.is_empty() && pad.len() + line.len() + 1 + piece.len() > WIDTH {
                            out.push_str(&pad);
                            out.push_str(line.trim_end());
                            out.push('\n');
                            line.clear();
                        }
                        line.push_str(&piece);
                        line.push(' ');
                    }
                    out.push_str(&pad);
                    out.push_str(line.trim_end());
                    out.push('\n');
                }
                _ => {
                    for (i, x) in a.iter().enumerate() {
                        out.push_str(&pad);
                        write(x, indent + 1, out);
                        if i + 1 < a.len() {
                            out.push(',');
                        }
                        out.push('\n');
                    }
                }
            }
        }
        _ => unreachable!("scalars are inline"),
    }
    out.push_str(&"  ".repeat(indent));
    out.push(if matches!(v, Value::Object(_)) { '}' } else { ']' });
}

/// Renders a JSON value in the scene-file layout, with a final newline.
pub fn to_scene_json(v: &Value) -> String {
    let mut out = String::new();
    write(v, 0, &mut out);
    out.push('\n');
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips() {
        let v: Value = serde_json::from_str(
            r#"{"a": [[1.5, 2], [3, 4.25]], "b": {"x": 1, "y": "s"}, "c": [{"id": "q", "v": [1, 2]}], "d": [], "e": {}}"#,
        )
        .unwrap();
        let s = to_scene_json(&v);
        assert_eq!(serde_json::from_str::<Value>(&s).unwrap(), v);
        assert!(s.contains("[[1.5, 2], [3, 4.25]]") || s.contains("[1.5, 2], [3, 4.25]"), "{s}");
    }
}
