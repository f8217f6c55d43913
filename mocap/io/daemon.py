"""The mocap process: one Zenoh session, one pose source chosen by name, one publisher.

Composition root: an asyncio TaskGroup owns the source task and the stats task; a crash in
either takes the process down loudly. Threads (Zenoh callbacks, the SDK supervisor) stop at
this layer and hand over with ``loop.call_soon_threadsafe``. SIGTERM and SIGINT stop it cleanly.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import logging
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable, Coroutine
from typing import Any

import numpy as np
import zenoh

from mhg_common import lockstep
from mhg_common.gc_pauses import GcPauses, freeze_startup
from mhg_common.ros_clock import RosClock
from mocap.config import FRAME_ENCODINGS, SDK_KINDS, MocapConfig
from mocap.errors import PoseDecodeError
from mocap.frame import MocapFrame, frames_of
from mocap.frame_wire import (
    FRAME_ENCODING,
    NAMED_POSE_ARRAY_DDS_TYPE,
    NAMED_POSE_ARRAY_ENCODING,
    NAMED_POSE_ARRAY_HASH,
    encode_frame,
    encode_named_pose_array,
)
from mocap.gate import PoseGate
from mocap.io.sdk_bridge import SdkBridge
from mocap.io.zenoh_session import open_session
from mocap.pose import PoseSample
from mocap.replay import ReplayCore, read_log
from mocap.ros_out import RosEntity, attachment, publisher_gid, ros_axes_frame, ros_stamp_ns
from mocap.sim_source import SimulatedMocap
from mocap.wire import (
    CDR_ENCODING,
    JSON_ENCODING,
    NATIVE_ENCODING,
    POSE_STAMPED_DDS_TYPE,
    POSE_STAMPED_HASH,
    TRUTH_KEY,
    decode_cdr,
    decode_truth_frame,
    encode_cdr,
    encode_json,
    encode_native,
    pose_key,
    rmw_zenoh_key,
    rmw_zenoh_key_any_hash,
    ros2dds_key,
)

log = logging.getLogger("mocap")

STATS_KEY = "stats/mocap"


class PosePublisher:
    """Declares the Zenoh publishers of the configured wire form and counts what it sends.

    Frame forms put one message per capture; per-body forms split the frame into one message
    per body. ROS 2 forms carry only tracked bodies (PoseStamped and NamedPoseArray have no
    validity flag), in the ROS output's axes, stamps and frame_id (mocap/ros_out.py); the rmw_zenoh
    forms also hold rmw_zenoh's liveliness tokens (a node and its publishers) and attach its
    per-sample attachment, so ROS 2 tools on rmw_zenoh discover and take them.
    ``ros_minus_monotonic_ns`` is ROS time (the wall clock's epoch) minus the capture clock, read
    by the caller when it is needed."""

    def __init__(
        self, session: zenoh.Session, config: MocapConfig, ros_minus_monotonic_ns: Callable[[], int] = lambda: 0
    ) -> None:
        publish = self._settings = config.publish
        self._form = publish.encoding
        self._ros_minus_monotonic_ns = ros_minus_monotonic_ns
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._frame_publisher: zenoh.Publisher | None = None
        self._tokens: list[zenoh.LivelinessToken] = []
        self._gids: dict[str, bytes] = {}  # per publisher (body name, or "" for the frame topic)
        self._seq: Counter[str] = Counter()
        rmw = self._form in ("rmw_zenoh", "poses_rmw_zenoh")
        entity = RosEntity(publish.ros_domain_id, str(session.info.zid()), 0, publish.ros_node_name)
        if rmw:
            self._tokens.append(session.liveliness().declare_token(entity.node_token()))

        def advertise(name: str, entity_id: int, topic: str, dds_type: str, type_hash: str) -> None:
            token = entity.publisher_token(entity_id, "/" + topic.strip("/"), dds_type, type_hash)
            self._tokens.append(session.liveliness().declare_token(token))
            self._gids[name] = publisher_gid(token)

        if self._form in FRAME_ENCODINGS:
            if self._form == "frame":
                key, encoding = publish.frame_key, FRAME_ENCODING
            elif self._form == "poses_ros2dds":
                key, encoding = ros2dds_key(publish.poses_topic), NAMED_POSE_ARRAY_ENCODING
            else:
                key = rmw_zenoh_key(
                    publish.poses_topic, publish.ros_domain_id, NAMED_POSE_ARRAY_HASH, NAMED_POSE_ARRAY_DDS_TYPE
                )
                encoding = NAMED_POSE_ARRAY_ENCODING
                advertise("", 1, publish.poses_topic, NAMED_POSE_ARRAY_DDS_TYPE, NAMED_POSE_ARRAY_HASH)
            self._frame_publisher = session.declare_publisher(key, encoding=zenoh.Encoding(encoding))
        prefix = publish.ros_topic_prefix.strip("/")
        for index, body in enumerate(config.bodies if self._frame_publisher is None else ()):
            topic = f"{prefix}/{body.name}/pose" if prefix else f"{body.name}/pose"
            if self._form == "native":
                key, encoding = pose_key(body.name), NATIVE_ENCODING
            elif self._form == "json":
                key, encoding = pose_key(body.name), JSON_ENCODING
            elif self._form == "ros2dds":
                key, encoding = ros2dds_key(topic), CDR_ENCODING
            else:
                key, encoding = rmw_zenoh_key(topic, publish.ros_domain_id), CDR_ENCODING
                advertise(body.name, index + 1, topic, POSE_STAMPED_DDS_TYPE, POSE_STAMPED_HASH)
            self._publishers[body.name] = session.declare_publisher(key, encoding=zenoh.Encoding(encoding))
        self.counters: Counter[str] = Counter()

    def _ros(self, frame: MocapFrame) -> MocapFrame:
        """The frame as ROS consumers get it: their axes, their clock."""
        p = self._settings
        offset = self._ros_minus_monotonic_ns() if p.ros_stamps == "ros_time" else 0
        return dataclasses.replace(
            ros_axes_frame(frame, p.ros_axes), capture_time_ns=ros_stamp_ns(frame.capture_time_ns, p.ros_stamps, offset)
        )

    def _put(self, publisher: zenoh.Publisher, name: str, payload: bytes, stamp_ns: int) -> None:
        gid = self._gids.get(name)
        if gid is None:
            publisher.put(payload)
            return
        self._seq[name] += 1
        publisher.put(payload, attachment=attachment(self._seq[name], stamp_ns, gid))

    def publish(self, frame: MocapFrame) -> None:
        """Send one capture in the configured form."""
        if self._frame_publisher is not None:
            if self._form == "frame":
                self._frame_publisher.put(encode_frame(frame))
                sent = len(frame)
            else:
                ros = self._ros(frame)
                payload = encode_named_pose_array(ros, frame_id=self._settings.ros_frame_id)
                sent = int(frame.valid.sum())
                self.counters["invalid_not_sent_as_ros2"] += len(frame) - sent
                self._put(self._frame_publisher, "", payload, ros.capture_time_ns)
            self.counters["frames_published"] += 1
            self.counters["poses_published"] += sent
            return
        ros_form = self._form in ("ros2dds", "rmw_zenoh")
        samples = (self._ros(frame) if ros_form else frame).samples()
        for sample in samples:
            if self._form == "native":
                payload = encode_native(sample)
            elif self._form == "json":
                payload = encode_json(sample)
            elif not sample.valid:
                self.counters["invalid_not_sent_as_ros2"] += 1
                continue
            else:
                payload = encode_cdr(sample, frame_id=self._settings.ros_frame_id)
            self._put(self._publishers[sample.body], sample.body, payload, sample.capture_time_ns)
            self.counters["poses_published"] += 1

    def close(self) -> None:
        """Withdraw the liveliness tokens (ROS graph tools see the node go)."""
        for token in self._tokens:
            token.undeclare()
        self._tokens.clear()


EPOLL_RESOLUTION_S = 0.001
"""asyncio's timers wait in epoll, which rounds a timeout up to the millisecond, so a frame's
timer fires up to this late. The simulated source wakes this much early and sleeps the rest
precisely (off lockstep), so a frame leaves at its delivery time: the simulated latency is the
one configured, not half a millisecond more on average and up to one more."""


SourceRunner = Callable[
    [MocapConfig, zenoh.Session, PosePublisher, asyncio.Event, Counter[str]], Coroutine[Any, Any, None]
]


def _handing_over(
    loop: asyncio.AbstractEventLoop, handler: Callable[[str, bytes], None], body: str
) -> Callable[[zenoh.Sample], None]:
    """A Zenoh callback (runs on Zenoh's thread) that passes the payload to ``handler`` on the loop."""

    def callback(sample: zenoh.Sample) -> None:
        loop.call_soon_threadsafe(handler, body, sample.payload.to_bytes())

    return callback


async def _run_sim(
    config: MocapConfig, session: zenoh.Session, publisher: PosePublisher, stop: asyncio.Event, counters: Counter[str]
) -> None:
    loop = asyncio.get_running_loop()
    core = SimulatedMocap(config.sim, [b.name for b in config.bodies], np.random.default_rng(config.seed))
    wake = asyncio.Event()

    vehicles = [body.vehicle for body in config.bodies]
    bodies = [body.name for body in config.bodies]

    def on_truth(payload: bytes) -> None:
        try:
            frame = decode_truth_frame(payload)
        except PoseDecodeError as err:
            counters["truth_rejected"] += 1
            log.warning("sim source: %s", err)
            return
        rows = [frame.row(vehicle) for vehicle in vehicles]
        present = [k for k, row in enumerate(rows) if row is not None]
        if len(present) < len(rows):
            counters["truth_vehicle_absent"] += len(rows) - len(present)
        if present:
            index = np.array([rows[k] for k in present])
            state = frame.state[index]
            core.receive_states(
                [bodies[k] for k in present], frame.sim_time_ns, state[:, 0:3], state[:, 6:10], loop.time()
            )
        wake.set()

    def on_sample(sample: zenoh.Sample) -> None:
        loop.call_soon_threadsafe(on_truth, sample.payload.to_bytes())

    subscribers = [session.declare_subscriber(TRUTH_KEY, on_sample)]
    # One wake-up per truth sample and per frame due (some 400 a second): each waits on the one
    # event, set by the truth, by a timer at the next frame's deadline, or by the stop; not on
    # two fresh tasks per wait, which cost more than the capture itself.
    stopping = asyncio.ensure_future(stop.wait())
    stopping.add_done_callback(lambda _: wake.set())
    early_s = 0.0 if isinstance(loop, lockstep.SimClockLoop) else EPOLL_RESOLUTION_S  # a stepped clock is exact
    try:
        while not stop.is_set():
            due = core.get_timer()
            if due is not None and 0.0 < (rest := due - loop.time()) < early_s:
                time.sleep(rest)  # the last of the wait, to the microsecond (the loop holds under 1 ms)
            for frame in core.frames_to_send(loop.time()):
                publisher.publish(frame)
            due = core.get_timer()
            wake.clear()
            timer = None if due is None else loop.call_at(due - early_s, wake.set)
            await wake.wait()
            if timer is not None:
                timer.cancel()
            if core.counters:
                counters.update(core.counters)
                core.counters.clear()
    finally:
        stopping.cancel()
        for subscriber in subscribers:
            subscriber.undeclare()


async def _wait_any(wake: asyncio.Event, stop: asyncio.Event, timeout: float | None) -> None:
    waiters = {asyncio.ensure_future(wake.wait()), asyncio.ensure_future(stop.wait())}
    try:
        await asyncio.wait(waiters, timeout=timeout, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for waiter in waiters:
            waiter.cancel()


async def _run_replay(
    config: MocapConfig, session: zenoh.Session, publisher: PosePublisher, stop: asyncio.Event, counters: Counter[str]
) -> None:
    loop = asyncio.get_running_loop()
    names = {b.source_name: b.name for b in config.bodies}
    gate = PoseGate(names, f"replay {config.replay.path}")
    core = ReplayCore(read_log(config.replay.path, config.replay.frame), config.replay.speed)
    core.start(loop.time())
    while not stop.is_set() and not core.finished:
        admitted = []
        for raw in core.poses_to_send(loop.time()):
            body = gate.body_for(raw.body)
            if body is None:
                continue
            sample = PoseSample(body, raw.seq, raw.capture_time_ns, raw.position_m, raw.q_wxyz, raw.frame, raw.valid)
            if gate.admit(sample):
                admitted.append(sample)
        for frame in frames_of(admitted):
            publisher.publish(frame)
        due = core.get_timer()
        if due is not None:
            await _wait_any(asyncio.Event(), stop, max(0.0, due - loop.time()))
        counters.update(gate.counters)
        gate.counters.clear()
    log.info("replay of %s finished", config.replay.path)


async def _run_ros2(
    config: MocapConfig, session: zenoh.Session, publisher: PosePublisher, stop: asyncio.Event, counters: Counter[str]
) -> None:
    loop = asyncio.get_running_loop()
    gate = PoseGate({b.name: b.name for b in config.bodies}, f"ros2 ({config.ros2.convention})")
    ros_clock = RosClock()
    seqs: dict[str, int] = {}

    def on_pose(body: str, payload: bytes) -> None:
        seqs[body] = seqs.get(body, -1) + 1
        try:
            sample = decode_cdr(body, payload, seqs[body] % 2**32, config.ros2.frame)
        except PoseDecodeError as err:
            counters["cdr_rejected"] += 1
            log.warning("ros2 input: %s", err)
            return
        if config.ros2.stamps == "ros_time":  # onto this host's monotonic clock, which the gateway shares
            sample = dataclasses.replace(sample, capture_time_ns=sample.capture_time_ns - ros_clock.offset_ns())
        if gate.admit(sample):
            publisher.publish(MocapFrame.of_samples([sample]))  # each ROS topic carries one body

    subscribers = []
    for body in config.bodies:
        if config.ros2.convention == "ros2dds":
            key = ros2dds_key(body.source_name)
        else:
            key = rmw_zenoh_key_any_hash(body.source_name, config.ros2.domain_id)
        subscribers.append(session.declare_subscriber(key, _handing_over(loop, on_pose, body.name)))
    try:
        while not stop.is_set():
            await _wait_any(asyncio.Event(), stop, 1.0)
            counters.update(gate.counters)
            gate.counters.clear()
    finally:
        for subscriber in subscribers:
            subscriber.undeclare()


async def _run_sdk(
    config: MocapConfig, session: zenoh.Session, publisher: PosePublisher, stop: asyncio.Event, counters: Counter[str]
) -> None:
    loop = asyncio.get_running_loop()
    gate = PoseGate({b.source_name: b.name for b in config.bodies}, f"{config.source} at {config.sdk.hostname}")

    def hand_over(samples: list[PoseSample]) -> None:
        loop.call_soon_threadsafe(publisher.publish, MocapFrame.of_samples(samples))

    bridge = SdkBridge(config.source, config.sdk, gate, hand_over)
    halt = threading.Event()
    worker = loop.run_in_executor(None, bridge.run, halt)
    try:
        await stop.wait()
    finally:
        halt.set()
        await worker
        counters.update(gate.counters)
        counters.update(bridge.counters)


SOURCES: dict[str, SourceRunner] = {"sim": _run_sim, "replay": _run_replay, "ros2": _run_ros2}
SOURCES.update(dict.fromkeys(SDK_KINDS, _run_sdk))


async def _report_stats(
    session: zenoh.Session, period_s: float, snapshot: Callable[[], dict[str, Any]], stop: asyncio.Event
) -> None:
    publisher = session.declare_publisher(STATS_KEY, encoding=zenoh.Encoding.APPLICATION_JSON)
    while not stop.is_set():
        await _wait_any(asyncio.Event(), stop, period_s)
        publisher.put(json.dumps(snapshot()))


async def _join_zenoh(config: MocapConfig, stop: asyncio.Event) -> zenoh.Session | None:
    """Open the session, retrying with back-off while the router is not up yet (None if stopped first)."""
    delay = 0.5
    while not stop.is_set():
        try:
            return open_session(config.zenoh)
        except zenoh.ZError as err:
            log.warning(
                "cannot join Zenoh (%s, connect %s): %s; retrying in %.1f s",
                config.zenoh.mode,
                list(config.zenoh.connect),
                err,
                delay,
            )
        await _wait_any(asyncio.Event(), stop, delay)
        delay = min(5.0, 2 * delay)
    return None


async def run(config: MocapConfig, stop: asyncio.Event | None = None) -> int:
    """Run until stopped (or, for a replay, until the log ends). Returns the exit code."""
    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    for signum in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(signum, stop.set)
    session = await _join_zenoh(config, stop)
    if session is None:
        return 0
    counters: Counter[str] = Counter()
    try:
        publisher = PosePublisher(session, config, RosClock().offset_ns)

        def snapshot() -> dict[str, Any]:
            return {"source": config.source, **counters, **publisher.counters}

        log.info(
            "mocap source %r publishing %d bodies as %s", config.source, len(config.bodies), config.publish.encoding
        )
        log.info("froze %d startup objects out of the garbage collector's full passes", freeze_startup())
        pauses = GcPauses().install()
        async with asyncio.TaskGroup() as group:
            group.create_task(_report_stats(session, config.publish.stats_period_s, snapshot, stop))
            source = group.create_task(SOURCES[config.source](config, session, publisher, stop, counters))
            source.add_done_callback(lambda _task: stop.set())
            await asyncio.sleep(0)  # the source has declared its subscribers
            member = lockstep.join(session)  # on vehicle_sim's sim clock from here, if the loop is one
        if member is not None:
            member.close()
        publisher.close()
        pauses.uninstall()
        log.info("mocap stopped: %s; garbage collector: %s", json.dumps(snapshot()), pauses.to_json())
    finally:
        session.close()
    return 0
