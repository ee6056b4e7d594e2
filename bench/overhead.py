"""The service's overhead: PPO + cp_drl on Point Mass in-process against a real teacher and worker.

    python bench/overhead.py                   # writes bench/results/overhead.json (about 8 minutes)
    python bench/overhead.py --profile         # where the service's time goes (needs py-spy)

Both sides run the same job (same seeds, so the same curriculum states, checked by their hashes) as
fresh processes: `taskset -c 0` on every process ("pinned"), then on all cores ("unpinned"), in the
order in-process, service, in-process, service, ... What is timed is the training, not start-up:
  in-process: the `run_in_process` call, in its own process;
  service:    from the worker's "joined run" log line to the mtime of its final learner.pt, which it
              writes right after its last epoch (the checkpoints it writes are service costs, kept in).
Both windows hold the first Student's construction (about 1 s of lazy imports, the same code on both
sides), the epoch-0 evaluation and the training epochs; `ratio_training` takes out of both windows the
construction time measured in a separate fresh process. CPU seconds are reported too: they are less
disturbed by other work on the machine than wall time.
"""
from __future__ import annotations

import argparse
import csv
import datetime
import json
import os
import re
import resource
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
from teacher_cost import machine, summary, write

from protocol.presets import POINT_MASS

EPOCHS = 8
JOB = {"methods": ["cp_drl"], "seeds": [1], "window": 2, "workers": 1,
       "evaluation": {"eval_every": 1000, "eval_episodes": 10}}  # full PPO settings; one small evaluation
TARGET, GOAL = 0.95, 0.97
SPY_RATE = 100  # py-spy samples per second in --profile
PROJECT = ("teacher_service/", "student_worker/", "protocol/", "cpdrl/", "stable_baselines3/")
SERVICE = ("teacher_service/service.py", "teacher_service/run_store.py", "teacher_service/run_session.py",
           "teacher_service/state_hash.py", "protocol/", "student_worker/worker.py")  # what in-process lacks


def job_config(out: Path, epochs: int) -> dict[str, Any]:
    return {**JOB, "epochs": epochs, "out": str(out / "runs"), "namespace": f"bench{os.getpid()}"}


def cpdrl(cpus: str, *args: str) -> list[str]:
    return ["taskset", "-c", cpus, sys.executable, "-m", "cpdrl", "-v", *args]


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def wait_for_line(log: Path, text: str, process: subprocess.Popen, timeout: float = 120.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for line in log.read_text().splitlines():
            if text in line:
                return line
        if process.poll() is not None:
            raise RuntimeError(f"{process.args[3:]} exited with {process.returncode}: {log.read_text()[-2000:]}")
        time.sleep(0.05)
    raise TimeoutError(f"no {text!r} in {log} after {timeout} s")


def log_time(line: str) -> float:
    """The wall-clock time of a `cpdrl -v` log line (asctime, local time, milliseconds)."""
    return datetime.datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f").timestamp()


def process_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a live process, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def spy(out: Path | None) -> list[str]:
    """A py-spy prefix sampling the command into `out` (raw collapsed stacks); none without `out`."""
    if out is None:
        return []
    return ["py-spy", "record", "-r", str(SPY_RATE), "-f", "raw", "--nonblocking", "-o", str(out), "--"]


def cpdrl_pid(process: subprocess.Popen) -> int:
    """The cpdrl process itself: under py-spy its child (taskset execs python in place)."""
    if process.args[0] != "py-spy":
        return process.pid
    return int(Path(f"/proc/{process.pid}/task/{process.pid}/children").read_text().split()[0])


def stop(process: subprocess.Popen) -> None:
    """SIGTERM to the cpdrl process (py-spy then writes its profile and exits with it)."""
    if process.poll() is None:
        os.kill(cpdrl_pid(process), signal.SIGTERM)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


# -- the two sides ----------------------------------------------------------------------------------


def run_service(
    cpus: str, epochs: int, tmp: Path, worker_cpus: str | None = None, profile: bool = False
) -> dict[str, Any]:
    """A teacher, then (once it serves) one worker: `cpdrl` processes under `taskset -c cpus` (the
    worker on `worker_cpus` if given); with `profile`, each sampled by py-spy into tmp/*.raw."""
    from cpdrl.config import JobConfig

    job = job_config(tmp, epochs)
    spec = JobConfig.from_dict(job).runs()[0]
    job_file, endpoint = tmp / "job.json", free_endpoint()
    job_file.write_text(json.dumps(job))
    teacher_log, worker_log = tmp / "teacher.log", tmp / "worker.log"
    with open(teacher_log, "w") as tlog, open(worker_log, "w") as wlog:
        teacher = subprocess.Popen(
            spy(tmp / "teacher.raw" if profile else None)
            + cpdrl(cpus, "teacher", "--job-json", str(job_file), "--listen", endpoint),
            stdout=tlog, stderr=subprocess.STDOUT,
        )
        try:
            wait_for_line(teacher_log, "teacher serving", teacher)
            teacher_cpu, worker_cpu = process_cpu_s(cpdrl_pid(teacher)), children_cpu_s()
            worker = subprocess.Popen(
                spy(tmp / "worker.raw" if profile else None) + cpdrl(
                    worker_cpus or cpus, "worker", "--run", spec.run_id, "--preset", spec.preset,
                    "--namespace", job["namespace"], "--connect", endpoint, "--out", job["out"],
                ),
                stdout=wlog, stderr=subprocess.STDOUT,
            )
            if worker.wait(timeout=1800) != 0:
                raise RuntimeError(f"worker exited with {worker.returncode}: {worker_log.read_text()[-2000:]}")
            teacher_cpu, worker_cpu = process_cpu_s(cpdrl_pid(teacher)) - teacher_cpu, children_cpu_s() - worker_cpu
        finally:
            stop(teacher)
    joined = log_time(wait_for_line(worker_log, "joined run", worker))
    run_dir = Path(job["out"]) / spec.run_id
    with open(run_dir / "metrics.csv", newline="") as f:
        hashes = [row["state_hash"] for row in csv.DictReader(f)]
    return {
        "train_s": (run_dir / "student" / "learner.pt").stat().st_mtime - joined,
        "teacher_cpu_s": teacher_cpu,  # while the worker lived: curriculum and service work
        "worker_process_cpu_s": worker_cpu,  # the whole worker process, start-up included
        "state_hashes": hashes,
    }


def profile_summary(raw: Path, root: str, top: int = 12) -> dict[str, Any]:
    """Seconds sampled under `root`, each sample given to its innermost project (or SB3) function;
    the largest of those, and the service's own code (not run in-process) on its own."""
    innermost: Counter[str] = Counter()
    for line in raw.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        frames = [re.sub(r":\d+\)$", ")", frame) for frame in stack.split(";")]
        if any(frame.startswith(root + " ") for frame in frames):
            ours = [frame for frame in frames if any(f"({package}" in frame for package in PROJECT)]
            innermost[ours[-1]] += int(count)
    service = Counter({frame: n for frame, n in innermost.items() if any(f"({path}" in frame for path in SERVICE)})
    return {
        "total_s": sum(innermost.values()) / SPY_RATE,
        "innermost_s": [(frame, n / SPY_RATE) for frame, n in innermost.most_common(top)],
        "service_s": sum(service.values()) / SPY_RATE,
        "service_innermost_s": [(frame, n / SPY_RATE) for frame, n in service.most_common(top)],
    }


def profile(epochs: int) -> dict[str, Any]:
    """One service run, teacher on core 1 and worker on core 0, both sampled by py-spy (wall clock)."""
    with tempfile.TemporaryDirectory(prefix="bench-profile-") as tmp:
        result = run_service("1", epochs, Path(tmp), worker_cpus="0", profile=True)
        return {
            "train_s": result["train_s"], "teacher_cpu_s": result["teacher_cpu_s"],
            "teacher": profile_summary(Path(tmp) / "teacher.raw", "TeacherService.serve"),
            "worker": profile_summary(Path(tmp) / "worker.raw", "StudentWorker.run"),
        }


def run_inprocess(cpus: str, epochs: int, tmp: Path) -> dict[str, Any]:
    """This script's `inprocess` command in a fresh process under `taskset -c cpus`, then `construction`."""
    job_file, result, probe = tmp / "job.json", tmp / "inprocess.json", tmp / "construction.json"
    job_file.write_text(json.dumps(job_config(tmp, epochs)))
    before = children_cpu_s()
    this = ["taskset", "-c", cpus, sys.executable, __file__]
    subprocess.run([*this, "inprocess", str(job_file), str(result)], check=True)
    process_cpu = children_cpu_s() - before
    subprocess.run([*this, "construction", str(job_file), str(probe)], check=True)
    return {**json.loads(result.read_text()), **json.loads(probe.read_text()), "process_cpu_s": process_cpu}


def inprocess_command(job_file: str, result_file: str) -> None:
    """One timed `run_in_process` of the job's single run."""
    from cpdrl.config import JobConfig
    from cpdrl.inprocess import run_in_process

    spec = JobConfig.from_dict(json.loads(Path(job_file).read_text())).runs()[0]
    cpu, start = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    record, _, student = run_in_process(
        spec.resolved_preset(), spec.method, spec.seed, spec.epochs, window=spec.window,
        curriculum_options=spec.curriculum,
    )
    train_s, after = time.perf_counter() - start, resource.getrusage(resource.RUSAGE_SELF)
    Path(result_file).write_text(json.dumps({
        "train_s": train_s, "train_cpu_s": after.ru_utime + after.ru_stime - cpu.ru_utime - cpu.ru_stime,
        "env_steps": int(student.model.num_timesteps), "episodes": len(record.episodes),
        "state_hashes": [row["state_hash"] for row in record.updates],
    }))


def construction_command(job_file: str, result_file: str) -> None:
    """The first Student's construction in a fresh process (its lazy imports included), never trained.

    Both training windows start with one; `ratio_training` takes this estimate out of both.
    """
    import torch

    import cpdrl.inprocess  # noqa: F401  (the modules the in-process run has loaded by then)
    from cpdrl.config import JobConfig
    from student_worker.contextual import recording
    from student_worker.training import Student

    spec = JobConfig.from_dict(json.loads(Path(job_file).read_text())).runs()[0]
    preset = spec.resolved_preset()
    torch.set_num_threads(1)
    start = time.perf_counter()
    Student(preset, spec.seed, recording(lambda: np.zeros(preset.context_space.dim), None, preset.gamma),
            total_epochs=spec.epochs)
    Path(result_file).write_text(json.dumps({"construction_s": time.perf_counter() - start}))


# -- the whole benchmark ----------------------------------------------------------------------------


def compare(cpus: str, repeats: int, epochs: int, env_steps: int) -> dict[str, Any]:
    """Alternating in-process and service runs; the ratio of each adjacent pair, and of the medians."""
    runs: dict[str, list[dict[str, Any]]] = {"inprocess": [], "service": []}
    for _ in range(repeats):
        for side, run in (("inprocess", run_inprocess), ("service", run_service)):
            with tempfile.TemporaryDirectory(prefix=f"bench-{side}-") as tmp:
                result = {**run(cpus, epochs, Path(tmp)), "loadavg_after": os.getloadavg()}
            result["steps_per_s"] = env_steps / result["train_s"]
            runs[side].append(result)
            print(f"  cpus {cpus} {side}: {result['train_s']:.2f} s, {result['steps_per_s']:.0f} steps/s", flush=True)
    pairs = list(zip(runs["inprocess"], runs["service"]))
    ratios = [i["train_s"] / s["train_s"] for i, s in pairs]
    speed = {side: [r["steps_per_s"] for r in rs] for side, rs in runs.items()}
    reference = runs["inprocess"][0]["state_hashes"]
    return {
        "cpus": cpus, "runs": runs,
        "steps_per_s": {side: summary(values) for side, values in speed.items()},
        "ratio_per_pair": ratios, "ratio": summary(ratios),
        "ratio_of_medians": float(np.median(speed["service"]) / np.median(speed["inprocess"])),
        "ratio_training": summary(
            [(i["train_s"] - i["construction_s"]) / (s["train_s"] - i["construction_s"]) for i, s in pairs]
        ),
        "cpu_ratio_whole_processes": summary(
            [i["process_cpu_s"] / (s["worker_process_cpu_s"] + s["teacher_cpu_s"]) for i, s in pairs]
        ),
        "same_curriculum_states": all(r["state_hashes"] == reference for rs in runs.values() for r in rs),
    }


def main() -> None:
    commands = {"inprocess": inprocess_command, "construction": construction_command}
    if len(sys.argv) > 1 and sys.argv[1] in commands:
        commands[sys.argv[1]](*sys.argv[2:4])
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=4, help="pairs (in-process, service) per setting")
    parser.add_argument("--epochs", type=int, default=EPOCHS, help="PPO epochs (rollouts of 4096 steps) per run")
    parser.add_argument("--out", help="file name under bench/results/ (overhead.json, overhead_profile.json)")
    parser.add_argument("--profile", action="store_true", help="instead: one py-spy profiled service run "
                        "(pip install py-spy) -> bench/results/overhead_profile.json")
    args = parser.parse_args()
    info = machine()
    if args.profile:
        result = {"machine": info, "epochs": args.epochs, **profile(args.epochs)}
        print("wrote", write(args.out or "overhead_profile.json", result))
        return
    env_steps = args.epochs * POINT_MASS.ppo.n_steps  # SB3 collects exactly n_steps per epoch
    settings = {"pinned": compare("0", args.repeats, args.epochs, env_steps),
                "unpinned": compare(f"0-{os.cpu_count() - 1}", args.repeats, args.epochs, env_steps)}
    info["loadavg_after"] = os.getloadavg()
    pinned = settings["pinned"]["ratio"]["median"]
    result = {
        "machine": info, "job": {**JOB, "epochs": args.epochs}, "env_steps_per_run": env_steps,
        "target": {"pinned_ratio_at_least": TARGET, "goal": GOAL},
        "met": {"pinned_ge_0.95": pinned >= TARGET, "pinned_ge_0.97": pinned >= GOAL}, **settings,
    }
    print(json.dumps({"met": result["met"], **{k: v["ratio"] for k, v in settings.items()}}, indent=2))
    print("wrote", write(args.out or "overhead.json", result))


if __name__ == "__main__":
    main()
