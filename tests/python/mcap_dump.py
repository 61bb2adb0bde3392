"""Reads a flight's MCAP file with the `mcap` reader from PyPI (protobuf channels decoded by
`mcap-protobuf-support`, JSON channels by `json`) and prints one JSON object: the header, the metadata, every
channel (topic, schema name and encoding, message encoding, message count from the file's statistics and
from reading every message), each JSON channel's schema, every decoded /pose message, and every message of
the small event channels. tests/tests/mcap_interop.rs checks it against samples.csv and the daemons' own
reports. Usage: mcap_dump.py FILE [TOPIC...] (extra topics: dump every decoded message of those too)."""

import json
import sys

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

EVENTS = {"/failsafe", "/phase"}


def main(path, extra):
    out = {"channels": {}, "poses": [], "events": {}, "dumped": {}}
    factory = DecoderFactory()
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[factory])
        header = reader.get_header()
        out["header"] = {"profile": header.profile, "library": header.library}
        out["metadata"] = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        summary = reader.get_summary()
        decoders = {}
        for cid, ch in summary.channels.items():
            schema = summary.schemas[ch.schema_id]
            entry = {
                "schema": schema.name,
                "schema_encoding": schema.encoding,
                "message_encoding": ch.message_encoding,
                "count": summary.statistics.channel_message_counts.get(cid, 0),
                "read": 0,
            }
            if schema.encoding == "jsonschema":
                entry["json_schema"] = json.loads(schema.data)
            out["channels"][ch.topic] = entry
            if ch.message_encoding == "protobuf":
                decoders[cid] = factory.decoder_for("protobuf", schema)
        for schema, ch, msg in reader.iter_messages(log_time_order=True):
            entry = out["channels"][ch.topic]
            entry["read"] += 1
            if ch.message_encoding == "json":
                value = json.loads(msg.data)
                entry.setdefault("first", value)
                if ch.topic in EVENTS:
                    out["events"].setdefault(ch.topic, []).append(value)
                if ch.topic in extra:
                    out["dumped"].setdefault(ch.topic, []).append([msg.log_time, value])
                continue
            decoded = decoders[ch.id](msg.data)
            if ch.topic == "/pose":
                p, q = decoded.pose.position, decoded.pose.orientation
                stamp = decoded.timestamp.seconds * 10**9 + decoded.timestamp.nanos
                out["poses"].append(
                    [msg.log_time, stamp, decoded.frame_id, p.x, p.y, p.z, q.x, q.y, q.z, q.w]
                )
            elif ch.topic == "/tf" and "tf_frames" not in out:
                out["tf_frames"] = [[t.parent_frame_id, t.child_frame_id] for t in decoded.transforms]
            elif ch.topic == "/reference_path":
                out["reference_path_len"] = len(decoded.poses)
            elif ch.topic == "/log":
                out["events"].setdefault("/log", []).append(decoded.message)
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1], set(sys.argv[2:]))
