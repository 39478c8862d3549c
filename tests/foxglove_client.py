"""An independent Foxglove WebSocket client (Python `websockets` and Google's `protobuf`, not the
Foxglove SDK): connects to ws://127.0.0.1:PORT with the subprotocols Foxglove's clients offer, reads
serverInfo and the advertised channels, subscribes to every channel of TOPICS, and decodes one
message of each: protobuf channels with the FileDescriptorSet the server advertised, JSON channels
as JSON. Prints one JSON object: serverInfo, the channels (topic -> schema name, encoding) and what
each decoded message said. With --scene-entities, it also waits for /scene messages carrying
entities with each of those ids and prints the latest of each under "scene_entities". Exits 1
naming what it did not get within the time allowed.

Usage: python foxglove_client.py [--scene-entities ID,ID...] PORT SECONDS TOPIC...
"""

import asyncio
import base64
import json
import struct
import sys

from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory
from websockets.asyncio.client import connect

# The Foxglove SDK's server speaks foxglove.sdk.v1 (inline schemas in advertise); the older
# ws-protocol name is offered too, as Foxglove's own clients did.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def message_class(schema_name, schema_b64):
    """The protobuf class of `schema_name` from the FileDescriptorSet the server advertised."""
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64)).file
    pool = descriptor_pool.DescriptorPool()
    pending = list(files)
    while pending:  # a file can only be added after the files it imports
        left = []
        for f in pending:
            try:
                pool.Add(f)
            except TypeError:
                left.append(f)
        if len(left) == len(pending):
            raise SystemExit(f"cannot load the schema of {schema_name}")
        pending = left
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


async def main(port, seconds, topics, entity_ids):
    out = {"channels": {}, "messages": {}, "scene_entities": {}}
    async with connect(f"ws://127.0.0.1:{port}", subprotocols=SUBPROTOCOLS, max_size=None) as ws:
        out["subprotocol"] = ws.subprotocol
        by_id = {}
        subscribed = {}
        decoders = {}
        next_sub = 1

        async def handle(frame):
            nonlocal next_sub
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    out["serverInfo"] = msg
                elif msg["op"] == "advertise":
                    subs = []
                    for ch in msg["channels"]:
                        by_id[ch["id"]] = ch
                        out["channels"][ch["topic"]] = {
                            "schemaName": ch["schemaName"],
                            "encoding": ch["encoding"],
                        }
                        if ch["topic"] in topics and ch["topic"] not in subscribed.values():
                            if ch["encoding"] == "protobuf":
                                decoders[ch["id"]] = message_class(ch["schemaName"], ch["schema"])
                            subs.append({"id": next_sub, "channelId": ch["id"]})
                            subscribed[next_sub] = ch["topic"]
                            by_id[("sub", next_sub)] = ch["id"]
                            next_sub += 1
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                return
            # Binary: opcode 1 = message data: u32 subscription id, u64 log time (ns), payload.
            if frame[0] != 1:
                return
            sub, log_time = struct.unpack_from("<IQ", frame, 1)
            topic = subscribed.get(sub)
            wanted_scene = topic == "/scene" and entity_ids
            if topic is None or (topic in out["messages"] and not wanted_scene):
                return
            payload = frame[13:]
            channel_id = by_id[("sub", sub)]
            ch = by_id[channel_id]
            if ch["encoding"] == "protobuf":
                m = decoders[channel_id].FromString(payload)
                decoded = json_format.MessageToDict(m, preserving_proto_field_name=True)
                # Image bytes as their first bytes (hex), not as base64 of the whole frame.
                if "data" in decoded:
                    raw = getattr(m, "data")
                    decoded["data"] = {"bytes": len(raw), "head": raw[:8].hex()}
            else:
                decoded = json.loads(payload)
            if wanted_scene:
                for entity in decoded.get("entities", []):
                    if entity.get("id") in entity_ids:
                        out["scene_entities"][entity["id"]] = entity
            out["messages"].setdefault(topic, {"log_time_ns": log_time, "message": decoded})

        def missing():
            return [t for t in topics if t not in out["messages"]] + [
                e for e in entity_ids if e not in out["scene_entities"]
            ]

        async def pump():
            while missing():
                await handle(await ws.recv())

        try:
            await asyncio.wait_for(pump(), seconds)
        except asyncio.TimeoutError:
            print(json.dumps(out))
            raise SystemExit(f"no message within {seconds} s on {missing()}; advertised {sorted(out['channels'])}")
    print(json.dumps(out))


args = sys.argv[1:]
entities = []
if args[:1] == ["--scene-entities"]:
    entities = args[1].split(",")
    args = args[2:]
asyncio.run(main(int(args[0]), float(args[1]), args[2:], entities))
