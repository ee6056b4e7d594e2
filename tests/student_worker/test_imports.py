"""A learner of one's own needs neither torch nor SB3: the client adapter and the learner-less scripted
student load neither (each costs seconds of CPU at every process start)."""
import subprocess
import sys

import pytest

HEAVY = "{'torch', 'stable_baselines3'}"


@pytest.mark.parametrize("module", ["student_worker.client", "student_worker.scripted"])
def test_the_module_loads_neither_torch_nor_sb3(module):
    program = f"import sys, {module}; print(sorted({HEAVY} & set(sys.modules)))"
    loaded = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, check=True).stdout
    assert loaded.strip() == "[]", f"{module} loads {loaded.strip()}"
