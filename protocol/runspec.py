"""A run's resolved configuration, as the teacher records it and hands it to the run's worker.

It travels in Welcome.config as a flat map of primitives: `curriculum.<switch>` for the curriculum's
named switches, `ppo.<field>` and `preset.<field>` for learner and protocol overrides (tiny budgets in
tests, the paper's values by default).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from protocol.keys import check_name
from protocol.presets import PPOSettings, Preset, get_preset

Primitive = str | int | float | bool
PRESET_OVERRIDABLE = {"eval_every", "eval_episodes", "eval_deterministic"}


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
    overrides: dict[str, Primitive] = field(default_factory=dict)  # Preset fields in PRESET_OVERRIDABLE

    def __post_init__(self) -> None:
        check_name(self.run_id, "run_id")
        get_preset(self.preset)
        for name, value in (("seed", self.seed), ("epochs", self.epochs), ("window", self.window)):
            if type(value) is not int or value < (0 if name == "seed" else 1):
                raise ValueError(f"run {self.run_id}: {name} must be a {'non-negative' if name == 'seed' else 'positive'} int, not {value!r}")
        ppo_fields = {f.name for f in fields(PPOSettings)} - {"trunk"}
        for key in self.ppo:
            if key not in ppo_fields:
                raise ValueError(f"run {self.run_id}: ppo.{key} is not a PPO setting; known: {sorted(ppo_fields)}")
        for key in self.overrides:
            if key not in PRESET_OVERRIDABLE:
                raise ValueError(f"run {self.run_id}: preset.{key} cannot be overridden; allowed: {sorted(PRESET_OVERRIDABLE)}")

    def resolved_preset(self) -> Preset:
        """The preset with this run's learner and protocol overrides; an epoch is one PPO rollout."""
        base = get_preset(self.preset)
        ppo = replace(base.ppo, **self.ppo)
        return replace(base, ppo=ppo, epoch_steps=ppo.n_steps, **self.overrides)

    def to_config(self) -> dict[str, Primitive]:
        flat: dict[str, Primitive] = {
            k: v for k, v in asdict(self).items() if k not in ("curriculum", "ppo", "overrides")
        }
        for group in ("curriculum", "ppo", "overrides"):
            prefix = "preset" if group == "overrides" else group
            flat.update({f"{prefix}.{k}": v for k, v in getattr(self, group).items()})
        return flat

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> "RunSpec":
        """Inverse of to_config; a missing or unknown key is an error naming it."""
        groups: dict[str, dict[str, Primitive]] = {"curriculum": {}, "ppo": {}, "overrides": {}}
        top: dict[str, Any] = {}
        for key, value in config.items():
            prefix, _, name = key.partition(".")
            if name and prefix in ("curriculum", "ppo", "preset"):
                groups["overrides" if prefix == "preset" else prefix][name] = value
            elif not name and key in {"run_id", "preset", "method", "seed", "epochs", "window"}:
                top[key] = value
            else:
                raise ValueError(f"run config: unknown key {key!r}")
        missing = {"run_id", "preset", "method", "seed", "epochs"} - set(top)
        if missing:
            raise ValueError(f"run config: missing {sorted(missing)}")
        return cls(**top, **groups)
