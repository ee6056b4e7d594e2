"""A run's resolved configuration, as the teacher records it and hands it to the run's worker.

It travels in Welcome.config as a flat map of primitives: `curriculum.<switch>` for the curriculum's
named switches, `ppo.<field>` / `sac.<field>` and `preset.<field>` for learner and protocol overrides
(tiny budgets in tests, the paper's values by default).
"""
from __future__ import annotations

import hashlib
import json
import math
import types
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any, get_type_hints

from protocol.keys import check_name
from protocol.presets import PPOSettings, Preset, SACSettings, get_preset

Primitive = str | int | float | bool
# epoch_steps: SAC only (a PPO epoch is one rollout)
PRESET_OVERRIDABLE = {"eval_every", "eval_episodes", "eval_deterministic", "eval_at_end", "epoch_steps"}
GROUPS = ("curriculum", "ppo", "sac", "overrides")


@dataclass(frozen=True)
class RunSpec:
    run_id: str
    preset: str
    method: str
    seed: int
    epochs: int
    window: int = 2  # the credit window W
    curriculum: dict[str, Primitive] = field(default_factory=dict)
    ppo: dict[str, Primitive] = field(default_factory=dict)
    sac: dict[str, Primitive] = field(default_factory=dict)
    overrides: dict[str, Primitive] = field(default_factory=dict)  # Preset fields in PRESET_OVERRIDABLE

    def __post_init__(self) -> None:
        check_name(self.run_id, "run_id")
        get_preset(self.preset)
        for name, value in (("seed", self.seed), ("epochs", self.epochs), ("window", self.window)):
            if type(value) is not int or value < (0 if name == "seed" else 1):
                raise ValueError(f"run {self.run_id}: {name} must be a "
                                 f"{'non-negative' if name == 'seed' else 'positive'} int, not {value!r}")
        for group, settings in (("ppo", PPOSettings), ("sac", SACSettings)):
            known = {f.name for f in fields(settings)} - {"trunk", "hidden"}
            hints = get_type_hints(settings)
            for key, value in getattr(self, group).items():
                if key not in known:
                    raise ValueError(f"run {self.run_id}: {group}.{key} is not a setting; known: {sorted(known)}")
                _check_type(f"run {self.run_id}: {group}.{key}", value, hints[key])
        hints = get_type_hints(Preset)
        for key, value in self.overrides.items():
            if key not in PRESET_OVERRIDABLE:
                raise ValueError(f"run {self.run_id}: preset.{key} cannot be overridden; "
                                 f"allowed: {sorted(PRESET_OVERRIDABLE)}")
            _check_type(f"run {self.run_id}: preset.{key}", value, hints[key])
            if type(value) is int and value < 1:
                raise ValueError(f"run {self.run_id}: preset.{key} must be at least 1, not {value}")

    def resolved_preset(self) -> Preset:
        """The preset with this run's learner and protocol overrides; a PPO epoch is one rollout."""
        base = get_preset(self.preset)
        ppo, sac = replace(base.ppo, **self.ppo), replace(base.sac, **self.sac)
        overrides = dict(self.overrides)
        if base.learner == "ppo":
            if overrides.pop("epoch_steps", ppo.n_steps) != ppo.n_steps:
                raise ValueError(f"run {self.run_id}: a PPO epoch is one rollout; "
                                 "set ppo.n_steps, not preset.epoch_steps")
            overrides["epoch_steps"] = ppo.n_steps
        return replace(base, ppo=ppo, sac=sac, **overrides)

    def to_config(self) -> dict[str, Primitive]:
        flat: dict[str, Primitive] = {k: v for k, v in asdict(self).items() if k not in GROUPS}
        for group in GROUPS:
            prefix = "preset" if group == "overrides" else group
            flat.update({f"{prefix}.{k}": v for k, v in getattr(self, group).items()})
        return flat

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> RunSpec:
        """Inverse of to_config; a missing or unknown key is an error naming it."""
        groups: dict[str, dict[str, Primitive]] = {group: {} for group in GROUPS}
        top: dict[str, Any] = {}
        for key, value in config.items():
            prefix, _, name = key.partition(".")
            if name and prefix in ("curriculum", "ppo", "sac", "preset"):
                groups["overrides" if prefix == "preset" else prefix][name] = value
            elif not name and key in {"run_id", "preset", "method", "seed", "epochs", "window"}:
                top[key] = value
            else:
                raise ValueError(f"run config: unknown key {key!r}")
        missing = {"run_id", "preset", "method", "seed", "epochs"} - set(top)
        if missing:
            raise ValueError(f"run config: missing {sorted(missing)}")
        return cls(**top, **groups)


def config_hash(config: dict[str, Any]) -> str:
    """16 hex digits identifying a resolved run config; checkpoints on both sides carry it."""
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:16]



def _check_type(where: str, value: Any, hint: Any) -> None:
    """A setting from a job file or a Welcome: of its field's type (an int where a float is asked is fine,
    a bool never stands for a number), and a finite number."""
    kinds = hint.__args__ if isinstance(hint, types.UnionType) else (hint,)
    fits = {bool: type(value) is bool, int: type(value) is int, float: type(value) in (int, float),
            str: type(value) is str}
    if not any(fits.get(kind, False) for kind in kinds):
        names = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}
        raise ValueError(f"{where} must be {' or '.join(names.get(kind, str(kind)) for kind in kinds)}, not {value!r}")
    if type(value) is float and not math.isfinite(value):
        raise ValueError(f"{where} must be finite, not {value!r}")
