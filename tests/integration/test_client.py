"""TeacherContexts against a real teacher process: what a user of the client meets besides training."""
from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest

import student_worker.client as client
import student_worker.envs  # noqa: F401  (registers the environments)
from protocol.keys import RunKeys
from student_worker.client import TeacherContexts, preset_of
from student_worker.connection import TeacherConnection
from student_worker.session import WorkerRefused
from tests.service_helpers import client_session, free_endpoint, read_log_records, teacher_process, tiny_job


def test_the_preset_is_told_by_the_env_unless_two_presets_share_it():
    assert preset_of(gym.make("cpdrl/PointMass-v0")) == "point_mass"
    with pytest.raises(ValueError, match="pass preset="):
        preset_of(gym.make("cpdrl/StumpTracks-v0"))  # the trivial and the infeasible setting


@pytest.mark.slow
def test_one_wrapper_per_run_no_fork_and_final_refusals(tmp_path, monkeypatch):
    job = tiny_job(tmp_path, methods=["currot"])
    run_id = job.runs()[0].run_id
    endpoint = free_endpoint()
    with teacher_process(job, endpoint, tmp_path):
        env = TeacherContexts(gym.make("cpdrl/PointMass-v0"), run_id=run_id, connect=endpoint,
                              namespace=job.namespace, out=tmp_path / "client")
        try:
            with pytest.raises(ValueError, match="one wrapped env per run"):
                TeacherContexts(gym.make("cpdrl/PointMass-v0"), connection=env.connection)
            with pytest.raises(ValueError, match="already has a TeacherContexts in this process"):
                TeacherContexts(gym.make("cpdrl/PointMass-v0"), run_id=run_id, connect=endpoint,
                                namespace=job.namespace, out=tmp_path / "client")
            started = time.monotonic()
            with pytest.raises(WorkerRefused) as refused:
                TeacherContexts(gym.make("cpdrl/PointMass-v0"), run_id="no-such-run", connect=endpoint,
                                namespace=job.namespace, out=tmp_path / "client")
            assert refused.value.refusal == "unknown_run" and time.monotonic() - started < 10  # final: no retrying
            monkeypatch.setattr(client.os, "getpid", lambda: -1)  # as in a forked child
            with pytest.raises(RuntimeError, match="forked process"):
                env.reset()
        finally:
            env.close()


@pytest.mark.slow
def test_a_second_process_under_the_same_worker_id_waits_and_then_says_why(tmp_path):
    """Two learners under one worker id would share its seqs and contexts (the teacher drops half their
    episodes as repeats): the teacher refuses a second life of the id while the first one's token stands,
    as it does a restarted worker until its predecessor's token has gone. A token another peer holds on
    the id's key, under a life of its own, blocks nothing."""
    job = tiny_job(tmp_path, methods=["currot"])
    run_id = job.runs()[0].run_id
    endpoint = free_endpoint()
    with teacher_process(job, endpoint, tmp_path), client_session(endpoint) as other:
        stray = other.liveliness().declare_token(RunKeys(job.namespace, run_id).alive_worker("learner-1", "0"))
        first = TeacherContexts(gym.make("cpdrl/PointMass-v0"), run_id=run_id, connect=endpoint,
                                namespace=job.namespace, out=tmp_path / "client", worker_id="learner-1",
                                join_timeout_s=10)
        second = TeacherConnection(other, job.namespace, run_id, "point_mass", tmp_path / "second",
                                   worker_id="learner-1", join_timeout_s=3)
        with pytest.raises(TimeoutError, match=f"worker id learner-1 of run {run_id} is held by another live process"):
            second.join()
        first.close()
        second.join_timeout_s = 10
        assert second.join().run_id == run_id
        second.close()
        stray.undeclare()


def test_episodes_and_an_evaluation_reach_the_run_directory(tmp_path):
    job = tiny_job(tmp_path, methods=["currot"])
    run_id = job.runs()[0].run_id
    endpoint = free_endpoint()
    rng = np.random.default_rng(0)
    with teacher_process(job, endpoint, tmp_path):
        with TeacherContexts(gym.make("cpdrl/PointMass-v0"), run_id=run_id, connect=endpoint,
                             namespace=job.namespace, out=tmp_path / "client") as env:
            contexts = []
            for _ in range(12):
                env.reset()
                contexts.append(np.array(env.unwrapped.context, dtype=np.float64))
                done = False
                while not done:
                    _, _, terminated, truncated, _ = env.step(env.action_space.sample())
                    done = terminated or truncated
            result = env.evaluate(lambda obs: rng.uniform(-1, 1, (obs.shape[0], 2)), epoch=0)
            env.finish(ack_timeout_s=30)
        logged = read_log_records(tmp_path / "runs" / run_id)
        evaluations = (tmp_path / "runs" / run_id / "evaluations.csv").read_text().splitlines()
    assert [m.context_id for m in logged] == list(range(12))
    np.testing.assert_array_equal(np.stack([m.context for m in logged]), np.stack(contexts))
    assert sum(m.rewards.shape[0] for m in logged) == env.total_steps
    assert len(evaluations) == 2 and evaluations[1].startswith(f"0,{env.total_steps},")
    assert result.discounted_returns.shape == (job.evaluation["eval_episodes"],)
    assert list((tmp_path / "client" / run_id / "student").glob("spool-*/*.episode")) == []


@pytest.mark.slow
def test_any_learner_keeps_its_checkpoint_at_the_teacher_for_another_host(tmp_path):
    """A client's own checkpoint bytes (here 1.2 MB: three pieces) stored at the teacher, read back whole by
    the client of another host that takes the run up; the stale first client can no longer replace it."""
    job = tiny_job(tmp_path, methods=["currot"])
    run_id = job.runs()[0].run_id
    endpoint = free_endpoint()
    data = np.random.default_rng(0).bytes(1_200_000)
    with teacher_process(job, endpoint, tmp_path):
        with TeacherContexts(gym.make("cpdrl/PointMass-v0"), run_id=run_id, connect=endpoint, namespace=job.namespace,
                             out=tmp_path / "host-a", worker_id="host-a") as first:
            assert first.load_learner() is None
            assert first.save_learner(3, data)
        with TeacherContexts(gym.make("cpdrl/PointMass-v0"), run_id=run_id, connect=endpoint, namespace=job.namespace,
                             out=tmp_path / "host-b", worker_id="host-b") as second:
            assert second.load_learner() == (3, data)
            assert second.load_learner(newer_than=3) is None
            with client_session(endpoint) as session:  # host-a's learner, back after the run moved on
                stale = TeacherConnection(session, job.namespace, run_id, "point_mass", tmp_path / "stale",
                                          worker_id="host-a")
                stale.session.joined = True  # as if it had never noticed the run move
                assert stale.send_checkpoint(4, b"stale") is False
                stale.close()
            assert second.load_learner() == (3, data)
