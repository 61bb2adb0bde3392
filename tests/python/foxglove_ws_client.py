"""A Foxglove WebSocket client built on `websockets` from PyPI: connects to URL with the SDK's subprotocol
(`foxglove.sdk.v1`), reads the advertised channels, subscribes to TOPICS, and collects messages until it
has at least COUNT on each or LIMIT seconds pass. Protobuf payloads are decoded with the schema the server
advertised, by `mcap-protobuf-support`'s decoder; JSON payloads by `json`. Prints one JSON object: server
name, the advertised channels (topic, schema name and encoding, message encoding), and per subscribed topic
the messages received ([log time ns, decoded value]; poses as [x, y, z, qx, qy, qz, qw]).
Usage: foxglove_ws_client.py URL COUNT LIMIT TOPIC..."""

import asyncio
import base64
import json
import struct
import sys

import websockets
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

MESSAGE_DATA = 0x01


def decoder(channel):
    if channel["encoding"] == "json":
        return lambda data: json.loads(data)
    raw = channel["schema"]
    data = base64.b64decode(raw) if channel.get("schemaEncoding") == "protobuf" else raw.encode()
    schema = Schema(id=channel["id"], name=channel["schemaName"], encoding="protobuf", data=data)
    decode = DecoderFactory().decoder_for("protobuf", schema)

    def pose(data):
        m = decode(data)
        p, q = m.pose.position, m.pose.orientation
        return [p.x, p.y, p.z, q.x, q.y, q.z, q.w]

    return pose if channel["schemaName"] == "foxglove.PoseInFrame" else (lambda d: str(decode(d)))


async def run(url, count, limit, topics):
    out = {"server": None, "channels": {}, "received": {t: [] for t in topics}}
    subs, decoders = {}, {}
    loop = asyncio.get_running_loop()
    deadline = loop.time() + limit
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        out["subprotocol"] = ws.subprotocol
        while loop.time() < deadline:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=max(0.01, deadline - loop.time()))
            except (asyncio.TimeoutError, websockets.ConnectionClosed):
                # The daemon closes the server when its mission ends: report what came.
                break
            if isinstance(msg, str):
                j = json.loads(msg)
                if j.get("op") == "serverInfo":
                    out["server"] = j.get("name")
                elif j.get("op") == "advertise":
                    new = []
                    for c in j["channels"]:
                        out["channels"][c["topic"]] = {
                            "schema": c.get("schemaName"),
                            "schema_encoding": c.get("schemaEncoding"),
                            "message_encoding": c["encoding"],
                        }
                        if c["topic"] in topics and c["topic"] not in subs.values():
                            sub_id = len(subs) + 1
                            subs[sub_id] = c["topic"]
                            decoders[sub_id] = decoder(c)
                            new.append({"id": sub_id, "channelId": c["id"]})
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            if msg[0] != MESSAGE_DATA:
                continue
            sub_id, log_time = struct.unpack_from("<IQ", msg, 1)
            topic = subs.get(sub_id)
            if topic is None:
                continue
            out["received"][topic].append([log_time, decoders[sub_id](msg[13:])])
            if all(len(v) >= count for v in out["received"].values()):
                break
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    asyncio.run(run(sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4:]))
