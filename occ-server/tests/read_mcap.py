"""Independent check of the server's MCAP files with the Python `mcap` package.

Usage: read_mcap.py TELEMETRY.mcap DEMONSTRATION.mcap
Checks that both files read to the end, that every channel has a jsonschema schema that parses
as JSON, that the Foxglove well-known schemas are where they belong, and that messages are JSON.
"""
import json
import sys

from mcap.reader import make_reader


def read(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None, f"{path}: no summary section"
        schemas = {s.id: s for s in summary.schemas.values()}
        for s in schemas.values():
            assert s.encoding == "jsonschema", f"{path}: schema {s.name} encoding {s.encoding}"
            doc = json.loads(s.data)
            assert doc.get("title") == s.name, f"{path}: schema {s.name} has title {doc.get('title')}"
        topics = {}
        for schema, channel, message in reader.iter_messages():
            assert channel.message_encoding == "json"
            json.loads(message.data)
            topics.setdefault(channel.topic, (schema.name, 0))
            topics[channel.topic] = (schema.name, topics[channel.topic][1] + 1)
        return topics


telemetry = read(sys.argv[1])
names = {name for name, _ in telemetry.values()}
for want in ("udmp.VehicleStatus", "foxglove.PoseInFrame", "foxglove.FrameTransform"):
    assert want in names, f"telemetry lacks {want}: {telemetry}"
demo = read(sys.argv[2])
assert demo["/demonstration"][0] == "udmp.DemonstrationSample", demo
assert demo["/demonstration/ee_pose"][0] == "foxglove.PoseInFrame", demo
assert demo["/demonstration"][1] == demo["/demonstration/ee_pose"][1] >= 2, demo
print("ok", telemetry, demo)
