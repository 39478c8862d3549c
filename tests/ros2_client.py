"""A ROS 2 peer through rmw_zenoh's conventions, written with other people's code: Eclipse zenoh's
Python API (eclipse-zenoh) for the network and zenoh-ext serialisation, and `rosbags` (its ROS 2
Jazzy type store) for CDR and the RIHS01 type hashes. It knows the conventions from
ros2/rmw_zenoh (docs/design.md, liveliness_utils.cpp, attachment_helpers), not from our code.

  ros2_client.py watch ENDPOINT ROS_ID [--pose-only] [--seconds S]
      Joins the ground network at ENDPOINT (a zenoh router) and waits for one sample of each of
      /ROS_ID/pose, /ROS_ID/joint_states and /ROS_ID/camera/image/compressed (only the pose with
      --pose-only); checks each key, decodes each payload and attachment, and checks the
      liveliness tokens of the node and its publishers. Prints one JSON object; exit 1 says why.

  ros2_client.py publish ENDPOINT NAME X Y Z [--seconds S]
      A ROS 2 vehicle on the vehicle network at ENDPOINT: declares its node and publisher tokens
      as rmw_zenoh does and publishes geometry_msgs/msg/PoseStamped on /NAME/pose (frame
      world_ned) at 10 Hz, with rmw_zenoh's attachment, for S seconds.
"""

import argparse
import json
import sys
import time

import zenoh
import zenoh.ext as ze
from rosbags.typesys import Stores, get_typestore

STORE = get_typestore(Stores.ROS2_JAZZY)
TYPES = {
    "pose": "geometry_msgs/msg/PoseStamped",
    "joint_states": "sensor_msgs/msg/JointState",
    "camera/image/compressed": "sensor_msgs/msg/CompressedImage",
}
# rmw_zenoh's default QoS as a token writes it (every field the default: empty).
DEFAULT_QOS = "::,:,:,:,,"


def dds_name(ros_type):
    pkg, name = ros_type.split("/msg/")
    return f"{pkg}::msg::dds_::{name}_"


def topic_key(topic, ros_type):
    return f"0/{topic.strip('/')}/{dds_name(ros_type)}/{STORE.hash_rihs01(ros_type)}"


def session(endpoint, mode):
    conf = zenoh.Config.from_json5(json.dumps({
        "mode": mode,
        "connect": {"endpoints": [endpoint]},
        "scouting": {"multicast": {"enabled": False}},
    }))
    return zenoh.open(conf)


def fail(why, **seen):
    print(json.dumps({"ok": False, "error": why, **seen}, default=str))
    sys.exit(1)


def read_attachment(sample):
    if sample.attachment is None:
        return None
    seq, stamp, gid = ze.z_deserialize(tuple[ze.Int64, ze.Int64, list[ze.UInt8]], sample.attachment)
    return {"sequence": seq, "timestamp_ns": stamp, "gid_len": len(gid)}


def watch(args):
    wanted = {f"/{args.ros_id}/{s}": t for s, t in TYPES.items() if s == "pose" or not args.pose_only}
    keys = {topic_key(topic, t): topic for topic, t in wanted.items()}
    got = {}
    s = session(args.endpoint, "client")
    subs = [s.declare_subscriber(k) for k in keys]
    deadline = time.monotonic() + args.seconds
    while len(got) < len(wanted) and time.monotonic() < deadline:
        for sub in subs:
            sample = sub.try_recv()
            if sample is None:
                continue
            key = str(sample.key_expr)
            topic = keys.get(key)
            if topic is None or topic in got:
                continue
            ros_type = wanted[topic]
            msg = STORE.deserialize_cdr(sample.payload.to_bytes(), ros_type)
            att = read_attachment(sample)
            if att is None or att["gid_len"] != 16 or att["sequence"] < 1:
                fail(f"{key}: not rmw_zenoh's attachment", attachment=att)
            entry = {"key": key, "type": ros_type, "attachment": att,
                     "frame_id": msg.header.frame_id, "stamp": msg.header.stamp.sec}
            if ros_type.endswith("PoseStamped"):
                p = msg.pose.position
                q = msg.pose.orientation
                entry["position"] = [p.x, p.y, p.z]
                entry["orientation_xyzw"] = [q.x, q.y, q.z, q.w]
            elif ros_type.endswith("JointState"):
                entry["name"] = list(msg.name)
                entry["position"] = [float(x) for x in msg.position]
            else:
                entry["format"] = msg.format
                entry["magic"] = bytes(msg.data[:4]).hex()
                entry["bytes"] = len(msg.data)
            got[topic] = entry
        time.sleep(0.02)
    if len(got) < len(wanted):
        fail(f"no sample within {args.seconds} s on {sorted(set(wanted) - set(got))}", got=got)

    # The graph, as `ros2 topic list` builds it: rmw_zenoh's liveliness tokens.
    tokens = [str(r.ok.key_expr) for r in s.liveliness().get("@ros2_lv/0/**", timeout=5.0) if r.ok]
    nodes, publishers = [], {}
    for token in tokens:
        parts = token.split("/")
        if any(p == "" for p in parts):
            fail(f"token with an empty part: {token}")
        if parts[5] == "NN" and len(parts) == 9:
            nodes.append({"zid": parts[2], "node_id": parts[3], "namespace": parts[7], "name": parts[8]})
        elif parts[5] == "MP" and len(parts) == 13:
            topic = parts[9].replace("%", "/")
            publishers[topic] = {"zid": parts[2], "node_id": parts[3], "node": parts[8],
                                 "type": parts[10], "hash": parts[11], "qos": parts[12]}
    for topic, ros_type in wanted.items():
        pub = publishers.get(topic)
        if pub is None:
            fail(f"no publisher token for {topic}", tokens=tokens)
        if pub["type"] != dds_name(ros_type) or pub["hash"] != STORE.hash_rihs01(ros_type):
            fail(f"{topic}: token names {pub['type']} {pub['hash']}", expected=STORE.hash_rihs01(ros_type))
        if len(pub["qos"].split(":")) != 6:
            fail(f"{topic}: QoS {pub['qos']!r} is not rmw_zenoh's six fields")
        if not any(n["zid"] == pub["zid"] and n["node_id"] == pub["node_id"] for n in nodes):
            fail(f"{topic}: its node has no token", tokens=tokens)
    s.close()
    print(json.dumps({"ok": True, "topics": got, "nodes": nodes, "publishers": publishers}))


def publish(args):
    s = session(args.endpoint, "peer")
    topic = f"/{args.name}/pose"
    ros_type = TYPES["pose"]
    zid = str(s.info.zid())
    node_token = f"@ros2_lv/0/{zid}/0/0/NN/%/%/{args.name}_driver"
    pub_token = (f"@ros2_lv/0/{zid}/0/1/MP/%/%/{args.name}_driver/{topic.replace('/', '%')}/"
                 f"{dds_name(ros_type)}/{STORE.hash_rihs01(ros_type)}/{DEFAULT_QOS}")
    tokens = [s.liveliness().declare_token(node_token), s.liveliness().declare_token(pub_token)]
    pub = s.declare_publisher(topic_key(topic, ros_type))
    PoseStamped = STORE.types[ros_type]
    Header = STORE.types["std_msgs/msg/Header"]
    Time = STORE.types["builtin_interfaces/msg/Time"]
    Pose = STORE.types["geometry_msgs/msg/Pose"]
    Point = STORE.types["geometry_msgs/msg/Point"]
    Quaternion = STORE.types["geometry_msgs/msg/Quaternion"]
    gid = bytes(range(16))
    end = time.monotonic() + args.seconds
    seq = 0
    while time.monotonic() < end:
        now = time.time_ns()
        msg = PoseStamped(
            header=Header(stamp=Time(sec=now // 10**9, nanosec=now % 10**9), frame_id="world_ned"),
            pose=Pose(position=Point(x=args.x, y=args.y, z=args.z),
                      orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)))
        seq += 1
        att = ze.z_serialize((ze.Int64(seq), ze.Int64(now), gid))
        pub.put(bytes(STORE.serialize_cdr(msg, ros_type)), attachment=att)
        time.sleep(0.1)
    for t in tokens:
        t.undeclare()
    s.close()


def main():
    ap = argparse.ArgumentParser()
    sub = ap.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("watch")
    w.add_argument("endpoint")
    w.add_argument("ros_id")
    w.add_argument("--pose-only", action="store_true")
    w.add_argument("--seconds", type=float, default=30.0)
    p = sub.add_parser("publish")
    p.add_argument("endpoint")
    p.add_argument("name")
    p.add_argument("x", type=float)
    p.add_argument("y", type=float)
    p.add_argument("z", type=float)
    p.add_argument("--seconds", type=float, default=30.0)
    args = ap.parse_args()
    watch(args) if args.cmd == "watch" else publish(args)


if __name__ == "__main__":
    main()
