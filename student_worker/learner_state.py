"""A learner's state as parameters only: what a learner checkpoint holds, and what may cross the network.

SB3's own zip pickles the model's attributes (spaces, schedules, the policy class), so loading one runs
whatever a crafted file asks. A cpdrl learner checkpoint is `torch.save` of tensors, numbers and strings
only, read back with `weights_only=True`, which constructs no object the file names: the learner's
modules and optimizers (SB3's `get_parameters`), its other tensors (SAC's `log_ent_coef`) and its step
counters, loaded into a learner built afresh from the run's preset. An off-policy learner's replay
buffer is not in it: it stays on its host (student_worker.replay_state).
"""
from __future__ import annotations

import io
from typing import Any

import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.save_util import recursive_getattr

FORMAT = "cpdrl-learner-1"
COUNTERS = ("num_timesteps", "_n_updates", "_episode_num")  # what SB3's learn() goes on counting from


class CheckpointRefused(ValueError):
    """A learner checkpoint that is not a parameters-only one of this learner: nothing of it was loaded."""


def learner_bytes(model: BaseAlgorithm, epoch: int) -> bytes:
    """The learner after `epoch` epochs, as bytes that `load_learner_bytes` reads back."""
    _, variables = model._get_torch_save_params()
    state = {
        "format": FORMAT,
        "algorithm": type(model).__name__,
        "epoch": int(epoch),
        "parameters": model.get_parameters(),
        "variables": {name: recursive_getattr(model, name).detach().clone() for name in variables},
        "counters": {name: int(getattr(model, name)) for name in COUNTERS},
    }
    buffer = io.BytesIO()
    torch.save(state, buffer)
    return buffer.getvalue()


def load_learner_bytes(data: bytes, model: BaseAlgorithm) -> int:
    """Put `model` (built from the run's preset) in the checkpoint's state; returns its epoch. Raises
    CheckpointRefused, before changing the model, for anything but a checkpoint of this learner."""
    try:
        state: Any = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001  (an UnpicklingError for a forbidden object, or a torn file)
        raise CheckpointRefused(f"not a parameters-only learner checkpoint ({type(error).__name__}: "
                                f"{str(error)[:200]})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise CheckpointRefused(f"not a {FORMAT} learner checkpoint")
    if state.get("algorithm") != type(model).__name__:
        raise CheckpointRefused(f"a checkpoint of a {state.get('algorithm')} learner, this run's is "
                                f"{type(model).__name__}")
    modules, variables = model._get_torch_save_params()
    if set(state["parameters"]) != set(modules) or set(state["variables"]) != set(variables):
        raise CheckpointRefused(f"its parts {sorted(state['parameters'])} + {sorted(state['variables'])} are not "
                                f"this learner's {sorted(modules)} + {sorted(variables)}")
    _check_shapes(model, state["parameters"], state["variables"])
    model.set_parameters(state["parameters"], exact_match=True, device="cpu")
    for name, tensor in state["variables"].items():
        with torch.no_grad():
            recursive_getattr(model, name).copy_(tensor)  # in place: its optimizer holds this very tensor
    for name in COUNTERS:
        setattr(model, name, int(state["counters"][name]))
    return int(state["epoch"])


def _check_shapes(model: BaseAlgorithm, parameters: dict[str, Any], variables: dict[str, Any]) -> None:
    """Every module tensor and variable of the checkpoint has this learner's name and shape (a learner of
    another network size is refused here, before anything is loaded; optimizers follow their modules)."""
    for name, saved in [*parameters.items(), *((name, {"": v}) for name, v in variables.items())]:
        target = recursive_getattr(model, name)
        if isinstance(target, torch.optim.Optimizer):
            continue
        own = {"": target} if isinstance(target, torch.Tensor) else target.state_dict()
        shapes = {key: tuple(value.shape) for key, value in own.items()}
        theirs = {key: tuple(value.shape) if isinstance(value, torch.Tensor) else None for key, value in saved.items()}
        if shapes != theirs:
            wrong = sorted(set(shapes.items()) ^ set(theirs.items()))[:3]
            raise CheckpointRefused(f"its {name} does not fit this learner: {wrong}")
