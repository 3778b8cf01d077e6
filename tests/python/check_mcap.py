#!/usr/bin/env python3
"""Independent check of a reflex MCAP recording (docs/architecture.md §8).

Reads the file with PyPI `mcap` + `mcap-ros2-support` (no reflex code) and
exits non-zero on any problem:

- the file has a summary section (it was finished) unless --allow-unfinished;
- every message is CDR with the encapsulation header 00 01 00 00 and every
  schema is ros2msg;
- `/system/events` (reflex_msgs/msg/SystemEvent) decodes, holds at least
  --min-events events, and each one is well-formed;
- every standard view present (JointState, PoseStamped, WrenchStamped,
  TwistStamped, TFMessage) decodes, with its frame ids and array lengths
  as docs/architecture.md §8 says; the views named with --view must hold messages;
- every channel has the ros2 profile's `offered_qos_profiles` metadata
  (transient local on `/tf_static`) and a RIHS01 `topic_type_hash`, the
  official one where this script knows it;
- with --lockstep-duration S (a lockstep recording, one clock): every
  message's log_time equals its publish_time and its header stamp; the last
  log_time minus the first is S within one tick (--tick-s); `/system/*` lies
  in that range;
- with --tf-tree: `/tf_static` holds each fixed frame once, `/tf` only the
  moving ones, and together they form one tree rooted at `world`.

Usage:
    python3 tests/python/check_mcap.py FILE [--view TOPIC]... [--min-events N]
        [--lockstep-duration S [--tick-s T]] [--tf-tree]

Prints a JSON summary (message count per topic) on success.
"""

import argparse
import json
import math
import re
import sys
from collections import Counter

try:
    from mcap.reader import NonSeekingReader, make_reader
    from mcap_ros2.decoder import DecoderFactory
except ImportError as e:  # pragma: no cover - environment problem
    print(f"check_mcap: missing package ({e}); run: pip install mcap mcap-ros2-support",
          file=sys.stderr)
    sys.exit(3)

CDR_HEADER = b"\x00\x01\x00\x00"
# RIHS01 hashes of standard types as rosidl generates them.
OFFICIAL_TYPE_HASHES = {
    "geometry_msgs/msg/PoseStamped":
        "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    "geometry_msgs/msg/WrenchStamped":
        "RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77",
    "geometry_msgs/msg/TwistStamped":
        "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
    "sensor_msgs/msg/JointState":
        "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    "tf2_msgs/msg/TFMessage":
        "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
}
EVENT_KINDS = {"state", "fault", "service_fault"}
STATES = {"disabled", "engaged", "fault"}
STANDARD_SCHEMAS = {
    "sensor_msgs/msg/JointState",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/WrenchStamped",
    "geometry_msgs/msg/TwistStamped",
    "tf2_msgs/msg/TFMessage",
}
# Expected header.frame_id per standard topic suffix.
FRAME_IDS = {
    "mrf_pose": "crf",
    "grip_pose": "world",
    "wrench_crf": "crf",
    "twist": "crf",
    "contact_wrench_crf": "crf",
    "hand_wrench": "world",
}


class Problems:
    def __init__(self):
        self.items = []

    def add(self, msg):
        if len(self.items) < 50:
            self.items.append(msg)
        elif len(self.items) == 50:
            self.items.append("... (more problems not shown)")

    def __bool__(self):
        return bool(self.items)


def finite(*values):
    return all(math.isfinite(v) for v in values)


def check_event(topic, ev, problems):
    if ev.kind not in EVENT_KINDS:
        problems.add(f"{topic}: unknown event kind {ev.kind!r}")
    if ev.state not in STATES | {"unknown"}:
        problems.add(f"{topic}: unknown state {ev.state!r}")
    if ev.previous_state not in STATES | {"unknown"}:
        problems.add(f"{topic}: unknown previous_state {ev.previous_state!r}")
    if ev.kind == "fault" and (ev.state != "fault" or not ev.reason):
        problems.add(f"{topic}: fault event without fault state or reason: {ev}")
    if ev.kind == "service_fault" and (not ev.source or not ev.reason):
        problems.add(f"{topic}: service_fault without source or reason: {ev}")
    if not isinstance(ev.reason, str):
        problems.add(f"{topic}: reason is not text")


def check_view(topic, schema, msg, problems):
    suffix = topic.rsplit("/", 1)[-1]
    if schema == "sensor_msgs/msg/JointState":
        n = len(msg.name)
        if n == 0 or len(msg.position) != n or len(msg.velocity) != n:
            problems.add(f"{topic}: name/position/velocity lengths differ: "
                         f"{n}/{len(msg.position)}/{len(msg.velocity)}")
        if msg.effort and len(msg.effort) != n:
            problems.add(f"{topic}: effort has {len(msg.effort)} values for {n} joints")
        if not finite(*msg.position, *msg.velocity, *msg.effort):
            problems.add(f"{topic}: non-finite joint value")
    elif schema == "geometry_msgs/msg/PoseStamped":
        q = msg.pose.orientation
        norm = math.sqrt(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2)
        # An all-zero quaternion is what a zeroed (not yet computed) pose holds.
        if norm != 0.0 and abs(norm - 1.0) > 1e-6:
            problems.add(f"{topic}: orientation is not a unit quaternion (|q| = {norm})")
    elif schema == "geometry_msgs/msg/WrenchStamped":
        f, t = msg.wrench.force, msg.wrench.torque
        if not finite(f.x, f.y, f.z, t.x, t.y, t.z):
            problems.add(f"{topic}: non-finite wrench")
    elif schema == "geometry_msgs/msg/TwistStamped":
        a, b = msg.twist.linear, msg.twist.angular
        if not finite(a.x, a.y, a.z, b.x, b.y, b.z):
            problems.add(f"{topic}: non-finite twist")
    elif schema == "tf2_msgs/msg/TFMessage":
        if not msg.transforms:
            problems.add(f"{topic}: empty TFMessage")
        for tr in msg.transforms:
            if not tr.header.frame_id or not tr.child_frame_id:
                problems.add(f"{topic}: transform without parent or child frame")
            r = tr.transform.rotation
            norm = math.sqrt(r.x ** 2 + r.y ** 2 + r.z ** 2 + r.w ** 2)
            if abs(norm - 1.0) > 1e-6:
                problems.add(f"{topic}: {tr.child_frame_id}: rotation |q| = {norm}")
        return
    expected = FRAME_IDS.get(suffix)
    if expected is not None and msg.header.frame_id != expected:
        problems.add(f"{topic}: frame_id {msg.header.frame_id!r}, expected {expected!r}")


def stamp_ns(t):
    return t.sec * 1_000_000_000 + t.nanosec


def header_stamps(schema, decoded):
    """The stamps a message carries (ns): its header's, every transform's."""
    if schema == "tf2_msgs/msg/TFMessage":
        return [stamp_ns(t.header.stamp) for t in decoded.transforms]
    if schema == "reflex_msgs/msg/SystemEvent":
        return [stamp_ns(decoded.stamp)]
    header = getattr(decoded, "header", None)
    if header is None:
        return []
    if hasattr(header, "stamp_ns"):  # reflex_msgs Header
        return [header.stamp_ns]
    return [stamp_ns(header.stamp)]


class TfEdges:
    """Every transform of /tf_static and /tf, for the one-tree check."""

    def __init__(self):
        self.static = Counter()   # child -> times sent on /tf_static
        self.moving = set()       # children sent on /tf
        self.parent = {}          # child -> parent (either topic)

    def add(self, topic, msg, problems):
        for tr in msg.transforms:
            child, parent = tr.child_frame_id, tr.header.frame_id
            if self.parent.setdefault(child, parent) != parent:
                problems.add(f"{topic}: {child} has two parents: "
                             f"{self.parent[child]!r} and {parent!r}")
            if topic == "/tf_static":
                self.static[child] += 1
            else:
                self.moving.add(child)

    def check(self, problems):
        if not self.static or not self.moving:
            problems.add(f"tf: /tf_static holds {len(self.static)} frames, "
                         f"/tf {len(self.moving)}: expected both")
        for child, n in self.static.items():
            if n != 1:
                problems.add(f"/tf_static: {child} sent {n} times, expected once")
        both = self.moving & set(self.static)
        if both:
            problems.add(f"fixed frames on /tf too: {sorted(both)}")
        for child in self.parent:
            seen, frame = set(), child
            while frame != "world":
                if frame in seen or frame not in self.parent:
                    problems.add(f"tf: {child} does not reach world (stuck at {frame!r})")
                    break
                seen.add(frame)
                frame = self.parent[frame]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("file")
    ap.add_argument("--view", action="append", default=[],
                    help="standard view topic that must hold messages (repeatable)")
    ap.add_argument("--min-events", type=int, default=1,
                    help="fewest /system/events messages accepted (default 1)")
    ap.add_argument("--allow-unfinished", action="store_true",
                    help="accept a file without summary (a killed logger)")
    ap.add_argument("--lockstep-duration", type=float, default=None,
                    help="a lockstep recording of this many seconds: check its one clock")
    ap.add_argument("--tick-s", type=float, default=0.001,
                    help="the tick period of --lockstep-duration (default 0.001 s)")
    ap.add_argument("--tf-tree", action="store_true",
                    help="check /tf_static and /tf: fixed frames once, one tree")
    args = ap.parse_args()

    problems = Problems()
    counts = Counter()
    tf = TfEdges()
    # log_time range of the data topics, and of /system/*, in ns.
    data_range = [None, None]
    system_range = [None, None]

    def widen(r, t):
        r[0] = t if r[0] is None else min(r[0], t)
        r[1] = t if r[1] is None else max(r[1], t)

    with open(args.file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = None
        try:
            summary = reader.get_summary()
        except Exception as e:  # a cut-off file has no footer to find the summary by
            summary = None
            # A non-seeking reader answers one query: one for the header,
            # a fresh one for the messages.
            f.seek(0)
            header = NonSeekingReader(f).get_header()
            f.seek(0)
            reader = NonSeekingReader(f, decoder_factories=[DecoderFactory()])
            if not args.allow_unfinished:
                problems.add(f"no readable summary ({type(e).__name__}): not finished")
        if summary is None and not args.allow_unfinished and not problems:
            problems.add("no summary section: the recording was not finished")
        if header is None:
            header = reader.get_header()
        if header.profile != "ros2":
            problems.add(f"profile {header.profile!r}, expected 'ros2'")
        if summary is not None:
            for ch in summary.channels.values():
                qos = ch.metadata.get("offered_qos_profiles")
                if not qos:
                    problems.add(f"{ch.topic}: no offered_qos_profiles metadata")
                    continue
                type_hash = ch.metadata.get("topic_type_hash", "")
                schema_name = summary.schemas[ch.schema_id].name
                if not re.fullmatch(r"RIHS01_[0-9a-f]{64}", type_hash):
                    problems.add(f"{ch.topic}: topic_type_hash {type_hash!r}")
                elif OFFICIAL_TYPE_HASHES.get(schema_name, type_hash) != type_hash:
                    problems.add(f"{ch.topic}: topic_type_hash {type_hash} is not the official "
                                 f"{OFFICIAL_TYPE_HASHES[schema_name]} of {schema_name}")
                durability = "1" if ch.topic == "/tf_static" else "2"
                for line in ("- history: ", "  reliability: 1\n",
                             f"  durability: {durability}\n"):
                    if line not in qos:
                        problems.add(f"{ch.topic}: offered_qos_profiles lacks {line.strip()!r}: "
                                     f"{qos!r}")
        try:
            # File order: a cut-off file yields everything before the cut.
            for schema, channel, message, decoded in reader.iter_decoded_messages(
                    log_time_order=False):
                topic = channel.topic
                counts[topic] += 1
                if channel.message_encoding != "cdr":
                    problems.add(f"{topic}: message encoding {channel.message_encoding!r}")
                if schema is None or schema.encoding != "ros2msg":
                    problems.add(f"{topic}: schema is not ros2msg")
                    continue
                if not message.data.startswith(CDR_HEADER):
                    problems.add(f"{topic}: message {message.sequence} lacks the CDR header")
                if args.lockstep_duration is not None:
                    lt = message.log_time
                    if message.publish_time != lt:
                        problems.add(f"{topic}: publish_time {message.publish_time} != "
                                     f"log_time {lt}")
                    for st in header_stamps(schema.name, decoded):
                        if st != lt:
                            problems.add(f"{topic}: header stamp {st} != log_time {lt}")
                    widen(system_range if topic.startswith("/system/") else data_range, lt)
                if topic in ("/tf", "/tf_static"):
                    tf.add(topic, decoded, problems)
                if topic == "/system/events":
                    if schema.name != "reflex_msgs/msg/SystemEvent":
                        problems.add(f"{topic}: schema {schema.name}")
                    check_event(topic, decoded, problems)
                elif schema.name in STANDARD_SCHEMAS:
                    check_view(topic, schema.name, decoded, problems)
        except Exception as e:  # any decode failure is a problem with the file
            # A killed logger's file ends in a cut-off chunk: accepted on request.
            if not (args.allow_unfinished and summary is None):
                problems.add(f"decoding failed after {sum(counts.values())} messages: "
                             f"{type(e).__name__}: {e}")

    if counts["/system/events"] < args.min_events:
        problems.add(f"/system/events holds {counts['/system/events']} events, "
                     f"expected at least {args.min_events}")
    for view in args.view:
        if counts[view] == 0:
            problems.add(f"{view}: no messages")
    if args.lockstep_duration is not None:
        first, last = data_range
        if first is None:
            problems.add("no data messages")
        else:
            span = (last - first) / 1e9
            if abs(span - args.lockstep_duration) > args.tick_s * 1.000001:
                problems.add(f"log_time spans {span:.6f} s, expected "
                             f"{args.lockstep_duration} s within one tick")
            lo, hi = system_range
            if lo is None:
                problems.add("no /system/* messages")
            elif lo < first or hi > last:
                problems.add(f"/system/* log_time {lo}..{hi} outside the data's {first}..{last}")
    if args.tf_tree:
        tf.check(problems)

    if problems:
        for p in problems.items:
            print(f"check_mcap: {args.file}: {p}", file=sys.stderr)
        return 1
    print(json.dumps({"file": args.file, "messages": dict(sorted(counts.items()))}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
