"""Teacher checkpoints without unpickling: every curriculum's state, after episodes and updates, goes through
the run store's checkpoint file (read with weights_only=True) and comes back bit for bit; a crafted
checkpoint is refused and nothing in it runs."""
from __future__ import annotations

import builtins

import numpy as np
import pytest
import torch

from protocol.episode import Episode
from protocol.presets import POINT_MASS
from teacher_service.curricula import make_curriculum, offered_curricula
from teacher_service.dealer import ContextDealer
from teacher_service.plain_state import from_plain, to_plain
from teacher_service.run_store import RunStore
from teacher_service.state_hash import state_digest
from tests.teacher_service.test_vds import policy

# Settings that make each curriculum update within the 120 episodes driven (the others update by then).
FAST = {"currot": {"n_update": 10}, "cp_drl": {"n_update": 10}, "alp_gmm": {"fit_rate": 40},
        "goal_gan": {"pretrain_samples": 100, "pretrain_iters": 10, "gan_iters": 10, "fit_rate": 40},
        "sprl": {"episodes_per_update": 20}}


def episode(context: np.ndarray, rng: np.random.Generator, signals: tuple[str, ...], with_policy: bool) -> Episode:
    t = 40  # 120 episodes: 4,800 steps, past VDS's first update at 4,096
    states = rng.standard_normal((t + 1, POINT_MASS.state_dim))
    rewards = rng.standard_normal(t)
    return Episode(context, states[:-1], rng.uniform(-1, 1, (t, POINT_MASS.action_dim)), rewards, states[1:],
                   np.arange(t) == t - 1, float(rewards.sum()), float(rewards.sum()), bool(rng.random() < 0.3),
                   {name: rng.standard_normal(t) for name in signals}, policy() if with_policy else None)


@pytest.mark.parametrize("method", offered_curricula())
def test_every_curriculum_state_survives_a_weights_only_checkpoint(method, tmp_path):
    options = FAST.get(method, {})
    curriculum = make_curriculum(method, POINT_MASS, seed=3, **options)
    dealer = ContextDealer(curriculum, window=2)
    queue, rng = dealer.initial(), np.random.default_rng(0)
    for i in range(120):
        finished = queue.pop(0)
        queue.append(dealer.apply(finished.context_id, episode(
            finished.context, rng, tuple(curriculum.signals), curriculum.needs_policy and i % 40 == 0)))
    assert curriculum.version > 0 or method in ("random", "default"), "no update to carry"
    store = RunStore(tmp_path, "run", {"method": method})
    state = {"curriculum": curriculum.state_dict(), "dealer": dealer.state_dict()}
    store.save_checkpoint(state)
    store.close()
    loaded = RunStore(tmp_path, "run", {"method": method}, resume=True).load_checkpoint()
    assert state_digest(loaded) == state_digest(state)
    restored = make_curriculum(method, POINT_MASS, seed=99, **options)
    restored.load_state_dict(loaded["curriculum"])
    assert state_digest(restored.state_dict()) == state_digest(curriculum.state_dict())
    np.testing.assert_array_equal(restored.sample(500), curriculum.sample(500))


class Payload:
    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return builtins.exec, (f"open({self.marker!r}, 'w').write('ran')",)


def test_a_crafted_teacher_checkpoint_is_refused_and_nothing_runs(tmp_path):
    store = RunStore(tmp_path, "run", {"seed": 1})
    store.close()
    marker = tmp_path / "ran"
    for crafted in (Payload(str(marker)),
                    {"format": "cpdrl-teacher-1", "config_hash": store.config_hash, "state": Payload(str(marker))}):
        torch.save(crafted, store.checkpoint_path)
        with pytest.raises(ValueError, match="not a checkpoint this teacher reads"):
            RunStore(tmp_path, "run", {"seed": 1}, resume=True).load_checkpoint()
        assert not marker.exists()


def test_plain_state_keeps_every_type_and_refuses_what_it_cannot_store():
    from collections import Counter

    state = {"a": np.arange(6, dtype=np.float32).reshape(2, 3), "b": np.float64(0.1), "c": np.int64(-3),
             "d": (1, [np.bool_(True), None, "x"]), "e": Counter(x=2), "f": torch.ones(2), "g": np.array([], bool)}
    back = from_plain(to_plain(state))
    assert state_digest(back) == state_digest(state) and type(back["b"]) is np.float64 and type(back["d"]) is tuple
    assert back["a"].dtype == np.float32 and back["a"].shape == (2, 3) and back["e"] == {"x": 2}
    for bad in ({"x": object()}, {"x": np.array(["s"])}, {"x": {"__ndarray__": 1}}, {"x": {1, 2}}):
        with pytest.raises(TypeError, match="to_plain"):
            to_plain(bad)
