"""Key expressions: the layout, name validation, wildcards that Zenoh itself matches, and parsing back."""
import pytest
import zenoh

from protocol.codec import ProtocolError
from protocol.keys import NamespaceKeys, ParsedKey, RunKeys, check_name, parse_key

RUN = RunKeys("lab", "pm-seed.3")


def test_layout():
    assert RUN.prefix == "cpdrl/lab/pm-seed.3"
    assert RUN.hello == "cpdrl/lab/pm-seed.3/hello"
    assert RUN.contexts("w0") == "cpdrl/lab/pm-seed.3/contexts/w0"
    assert RUN.episodes == "cpdrl/lab/pm-seed.3/episodes"
    assert RUN.acks("w0") == "cpdrl/lab/pm-seed.3/acks/w0"
    assert RUN.eval == "cpdrl/lab/pm-seed.3/eval"
    assert RUN.status == "cpdrl/lab/pm-seed.3/status"
    assert RUN.alive_teacher == "cpdrl/lab/pm-seed.3/alive/teacher"
    assert RUN.alive_worker("w0", "1f") == "cpdrl/lab/pm-seed.3/alive/worker/w0/1f"


@pytest.mark.parametrize("name", ["", "a/b", "*", "**", "$*", "a b", "..", ".", "x" * 65, "é", "a#b", "a?b"])
def test_unsafe_names_are_refused(name):
    for make in (lambda: RunKeys(name, "run"), lambda: RunKeys("ns", name), lambda: RUN.contexts(name),
                 lambda: RUN.acks(name), lambda: RUN.alive_worker(name, "1f"), lambda: RUN.alive_worker("w0", name),
                 lambda: NamespaceKeys(name)):
        with pytest.raises(ProtocolError) as info:
            make()
        assert info.value.reason_code == "bad_name"
        assert info.value.field in {"namespace", "run_id", "worker_id", "life"}
        assert "[A-Za-z0-9_.-]" in str(info.value)


def test_check_name_accepts_the_safe_charset():
    name = "A-z_0.9" + "x" * 57
    assert check_name(name, "run_id") == name
    with pytest.raises(ProtocolError, match="run_id: expected a string"):
        check_name(None, "run_id")


def test_every_key_is_a_valid_zenoh_key():
    keys = [RUN.hello, RUN.contexts("w0"), RUN.episodes, RUN.acks("w0"), RUN.eval, RUN.status,
            RUN.alive_teacher, RUN.alive_worker("w0", "1f"), RUN.alive_workers]
    ns = NamespaceKeys("lab")
    keys += [ns.all, ns.hello, ns.episodes, ns.eval, ns.status, ns.alive_workers]
    for key in keys:
        assert str(zenoh.KeyExpr(key)) == key


def test_namespace_wildcards_match_every_run_and_no_other_namespace():
    ns = NamespaceKeys("lab")
    other = RunKeys("other", "pm-seed.3")
    for wildcard, concrete, foreign in [
        (ns.hello, RUN.hello, other.hello),
        (ns.episodes, RUN.episodes, other.episodes),
        (ns.eval, RUN.eval, other.eval),
        (ns.status, RUN.status, other.status),
        (ns.alive_workers, RUN.alive_worker("w0", "1f"), other.alive_worker("w0", "1f")),
        (ns.all, RUN.acks("w0"), other.acks("w0")),
        (RUN.alive_workers, RUN.alive_worker("w7", "1f"), RUN.alive_teacher),
    ]:
        assert zenoh.KeyExpr(wildcard).intersects(concrete)
        assert not zenoh.KeyExpr(wildcard).intersects(foreign)
    assert not zenoh.KeyExpr(ns.episodes).intersects(RUN.eval)


def test_parse_key_round_trips():
    assert parse_key(RUN.episodes) == ParsedKey("lab", "pm-seed.3", "episodes")
    assert parse_key(RUN.hello).channel == "hello"
    assert parse_key(RUN.status).channel == "status"
    assert parse_key(RUN.eval).channel == "eval"
    assert parse_key(RUN.contexts("w0")) == ParsedKey("lab", "pm-seed.3", "contexts", "w0")
    assert parse_key(RUN.acks("w1")) == ParsedKey("lab", "pm-seed.3", "acks", "w1")
    assert parse_key(RUN.alive_teacher) == ParsedKey("lab", "pm-seed.3", "alive/teacher")
    assert parse_key(zenoh.KeyExpr(RUN.alive_worker("w2", "9a"))) == ParsedKey("lab", "pm-seed.3", "alive/worker", "w2",
                                                                               "9a")


@pytest.mark.parametrize("key, code", [
    ("other/lab/run/episodes", "bad_key"),
    ("cpdrl/lab/run", "bad_key"),
    ("cpdrl/lab/run/unknown", "bad_key"),
    ("cpdrl/lab/run/episodes/extra", "bad_key"),
    ("cpdrl/lab/run/contexts", "bad_key"),
    ("cpdrl/lab/run/alive/worker", "bad_key"),
    ("cpdrl/lab/run/alive/worker/w0", "bad_key"),  # a worker token names its life
    ("cpdrl/lab/run/alive/worker/w0/1f/x", "bad_key"),
    ("cpdrl/lab/run/alive/teacher/x", "bad_key"),
    ("cpdrl/l@b/run/episodes", "bad_name"),
    ("cpdrl/lab/r*n/episodes", "bad_name"),
    ("cpdrl/lab/run/acks/w 1", "bad_name"),
])
def test_parse_key_refuses_foreign_keys(key, code):
    with pytest.raises(ProtocolError) as info:
        parse_key(key)
    assert info.value.reason_code == code
