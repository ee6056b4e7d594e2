"""A finished run's small record (kilobytes): what results/ keeps and reports are made from.

Checkpoints, episode logs and TensorBoard files stay in the run directory and are never committed;
the record keeps the config with its hash, the metrics per update, the evaluations, and the curriculum
trace (gzipped), who served the run (workers.csv), plus the wall time and the commit that produced it.
"""
from __future__ import annotations

import csv
import gzip
import json
import platform
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

RECORD = "record.json"


def has_record(results: Path, run_id: str) -> bool:
    return (results / run_id / RECORD).exists()


def current_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True,
                             cwd=Path(__file__).resolve().parent)
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def cpu_model(cpuinfo: Path = Path("/proc/cpuinfo")) -> str:
    """The CPU's model name (Linux's /proc/cpuinfo; else what `platform` says, possibly only the
    architecture). platform.processor() is empty on Linux, so the records said nothing of the CPU."""
    try:
        for line in cpuinfo.read_text().splitlines():
            key, _, value = line.partition(":")
            if key.strip() == "model name" and value.strip():
                return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> dict[str, str]:
    """Where a record was made. Runs are bit for bit on one machine only: another CPU model, or torch's
    kernels for another instruction set (its CPU capability, e.g. AVX2 or AVX512), change the numbers."""
    import torch

    return {"node": platform.node(), "cpu": cpu_model(),
            "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(), "torch": torch.__version__,
            "python": platform.python_version()}


def _moves(workers: Path) -> int:
    """How many times the run passed to another worker (workers.csv, the teacher's join log)."""
    if not workers.exists():
        return 0
    with open(workers, newline="") as f:
        return sum(row["moved"] == "True" for row in csv.DictReader(f))


def export_record(run_dir: Path, results: Path, wall_time_s: float, launches: int | None = None) -> Path:
    """Copy the small files of a finished run into results/<run_id>/ and write record.json last
    (its presence marks the record complete, so an interrupted export is redone). `launches`: how many
    timers the wall time adds up (launches of a job stopped and resumed, or a leased run's teachers), where known."""
    target = results / run_dir.name
    target.mkdir(parents=True, exist_ok=True)
    for name in ("config.json", "metrics.csv", "evaluations.csv", "workers.csv"):
        if (run_dir / name).exists():  # a curriculum that never reports writes no metrics.csv
            shutil.copyfile(run_dir / name, target / name)
    for name in ("trace.csv", "particles.csv"):
        if (run_dir / name).exists():
            with open(run_dir / name, "rb") as source, gzip.GzipFile(target / f"{name}.gz", "wb", mtime=0) as sink:
                shutil.copyfileobj(source, sink)
    record: dict[str, Any] = {
        "run_id": run_dir.name,
        "wall_time_s": round(wall_time_s, 1),
        **({"launches": launches} if launches is not None else {}),
        "finished_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "commit": current_commit(),
        "moves": _moves(run_dir / "workers.csv"),
        "machine": machine(),
    }
    (target / RECORD).write_text(json.dumps(record, indent=2))
    return target
