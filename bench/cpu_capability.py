"""Do torch's CPU kernels change a run's numbers, and what does pinning them cost? One machine's answer.

    python bench/cpu_capability.py [--epochs 2]     # writes bench/results/cpu_capability.json (a few minutes)

Runs are bit for bit on one machine, not across CPU models. Two things differ between CPUs that can be
pinned from the environment: the instruction set torch dispatches its kernels to (`ATEN_CPU_CAPABILITY`:
default, avx2, avx512; a CPU runs the best it has unless told) and, where torch uses MKL, MKL's code path
(`MKL_CBWR`, conditional numerical reproducibility). Each setting here trains the same CP-DRL Point Mass
run in-process for `--epochs` epochs in a fresh process (one torch thread, as a worker), and the result
holds, per setting, the capability torch then reports, the evaluation returns to the last digit, the
curriculum's state hash after each update, and the CPU seconds. Settings whose numbers equal each other
here would give one CPU's numbers on another only if the rest of the arithmetic (numpy's, the env's) is
the same there too: this measures one machine, and says so.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from typing import Any

from teacher_cost import machine, write

SETTINGS: dict[str, dict[str, str]] = {
    "native": {},
    "default": {"ATEN_CPU_CAPABILITY": "default"},
    "avx2": {"ATEN_CPU_CAPABILITY": "avx2"},
    "native, MKL_CBWR=COMPATIBLE": {"MKL_CBWR": "COMPATIBLE"},
    "native, MKL_CBWR=AVX2": {"MKL_CBWR": "AVX2"},
    "avx2, MKL_CBWR=AVX2": {"ATEN_CPU_CAPABILITY": "avx2", "MKL_CBWR": "AVX2"},
    "default, MKL_CBWR=COMPATIBLE": {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "COMPATIBLE"},
}
PINNED = ("ATEN_CPU_CAPABILITY", "MKL_CBWR")


def train(epochs: int) -> dict[str, Any]:
    """One run in this process (called in a fresh one with the setting's environment)."""
    import time

    import torch

    from cpdrl.inprocess import run_in_process
    from protocol.presets import get_preset

    started = time.process_time()
    record, _, _ = run_in_process(get_preset("point_mass"), "cp_drl", 1, epochs)
    return {
        "capability": torch.backends.cpu.get_cpu_capability(),
        "mkl": torch.backends.mkl.is_available(),
        "evaluations": [row["return"] for row in record.evaluations],
        "state_hashes": [row["state_hash"] for row in record.updates],
        "episode_returns_sum": sum(row["return"] for row in record.episodes),
        "cpu_s": round(time.process_time() - started, 1),
    }


def in_fresh_process(epochs: int, environ: dict[str, str]) -> dict[str, Any]:
    env = {key: value for key, value in os.environ.items() if key not in PINNED}
    program = f"import json, cpu_capability; print(json.dumps(cpu_capability.train({epochs})))"
    done = subprocess.run([sys.executable, "-c", program], env={**env, **environ}, capture_output=True, text=True,
                          cwd=os.path.dirname(os.path.abspath(__file__)), check=False)
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1] if done.stderr.strip() else f"exit {done.returncode}"}
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=2)
    args = parser.parse_args()
    runs: dict[str, Any] = {}
    for name, environ in SETTINGS.items():
        runs[name] = {"environment": environ, **in_fresh_process(args.epochs, environ)}
        print(f"{name}: {json.dumps({k: v for k, v in runs[name].items() if k != 'state_hashes'})}", flush=True)
    native = runs["native"]
    same = {name: run.get("evaluations") == native.get("evaluations")
            and run.get("state_hashes") == native.get("state_hashes") for name, run in runs.items()}
    path = write("cpu_capability.json", {"machine": machine(), "epochs": args.epochs, "runs": runs,
                                         "equal_to_native": same})
    print(f"equal to the native run: {same}; written to {path}")


if __name__ == "__main__":
    main()
