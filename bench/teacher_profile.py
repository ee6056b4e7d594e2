"""Where a busy teacher's time goes: py-spy on the one teacher of a bench/intake.py configuration.

    python bench/teacher_profile.py     # writes bench/results/teacher_profile.json (about a minute; needs py-spy)

Runs `bench/intake.py --methods cp_drl --runs 16 --teachers 1 --seconds 30 --warmup 5` (override with
--method, --runs), attaches `py-spy record -r 100 -d 20 -f raw` to its teacher process once its students
are answering, and sums the samples by function, inclusive: the share of all samples in which a function
of the project (teacher_service, protocol, cpdrl) is on the stack, and the innermost frames' shares.
Shares of one 20 s sample of one process: indicative, not timings.
"""
from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from teacher_cost import machine, write

BENCH = Path(__file__).resolve().parent
PROJECT = ("teacher_service/", "protocol/", "cpdrl/")


def frame_name(frame: str) -> tuple[str, str]:
    """(function and file, path) of one py-spy raw frame `function (path:line)`."""
    name, _, where = frame.partition(" (")
    path = where.rsplit(":", 1)[0]
    return f"{name} {Path(path).name}", path


def shares(raw: Path) -> dict[str, object]:
    total, inclusive, innermost = 0, Counter(), Counter()
    for line in raw.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        frames = [frame_name(f) for f in stack.split(";")]
        total += int(count)
        for name in {name for name, path in frames if any(part in path for part in PROJECT)}:
            inclusive[name] += int(count)
        innermost[frames[-1][0]] += int(count)
    return {"samples": total,
            "inclusive": {k: round(v / total, 4) for k, v in inclusive.most_common(40)},
            "innermost": {k: round(v / total, 4) for k, v in innermost.most_common(15)}}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--method", default="cp_drl")
    parser.add_argument("--runs", default="16")
    args = parser.parse_args()
    spy = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    if not Path(spy).exists():
        raise SystemExit("teacher_profile: needs py-spy (pip install py-spy)")
    with tempfile.TemporaryDirectory() as tmp:
        intake = subprocess.Popen(
            [sys.executable, str(BENCH / "intake.py"), "--methods", args.method, "--runs", args.runs, "--teachers",
             "1", "--seconds", "30", "--warmup", "5", "--out", f"{tmp}/intake.json"],
            stdout=open(f"{tmp}/intake.log", "w"), stderr=subprocess.STDOUT)
        try:
            pid = ""
            for _ in range(120):
                found = subprocess.run(["pgrep", "-f", "m cpdrl.* teacher "], capture_output=True, text=True)
                pid = found.stdout.split()[0] if found.stdout.split() else ""
                if pid:
                    break
                time.sleep(0.5)
            if not pid:
                raise SystemExit("teacher_profile: the intake bench started no teacher")
            time.sleep(12)  # its start-up, the students joining, the warm-up
            raw = Path(tmp) / "teacher.raw"
            subprocess.run([spy, "record", "-p", pid, "-r", "100", "-d", "20", "-f", "raw", "--nonblocking",
                            "-o", str(raw)], check=True, capture_output=True)
        finally:
            intake.wait(timeout=300)
        rate = json.loads(Path(f"{tmp}/intake.json").read_text())["configurations"][0].get("episodes_per_s")
        result = {"machine": machine(), "method": args.method, "runs": int(args.runs), "episodes_per_s": rate,
                  **shares(raw)}
    for name, share in list(result["inclusive"].items())[:25]:
        print(f"{share * 100:5.1f} % {name}")
    print("wrote", write("teacher_profile.json", result))


if __name__ == "__main__":
    main()
