"""The config builder never leaves multicast on, and its teacher and worker configs really talk."""
import json
import queue
import socket
import time

import numpy as np
import pytest
import zenoh

from protocol.keys import RunKeys
from protocol.messages import Ack, EpisodeMessage, from_bytes, largest_limit, limits_for, to_bytes
from protocol.presets import POINT_MASS
from protocol.zenoh_config import (
    DEFAULT_ENDPOINT,
    WORKER_RETRY,
    ZENOH_FRAMING_BYTES,
    build_config,
    open_session,
)


def get(config: zenoh.Config, key: str):
    return json.loads(config.get_json(key))


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def write(tmp_path, text: str) -> str:
    path = tmp_path / "zenoh.json5"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("role, mode", [("teacher", "peer"), ("worker", "client"), ("router", "router")])
def test_defaults_per_role(role, mode):
    config = build_config(role)
    assert get(config, "mode") == mode
    assert get(config, "scouting/multicast/enabled") is False
    assert get(config, "scouting/gossip/enabled") is False
    assert get(config, "transport/shared_memory/enabled") is False
    assert get(config, "transport/link/rx/max_message_size") == largest_limit() + ZENOH_FRAMING_BYTES
    if role == "worker":
        assert get(config, "listen/endpoints") == []
        assert get(config, "connect/endpoints") == [DEFAULT_ENDPOINT]
        assert get(config, "connect/timeout_ms") == -1
        assert get(config, "connect/retry") == WORKER_RETRY
    else:
        assert get(config, "listen/endpoints") == [DEFAULT_ENDPOINT]
        assert get(config, "connect/endpoints") == []
    assert json.loads(str(config))["scouting"]["multicast"]["enabled"] is False


def test_explicit_arguments():
    config = build_config("teacher", listen=["tcp/127.0.0.1:9000"], connect=["tcp/10.0.0.2:7447"],
                          lease_ms=2000, max_message_bytes=1 << 20)
    assert get(config, "listen/endpoints") == ["tcp/127.0.0.1:9000"]
    assert get(config, "connect/endpoints") == ["tcp/10.0.0.2:7447"]
    assert get(config, "transport/link/tx/lease") == 2000
    assert get(config, "transport/link/rx/max_message_size") == 1 << 20


@pytest.mark.parametrize("kwargs", [dict(role="student"), dict(role="teacher", listen=["127.0.0.1:7447"]),
                                    dict(role="worker", connect=[""]), dict(role="teacher", lease_ms=0),
                                    dict(role="teacher", max_message_bytes=-1),
                                    dict(role="teacher", listen=["tcp/127.0.0.1:1"], lease_ms=1.5)])
def test_bad_arguments(kwargs):
    with pytest.raises(ValueError):
        build_config(**kwargs)


def test_a_file_that_enables_multicast_is_refused(tmp_path):
    path = write(tmp_path, '{ mode: "peer", scouting: { multicast: { enabled: true } } }')
    with pytest.raises(ValueError, match="multicast"):
        build_config("teacher", config_file=path)


def test_a_file_is_loaded_then_multicast_forced_off(tmp_path):
    path = write(tmp_path, '{ mode: "router", listen: { endpoints: ["tcp/127.0.0.1:9100"] },'
                           ' transport: { link: { tx: { lease: 3000 } } } }')
    config = build_config("teacher", config_file=path)
    assert get(config, "scouting/multicast/enabled") is False
    assert get(config, "mode") == "router"  # a file's mode stands
    assert get(config, "listen/endpoints") == ["tcp/127.0.0.1:9100"]
    assert get(config, "transport/link/tx/lease") == 3000
    assert get(config, "transport/shared_memory/enabled") is False
    overridden = build_config("teacher", listen=["tcp/127.0.0.1:9200"], config_file=path, lease_ms=1000)
    assert get(overridden, "listen/endpoints") == ["tcp/127.0.0.1:9200"]
    assert get(overridden, "transport/link/tx/lease") == 1000


def test_a_file_with_multicast_off_and_a_worker_without_endpoints(tmp_path):
    path = write(tmp_path, '{ scouting: { multicast: { enabled: false } } }')
    config = build_config("worker", config_file=path)
    assert get(config, "scouting/multicast/enabled") is False
    assert get(config, "connect/endpoints") == [DEFAULT_ENDPOINT]
    no_endpoint = write(tmp_path, '{ listen: { endpoints: [] } }')
    with pytest.raises(ValueError, match="no endpoint"):
        build_config("teacher", config_file=no_endpoint)


def test_open_session_refuses_zenoh_defaults():
    with pytest.raises(RuntimeError, match="multicast"):
        open_session(zenoh.Config())
    config = zenoh.Config()
    config.insert_json5("scouting/multicast/enabled", "false")
    with pytest.raises(RuntimeError, match="listen"):
        open_session(config)


def wait_for(predicate, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def test_teacher_and_worker_exchange_a_maximum_length_episode():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    keys, limits = RunKeys("test", "pm-0"), limits_for(POINT_MASS)
    teacher = open_session(build_config("teacher", listen=[endpoint]))
    worker = open_session(build_config("worker", connect=[endpoint]))
    try:
        to_teacher, to_worker = queue.Queue(), queue.Queue()
        teacher.declare_subscriber(keys.episodes, lambda s: to_teacher.put(s.payload.to_bytes()))
        worker.declare_subscriber(keys.acks("w0"), lambda s: to_worker.put(s.payload.to_bytes()))
        block, reliable = zenoh.CongestionControl.BLOCK, zenoh.Reliability.RELIABLE
        episodes = worker.declare_publisher(keys.episodes, congestion_control=block, reliability=reliable)
        acks = teacher.declare_publisher(keys.acks("w0"), congestion_control=block, reliability=reliable)
        wait_for(lambda: episodes.matching_status.matching and acks.matching_status.matching)

        rng = np.random.default_rng(0)
        t = POINT_MASS.max_episode_steps
        sent = EpisodeMessage("pm-0", "w0", 0, 0, 0, np.array([3.0, 0.5]), rng.standard_normal((t, 4)),
                              rng.standard_normal((t, 2)), rng.standard_normal(t), rng.standard_normal((t, 4)),
                              np.arange(t) == t - 1, 1.5, 2.5, True)
        episodes.put(to_bytes(sent))
        got = from_bytes(to_teacher.get(timeout=5), "episode", limits)
        for name in ("states", "actions", "rewards", "next_states", "dones", "context"):
            assert getattr(got, name).tobytes() == getattr(sent, name).tobytes()
        assert (got.seq, got.discounted_return, got.success) == (0, 1.5, True)

        acks.put(to_bytes(Ack("pm-0", "w0", [got.seq], [])))
        assert from_bytes(to_worker.get(timeout=5), "ack", limits).seqs.tolist() == [0]
    finally:
        worker.close()
        teacher.close()
