#!/usr/bin/env python3
"""Independent reader of s2sim scenario logs (MCAP), used by tests/mcap_python.rs.

Usage: read_mcap.py FILE.mcap EXPECTED_COUNT TOKEN...
Checks the header profile, the single scene channel (topic, message encoding, schema name/encoding), the message
count and sequence numbers, and that every payload is an `s2sim-scenario/1` JSON object whose tokens are the given
ones, in order. Prints one JSON summary line; exits non-zero on the first mismatch.
"""
import json
import sys

from mcap.reader import make_reader


def main() -> int:
    path, expected, tokens = sys.argv[1], int(sys.argv[2]), sys.argv[3:]
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        assert header.profile == "s2sim", f"profile {header.profile!r}"
        summary = reader.get_summary()
        topics = sorted({c.topic for c in summary.channels.values()})
        assert topics == ["/s2sim/scene"], f"topics {topics}"
        (channel,) = summary.channels.values()
        assert channel.message_encoding == "json", channel.message_encoding
        schema = summary.schemas[channel.schema_id]
        assert (schema.name, schema.encoding) == ("s2sim-scenario/1", "jsonschema"), (schema.name, schema.encoding)
        json.loads(schema.data)  # the schema itself is JSON
        seen = []
        for i, (_schema, ch, message) in enumerate(reader.iter_messages(log_time_order=False)):
            assert ch.topic == "/s2sim/scene"
            assert message.sequence == i, f"sequence {message.sequence} at {i}"
            scene = json.loads(message.data)
            assert scene["schema"] == "s2sim-scenario/1", scene["schema"]
            assert len(scene["candidates"]) >= 1
            seen.append(scene["token"])
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    assert len(seen) == expected, f"{len(seen)} messages, expected {expected}"
    assert summary.statistics.message_count == expected, summary.statistics.message_count
    assert seen == tokens, f"tokens {seen} != {tokens}"
    assert metadata["s2sim"]["scenes"] == str(expected), metadata
    print(json.dumps({"messages": len(seen), "topics": topics, "library": header.library, "metadata": metadata["s2sim"]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
