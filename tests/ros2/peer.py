"""A stock ROS 2 node played by Eclipse Cyclone DDS (its Python binding), for rmp's interop tests.

It does on the wire what an rclcpp node on rmw_cyclonedds_cpp does — topics `rt/<name>` with
the ROS type names and QoS, services on `rq/<name>Request` / `rr/<name>Reply` with
rmw_cyclonedds's request header — without any ROS installed (types: rosmsg.py).

    peer.py fixtures
        Prints one JSON object: for each fixed message in FIXTURES, Cyclone's serialisation
        (hex, with the encapsulation header) and the message's fields.

    peer.py node [--domain N] [--sub TOPIC=ROS_TYPE[:QOS]]... [--client SERVICE]...
        Joins DDS domain N (ROS_DOMAIN_ID's meaning), subscribes the topics, makes the
        std_srvs/Trigger clients (SERVICE: `rmp/stop`, without rq/ and Request), and then takes
        commands on stdin, one JSON object a line, answering on stdout, one JSON object a line.
        QOS: `sensor` (best effort, volatile, keep last 5: rclcpp's SensorDataQoS; readers keep
        200 samples, see `qos`), `reliable`
        (reliable, volatile, keep last 10: rclcpp's default), `tf` (reliable, volatile, keep
        last 100: tf2's listener) or `latched` (reliable, transient local, keep last 1: what
        rviz2's RobotModel and robot_state_publisher use for /robot_description). Times
        (`t`) are seconds of this process's monotonic clock.

Output lines:
    {"ev": "start", "t"}                       first thing, before the participant exists
    {"ev": "ready", "t"}                       participant, readers and writers made
    {"ev": "sample", "topic", "t", "msg"}      every sample taken on a subscribed topic
    {"ev": "matched", "topic", "t", "count"}   a writer's or reader's match count changed
    {"ev": "lost", "topic", "t", "total", "change"}  DDS sample-lost status: samples the writer
                                               wrote (sequence numbers) that never arrived
    {"ev": "overflow", "topic", "t", "n"}      a take found the reader's history full (this
                                               peer may have lost samples it was too slow for)
    {"ev": "published", "topic", "t", "n"}     a `pub` command's writes ended
    {"ev": "reply", "service", "t", "latency_s", "msg", "header_ok"}
    {"ev": "timeout", "service", "t"}          no reply in time
    {"ev": "error", "what"}                    a command this peer could not do
Commands:
    {"op": "pub", "topic", "type", "msg", "rate_hz", "duration_s", "qos"}
        writes `msg` (a partial dict: missing fields default) every 1/rate_hz s for duration_s
        (once when rate_hz is 0); a new `pub` on the same topic replaces the running one.
        With "stamp_age_s": A (a message with a header), each write's header.stamp is this
        machine's wall clock minus A s (a stamped command sent A s ago).
    {"op": "stop_pub", "topic"}
    {"op": "call", "service", "timeout_s"}      a std_srvs/Trigger call
    {"op": "pcall", "kind", "service", "timeout_s", ...}  an rcl_interfaces parameter service
                                               call (Node.pcall); its reply as `reply`
    {"op": "quit"}
"""

import argparse
import dataclasses
import json
import math
import sys
import threading
import time

from cyclonedds.core import Listener, Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

import rosmsg as m

_out_lock = threading.Lock()


def now():
    return time.monotonic()


def clean(v):
    """JSON-safe: NaN and infinities as null (JSON has no NaN)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [clean(x) for x in v]
    return v


def emit(**kw):
    line = json.dumps(clean(kw), allow_nan=False)
    with _out_lock:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()


def from_dict(cls, d):
    """`cls` from a partial dict; missing fields keep their defaults."""
    obj = cls()
    for f in dataclasses.fields(cls):
        if f.name not in d:
            continue
        cur = getattr(obj, f.name)
        val = d[f.name]
        if dataclasses.is_dataclass(cur):
            val = from_dict(type(cur), val)
        setattr(obj, f.name, val)
    return obj


# The reader history depth of each QoS kind (a `take` of this many may have lost samples).
HISTORY = {"sensor": 5, "sensor-reader": 200, "tf": 100, "reliable": 10, "latched": 1}


def qos(kind):
    if kind == "sensor":
        return Qos(
            Policy.Reliability.BestEffort,
            Policy.Durability.Volatile,
            Policy.History.KeepLast(5),
        )
    if kind == "sensor-reader":
        # SensorDataQoS with a deeper history: history is the reader's own (not matched
        # against the writer), and this Python reader, taking in a listener on a loaded
        # machine, must not lose samples a C++ node would have taken in time.
        return Qos(
            Policy.Reliability.BestEffort,
            Policy.Durability.Volatile,
            Policy.History.KeepLast(HISTORY["sensor-reader"]),
        )
    if kind == "tf":
        return Qos(
            Policy.Reliability.Reliable(duration(seconds=1)),
            Policy.Durability.Volatile,
            Policy.History.KeepLast(100),
        )
    if kind == "reliable":
        return Qos(
            Policy.Reliability.Reliable(duration(seconds=1)),
            Policy.Durability.Volatile,
            Policy.History.KeepLast(10),
        )
    if kind == "latched":
        return Qos(
            Policy.Reliability.Reliable(duration(seconds=1)),
            Policy.Durability.TransientLocal,
            Policy.History.KeepLast(1),
        )
    raise ValueError(f"unknown QoS {kind!r} (sensor, reliable, tf, latched)")


class Node:
    def __init__(self, domain, subs, clients):
        self.dp = DomainParticipant(domain)
        self.topics = {}
        self.readers = []
        self.writers = {}
        self.replies = {}
        self.pubs = {}
        self.seq = 0
        for spec in subs:
            topic, _, rest = spec.partition("=")
            ros_type, _, kind = rest.partition(":")
            self._reader(topic, m.BY_ROS_NAME[ros_type], kind or "sensor")
        # Clients made with the node, as an rclcpp node makes them in its constructor: a
        # client made just before its first call can lose that request (volatile durability:
        # the server's reader may not have matched the new writer yet when the client's side
        # already has).
        for service in clients:
            kind = service.rsplit("/", 1)[-1]
            if kind in m.PARAMETER_SERVICES:
                self.pclient(service, kind)
            else:
                self.client(service)

    def _topic(self, name, cls):
        key = (name, cls)
        if key not in self.topics:
            self.topics[key] = Topic(self.dp, name, cls)
        return self.topics[key]

    def _reader(self, name, cls, kind):
        topic = self._topic(name, cls)
        short = name

        if kind == "sensor":
            kind = "sensor-reader"
        depth = HISTORY[kind]

        def on_data(reader):
            t = now()
            taken = reader.take(N=1000)
            if depth > 1 and len(taken) >= depth:
                # The history was full: older samples may have been overwritten before this
                # (stalled) listener took them. The peer's loss, not the writer's.
                emit(ev="overflow", topic=short, t=t, n=len(taken))
            for s in taken:
                # A writer's end (dispose, unregister) comes as a sample without data.
                if isinstance(s, cls):
                    emit(ev="sample", topic=short, t=t, msg=dataclasses.asdict(s))

        def on_matched(reader, status):
            emit(ev="matched", topic=short, t=now(), count=status.current_count)

        def on_lost(reader, status):
            # Cyclone DDS counts a sample lost when the writer's sequence numbers skip one
            # (best effort: a datagram the network or a socket buffer dropped). A sample the
            # writer never wrote has no sequence number and is not counted.
            emit(ev="lost", topic=short, t=now(), total=status.total_count,
                 change=status.total_count_change)

        listener = Listener(
            on_data_available=on_data, on_subscription_matched=on_matched, on_sample_lost=on_lost
        )
        self.readers.append(DataReader(self.dp, topic, qos=qos(kind), listener=listener))

    def _writer(self, name, cls, kind):
        key = (name, cls)
        if key not in self.writers:
            short = name

            def on_matched(writer, status):
                emit(ev="matched", topic=short, t=now(), count=status.current_count)

            listener = Listener(on_publication_matched=on_matched)
            self.writers[key] = DataWriter(
                self.dp, self._topic(name, cls), qos=qos(kind), listener=listener
            )
        return self.writers[key]

    def publish(self, cmd):
        topic = cmd["topic"]
        cls = m.BY_ROS_NAME[cmd["type"]]
        writer = self._writer(topic, cls, cmd.get("qos", "reliable"))
        msg = from_dict(cls, cmd.get("msg", {}))
        rate = float(cmd.get("rate_hz", 0))
        dur = float(cmd.get("duration_s", 0))
        age = cmd.get("stamp_age_s")
        self.stop_pub(topic)
        stop = threading.Event()

        def run():
            n = 0
            start = now()
            while True:
                if age is not None:
                    ns = time.time_ns() - int(float(age) * 1e9)
                    msg.header.stamp = m.Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
                writer.write(msg)
                n += 1
                if rate <= 0:
                    break
                nxt = start + n / rate
                if nxt - start > dur or stop.wait(max(0.0, nxt - now())):
                    break
            emit(ev="published", topic=topic, t=now(), n=n)

        th = threading.Thread(target=run, daemon=True)
        self.pubs[topic] = (stop, th)
        th.start()

    def stop_pub(self, topic):
        if topic in self.pubs:
            stop, th = self.pubs.pop(topic)
            stop.set()
            th.join()

    def client(self, service):
        """The request writer and reply reader of a std_srvs/Trigger client of `service`."""
        req_w = self._writer(f"rq/{service}Request", m.CddsTrigger_Request, "reliable")
        key = (f"rr/{service}Reply", m.CddsTrigger_Response)
        if key not in self.replies:
            self.replies[key] = DataReader(self.dp, self._topic(*key), qos=qos("reliable"))
        return req_w, self.replies[key]

    def call(self, cmd):
        """A std_srvs/Trigger call as rmw_cyclonedds_cpp makes it (rosmsg's documentation)."""
        self._call(cmd, self.client(cmd["service"]), lambda guid, seq: m.CddsTrigger_Request(
            client_guid=guid, sequence_number=seq))

    def pclient(self, service, kind):
        """The request writer and reply reader of an rcl_interfaces `kind` client."""
        req_cls, rep_cls = m.PARAMETER_SERVICES[kind]
        req_w = self._writer(f"rq/{service}Request", req_cls, "reliable")
        key = (f"rr/{service}Reply", rep_cls)
        if key not in self.replies:
            self.replies[key] = DataReader(self.dp, self._topic(*key), qos=qos("reliable"))
        return req_w, self.replies[key]

    def pcall(self, cmd):
        """An rcl_interfaces parameter service call (`kind`: `get_parameters`, …, the service
        `rmp/<kind>`), as ros2cli's `ros2 param` makes it on rmw_cyclonedds_cpp. The request's
        fields come from the command: `names`, `prefixes` and `depth`, or `parameters` as
        [{"name", "type": "bool"|"integer"|"double"|"string", "value"}]."""
        kind = cmd["kind"]
        req_cls = m.PARAMETER_SERVICES[kind][0]
        endpoints = self.pclient(cmd["service"], kind)
        codes = {"bool": (1, "bool_value"), "integer": (2, "integer_value"),
                 "double": (3, "double_value"), "string": (4, "string_value")}
        fields = {}
        if "names" in cmd:
            fields["names"] = list(cmd["names"])
        if "prefixes" in cmd:
            fields["prefixes"] = list(cmd["prefixes"])
            fields["depth"] = int(cmd.get("depth", 0))
        if "parameters" in cmd:
            params = []
            for p in cmd["parameters"]:
                code, attr = codes[p["type"]]
                v = m.ParameterValue(type=code)
                setattr(v, attr, p["value"])
                params.append(m.Parameter(name=p["name"], value=v))
            fields["parameters"] = params
        self._call(cmd, endpoints,
                   lambda guid, seq: req_cls(client_guid=guid, sequence_number=seq, **fields))

    def _call(self, cmd, endpoints, make_request):
        service = cmd["service"]
        timeout = float(cmd.get("timeout_s", 5))
        req_w, rep_r = endpoints
        # rmw_cyclonedds's client id is its request writer's 64-bit instance handle.
        guid = req_w.get_instance_handle() & 0xFFFF_FFFF_FFFF_FFFF
        # A stock client waits for the service to be available: both endpoints matched.
        deadline = now() + timeout
        while now() < deadline:
            if (
                req_w.get_publication_matched_status().current_count > 0
                and rep_r.get_subscription_matched_status().current_count > 0
            ):
                break
            time.sleep(0.01)
        self.seq += 1
        seq = self.seq
        sent = now()
        req_w.write(make_request(guid, seq))
        while now() < deadline:
            for r in rep_r.take(N=100):
                if r.client_guid == guid and r.sequence_number == seq:
                    emit(
                        ev="reply",
                        service=service,
                        t=now(),
                        latency_s=now() - sent,
                        header_ok=True,
                        msg=reply_fields(r),
                    )
                    return
                emit(
                    ev="error",
                    what=f"reply on {service} for another request: "
                    f"guid {r.client_guid:#x} seq {r.sequence_number} (sent {guid:#x} {seq})",
                )
            time.sleep(0.005)
        emit(ev="timeout", service=service, t=now())


def reply_fields(r):
    """A reply's fields without rmw_cyclonedds's request header."""
    d = dataclasses.asdict(r)
    d.pop("client_guid", None)
    d.pop("sequence_number", None)
    return d


def guarded(fn, cmd):
    """`fn(cmd)` on a thread: an exception is reported as an error event, not lost."""
    try:
        fn(cmd)
    except Exception as e:  # noqa: BLE001 (reported to the test)
        emit(ev="error", what=f"{type(e).__name__}: {e} in {cmd!r}")


def node_main(args):
    emit(ev="start", t=now())
    node = Node(args.domain, args.sub, args.client)
    emit(ev="ready", t=now())
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        try:
            cmd = json.loads(line)
            op = cmd["op"]
            if op == "pub":
                node.publish(cmd)
            elif op == "stop_pub":
                node.stop_pub(cmd["topic"])
            elif op == "call":
                threading.Thread(target=node.call, args=(cmd,), daemon=True).start()
            elif op == "pcall":
                threading.Thread(target=guarded, args=(node.pcall, cmd), daemon=True).start()
            elif op == "quit":
                break
            else:
                emit(ev="error", what=f"unknown op {op!r}")
        except Exception as e:  # a bad command is reported, and the node keeps running
            emit(ev="error", what=f"{type(e).__name__}: {e} in {line!r}")
    for topic in list(node.pubs):
        node.stop_pub(topic)


def stamp(sec, nanosec, frame):
    return m.Header(stamp=m.Time(sec, nanosec), frame_id=frame)


def cov(n, scale):
    """A covariance array with distinct values (a transposed or shifted array shows)."""
    return [scale * (i + 1) for i in range(n)]


# Fixed messages of every type the bridge speaks, with awkward alignments: strings of lengths
# 0..5 before doubles, empty and filled sequences, floats with all mantissa bits, negative
# times, non-ASCII text. Decimal literals only (no libm): tests/tests/ros2.rs builds the same
# values in Rust.
FIXTURES = {
    "time": m.Time(sec=-2, nanosec=999_999_999),
    "header": stamp(1_700_000_000, 123_456_789, "odom"),
    "twist": m.Twist(m.Vector3(0.5, -0.0, 1e-300), m.Vector3(0.0, 0.1, -0.7)),
    "pose_stamped": m.PoseStamped(
        stamp(12, 34, "map"),
        m.Pose(m.Point(0.4, 0.2, 0.0), m.Quaternion(0.0, 0.0, 0.14943813247359922, 0.9887710779360422)),
    ),
    "odometry": m.Odometry(
        stamp(5, 10_000_000, "odom"),
        "base_link",
        m.PoseWithCovariance(
            m.Pose(m.Point(1.25, -3.5, 0.0), m.Quaternion(0.0, 0.0, 0.3826834323650898, 0.9238795325112867)),
            cov(36, 1e-3),
        ),
        m.TwistWithCovariance(m.Twist(m.Vector3(0.5, 0.0, 0.0), m.Vector3(0.0, 0.0, -0.25)), cov(36, 1e-4)),
    ),
    "odometry_empty_frames": m.Odometry(stamp(0, 0, ""), ""),
    "tf_message": m.TFMessage(
        [
            m.TransformStamped(
                stamp(5, 10_000_000, "odom"),
                "base_link",
                m.Transform(m.Vector3(1.25, -3.5, 0.0), m.Quaternion(0.0, 0.0, 0.3826834323650898, 0.9238795325112867)),
            ),
            m.TransformStamped(stamp(5, 10_000_000, "base_link"), "wheel", m.Transform()),
        ]
    ),
    "tf_message_empty": m.TFMessage([]),
    "string": m.String('<robot name="a&amp;b">\n  <link name="r\u00e4d"/>\n</robot>\n'),
    "string_empty": m.String(""),
    "joint_state": m.JointState(
        stamp(7, 1, "base_link"),
        ["left_wheel_joint", "right_wheel_joint"],
        [12.5, -3.25],
        [1.0 / 3.0, -2.0 / 3.0],
        [],
    ),
    "imu": m.Imu(
        stamp(7, 2, "base_link"),
        m.Quaternion(0.01, -0.02, 0.0, 0.99975),
        cov(9, 1e-2),
        m.Vector3(0.1, -0.2, 0.3),
        cov(9, 1e-3),
        m.Vector3(0.0, 0.0, 9.80665),
        [-1.0] + [0.0] * 8,
    ),
    "battery_state": m.BatteryState(
        stamp(8, 3, "base_link"),
        voltage=73.5,
        temperature=21.25,
        current=-1.5,
        # Distinct values (NaN would hide a swap of these fields).
        charge=17.5,
        capacity=20.25,
        design_capacity=24.0,
        percentage=0.875,
        power_supply_status=2,
        power_supply_health=1,
        power_supply_technology=0,
        present=True,
        cell_voltage=[],
        cell_temperature=[],
        location="powerbase",
        serial_number="",
    ),
    "diagnostic_array": m.DiagnosticArray(
        stamp(9, 4, ""),
        [
            m.DiagnosticStatus(
                level=1,
                name="rmp: supervisor",
                message="armed — ok",
                hardware_id="rmp100",
                values=[m.KeyValue("state", "armed"), m.KeyValue("faults", "")],
            ),
            m.DiagnosticStatus(level=0, name="rmp: bus", message="", hardware_id="", values=[]),
        ],
    ),
    "trigger_request": m.Trigger_Request(),
    "trigger_response": m.Trigger_Response(success=True, message="stopping"),
    "trigger_response_refused": m.Trigger_Response(success=False, message=""),
}


def fixtures_main(_args):
    out = {}
    for name, msg in FIXTURES.items():
        out[name] = {
            "type": type(msg).__name__,
            "typename": type(msg).__idl_typename__,
            "hex": msg.serialize().hex(),
            "msg": dataclasses.asdict(msg),
        }
    print(json.dumps(clean(out), allow_nan=False))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="mode", required=True)
    sub.add_parser("fixtures")
    n = sub.add_parser("node")
    n.add_argument("--domain", type=int, default=0)
    n.add_argument("--sub", action="append", default=[])
    n.add_argument("--client", action="append", default=[])
    args = ap.parse_args()
    if args.mode == "fixtures":
        fixtures_main(args)
    else:
        node_main(args)


if __name__ == "__main__":
    main()
