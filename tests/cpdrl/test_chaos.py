"""The chaos switch: off unless named, refused when malformed, seeded per process life, and a crash is a
real SIGKILL announced by one line."""
import signal
import subprocess
import sys

import gymnasium as gym
import pytest

import cpdrl.chaos as chaos_module
import student_worker.envs  # noqa: F401  (registers the presets' envs)
from cpdrl.chaos import CHAOS_VARIABLE, LIFE_VARIABLE, Chaos, CrashingEnv, TeacherFaults
from protocol.presets import POINT_MASS


def test_chaos_is_off_unless_the_environment_names_it():
    assert Chaos.from_environment({}) is None
    assert Chaos.from_environment({CHAOS_VARIABLE: "  "}) is None
    assert Chaos.from_environment({CHAOS_VARIABLE: "seed=3,worker_step=2e-5"}) == Chaos(seed=3, worker_step=2e-5)


@pytest.mark.parametrize("text, named", [
    ("worker_step=1e-5", "seed is missing"),
    ("seed=1,worker_steps=1e-5", "'worker_steps=1e-5'"),
    ("seed=1,teacher_episode=often", "teacher_episode = 'often'"),
    ("seed=1,worker_reset=1.5", "worker_reset = 1.5"),
    ("seed=1,worker_reset=-0.1", "worker_reset = -0.1"),
    ("seed=x", "seed = 'x'"),
])
def test_a_malformed_chaos_setting_is_refused_naming_the_field(text, named):
    with pytest.raises(ValueError, match=CHAOS_VARIABLE) as error:
        Chaos.parse(text)
    assert named in str(error.value)


def test_each_process_life_draws_its_own_seeded_stream():
    chaos = Chaos(seed=1)

    def draws(role, name, life):
        return chaos.stream(role, name, {LIFE_VARIABLE: str(life)}).random(4).tolist()

    assert draws("worker", "r", 0) == draws("worker", "r", 0)
    assert len({tuple(draws(*key)) for key in [("worker", "r", 0), ("worker", "r", 1), ("worker", "s", 0),
                                               ("teacher", "r", 0)]}) == 4
    assert Chaos(seed=2).stream("worker", "r", {}).random() != chaos.stream("worker", "r", {}).random()


def test_each_lease_of_a_pulled_run_draws_its_own_streams():
    chaos = Chaos(seed=1)

    def draws(lease_id):
        env = CrashingEnv(gym.make(POINT_MASS.env_id), chaos, "r", lease_id)
        return env.step_draws.random(3).tolist(), env.reset_draws.random(3).tolist()

    assert draws("n-1") == draws("n-1") and draws("") == draws("")
    assert len({str(draws(lease)) for lease in ["", "n-1", "n-2"]}) == 3


def test_teacher_faults_crash_at_the_phase_an_applied_episode_armed(monkeypatch):
    crashes = []
    monkeypatch.setattr(chaos_module, "crash", lambda role, name, where: crashes.append((role, name, where)))
    faults = TeacherFaults(Chaos(seed=5, teacher_episode=0.5), "t0")
    phases = []
    for _ in range(40):
        faults("applied")
        armed = faults.armed
        phases.append(armed)
        faults("staged")
        faults("durable")
        if armed is not None:
            faults.armed = None  # the process would be gone; go on as its next life
    hits = [phase for phase in phases if phase is not None]
    assert len(crashes) == len(hits) > 5  # about half of 40
    assert {where.split()[3] for _, _, where in crashes} == set(hits) == {"applied", "staged", "durable"}
    assert all(role == "teacher" and name == "t0" for role, name, _ in crashes)


def test_teacher_faults_never_crash_at_rate_zero(monkeypatch):
    monkeypatch.setattr(chaos_module, "crash", lambda *args: pytest.fail("crashed at rate 0"))
    faults = TeacherFaults(Chaos(seed=5), "t0")
    for phase in ["applied", "staged", "durable"] * 100:
        faults(phase)
    assert faults.applied == 100


def test_a_crashing_env_kills_its_process_after_saying_where():
    script = """
import gymnasium as gym, student_worker.envs
from cpdrl.chaos import Chaos, CrashingEnv
env = CrashingEnv(gym.make("cpdrl/PointMass-v0"), Chaos(seed=1, worker_step=0.01), "run-a")
env.reset(seed=0)
for _ in range(100_000):
    if any(env.step(env.action_space.sample())[2:4]):
        env.reset()
print("survived")
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == -signal.SIGKILL, done.stderr
    assert "survived" not in done.stdout
    assert "cpdrl chaos: worker run-a crashes at step" in done.stderr
