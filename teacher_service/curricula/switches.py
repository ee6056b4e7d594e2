"""Each curriculum's named switches (a job's `[curriculum.<method>]` table), typed and checked.

Light on purpose (dataclasses and the presets, no torch): a job's switches are checked when it is
loaded, before any process starts. A switch left out keeps the preset's value (the project-default
table of ALGORITHM.md); a wrong one is refused with a message naming `curriculum.<method>.<key>`.
"""
from __future__ import annotations

import difflib
import math
from collections.abc import Iterator, Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Any, Literal, Self, get_args, get_origin, get_type_hints

from protocol.presets import (
    PRESETS,
    CPDRLSettings,
    CurrotSettings,
    Preset,
)

COMPONENTS = ("state", "action", "transition", "reward")  # of causal misalignment, one weight each
TYPE_NAMES = {int: "an int", float: "a number", bool: "true or false"}
MAX_ACL_BINS = 1000  # per dimension: 10^6 arms in 2-d, 8 MB of weights
MAX_VDS_REPLAY = 2_000_000  # transitions: 128 MB of float32 on Point Mass (16 numbers each)
MAX_VDS_SAMPLES = 100_000  # candidates per update: 256 MB per hidden layer of activations at 5 x 128
# What CURROT (and CP-DRL) may rank by, protocol.episode.RETURN_KINDS: "success" is 1.0 for an episode that
# succeeded, else 0.0 (Sparse Goal Reaching's delta applies to it); the other methods know the first two only.
ReturnKind = Literal["discounted", "undiscounted", "success"]


@dataclass(frozen=True)
class Switches:
    """No switches: `random` and `default` (and the test-only `sequence`)."""

    @classmethod
    def defaults(cls, preset: Preset) -> dict[str, Any]:
        """Every switch at the preset's value."""
        return {}

    @classmethod
    def resolve(cls, preset: Preset, options: Mapping[str, Any], where: str) -> Self:
        """The preset's values with `options` on top, each checked; `where` prefixes a refused key."""
        kinds = get_type_hints(cls)
        for key in options:
            if key not in kinds:
                raise ValueError(f"{where}.{key} is not a switch{_did_you_mean(key, kinds)}; {_listing(kinds)}")
        switches = cls(**{**cls.defaults(preset),
                          **{k: _checked(f"{where}.{k}", v, kinds[k]) for k, v in options.items()}})
        refused = next(switches.out_of_range(), None)
        if refused is not None:
            raise ValueError(f"{where}.{refused[0]} {refused[1]}")
        return switches

    def out_of_range(self) -> Iterator[tuple[str, str]]:
        """(switch, why) for each value its type admits but the method does not."""
        return iter(())


@dataclass(frozen=True)
class CurrotSwitches(Switches):
    """CURROT (ALGORITHM.md section 1): the fields of protocol.presets.CurrotSettings."""

    n_particles: int
    """Particles of the context distribution."""
    n_update: int
    """Episodes per teacher update (N_upd); below n_particles."""
    delta: float
    """Performance threshold on the return CURROT ranks by (R, or R + CM)."""
    epsilon: float
    """Squared per-particle displacement budget per update."""
    wait_until_threshold: bool
    """Keep the initial distribution until the particles' predicted performance reaches delta."""
    return_kind: ReturnKind
    """Which return of an episode CURROT ranks by; "success": 1.0 if it succeeded, else 0.0."""
    delta_schedule: Literal["constant", "linear"]
    """delta over the run: constant (the reference code), or linear from delta to delta_final (the paper's
    "decreases over time"; it gives no schedule, this one is the project's)."""
    delta_final: float
    """With the linear schedule: the threshold reached after delta_decay_updates updates, then kept."""
    delta_decay_updates: int
    """With the linear schedule: updates over which delta falls to delta_final."""

    @classmethod
    def defaults(cls, preset: Preset) -> dict[str, Any]:
        return asdict(preset.currot)

    def out_of_range(self) -> Iterator[tuple[str, str]]:
        if self.n_particles < 2:
            yield "n_particles", f"must be at least 2, not {self.n_particles}"
        if not 1 <= self.n_update < self.n_particles:
            yield "n_update", f"must be at least 1 and below n_particles ({self.n_particles}), not {self.n_update}"
        if not math.isfinite(self.delta):
            yield "delta", f"must be finite, not {self.delta}"
        if not (math.isfinite(self.epsilon) and self.epsilon > 0):
            yield "epsilon", f"must be finite and above 0, not {self.epsilon}"
        if self.delta_schedule == "linear" and not (math.isfinite(self.delta_final) and self.delta_final <= self.delta):
            yield "delta_final", f"must be finite and at most delta ({self.delta}), not {self.delta_final}"
        if self.delta_decay_updates < 1:
            yield "delta_decay_updates", f"must be at least 1, not {self.delta_decay_updates}"

    def currot_settings(self) -> CurrotSettings:
        return CurrotSettings(**{f.name: getattr(self, f.name) for f in fields(CurrotSettings)})


@dataclass(frozen=True)
class CPDRLSwitches(CurrotSwitches):
    """CP-DRL (ALGORITHM.md section 2): CURROT's switches, the fields of protocol.presets.CPDRLSettings,
    and one `weight_<component>` per component of CM in place of its weights table."""

    weight_state: float
    """w_state: weight of the state beta-VAEs' disagreement in CM."""
    weight_action: float
    """w_action: the action beta-VAEs'."""
    weight_transition: float
    """w_transition: the transition models'."""
    weight_reward: float
    """w_reward: the reward models'."""
    combination: Literal["multiplicative", "divisive"]
    """CM = sum w_i * D_i (the paper), or sum w_i / D_i (the BipedalWalker code)."""
    ensemble_size: int
    """Models per ensemble (K)."""
    learning_rate: float
    """Adam's step size, every ensemble."""
    beta: float
    """Weight of the beta-VAEs' KL term."""
    vae_loss: Literal["paper", "reference"]
    """Per-sample sums with beta (the paper), or the reference's MSE mean + KL summed over the batch."""
    vae_prediction: Literal["sample", "mean"]
    """What a beta-VAE predicts: decoder(mu + sigma * noise), or decoder(mu)."""
    alignment: Literal["paper", "reference"]
    """(s_t, a_t) -> s_{t+1}, r_t (the paper), or the reference code's off-by-one inputs."""
    report_one_step_episodes: bool
    """Rank one-step episodes too (the reference never reports them)."""
    bonus_pairing: Literal["own", "shuffled", "batch_mean"]
    """Which bonus a context is ranked with: its own (the paper), or the controls'."""
    state_latent: int
    """Latent size of the state beta-VAEs."""
    action_latent: int
    """Latent size of the action beta-VAEs."""
    transition_hidden: int
    """Hidden width of the transition models."""
    reward_hidden: int
    """Hidden width of the reward models."""
    skip_zero_weights: bool
    """Neither score nor train the components of weight 0 (CM unchanged; their disagreements go unmeasured)."""

    @classmethod
    def defaults(cls, preset: Preset) -> dict[str, Any]:
        cp_drl = asdict(preset.cp_drl)
        weights = cp_drl.pop("weights")
        return {**super().defaults(preset), **cp_drl, **{f"weight_{c}": weights[c] for c in COMPONENTS}}

    def out_of_range(self) -> Iterator[tuple[str, str]]:
        yield from super().out_of_range()
        for c in COMPONENTS:
            weight = getattr(self, f"weight_{c}")
            if not (math.isfinite(weight) and weight >= 0):
                yield f"weight_{c}", f"must be finite and at least 0, not {weight}"
        if not (math.isfinite(self.learning_rate) and self.learning_rate > 0):
            yield "learning_rate", f"must be finite and above 0, not {self.learning_rate}"
        if not (math.isfinite(self.beta) and self.beta >= 0):
            yield "beta", f"must be finite and at least 0, not {self.beta}"
        for key in ("ensemble_size", "state_latent", "action_latent", "transition_hidden", "reward_hidden"):
            if getattr(self, key) < 1:
                yield key, f"must be at least 1, not {getattr(self, key)}"

    def cp_drl_settings(self) -> CPDRLSettings:
        weights = {c: getattr(self, f"weight_{c}") for c in COMPONENTS}
        return CPDRLSettings(weights, **{f.name: getattr(self, f.name) for f in fields(CPDRLSettings)
                                         if f.name != "weights"})


@dataclass(frozen=True)
class PresetMethodSwitches(Switches):
    """Switches of a method whose settings live on the preset (`Preset.<attribute>`, e.g. POINT_MASS.acl):
    they default to those settings, and a preset without them refuses the method by name. Each switch is
    a field of the settings; settings fields that are not switches (SPRL's vectors) stay the preset's.

    A subclass names its preset field and its label: `class ACLSwitches(PresetMethodSwitches,
    attribute="acl", label="ACL")`."""

    def __init_subclass__(cls, attribute: str = "", label: str = "", **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.attribute, cls.label = attribute, label

    @classmethod
    def defaults(cls, preset: Preset) -> dict[str, Any]:
        settings = getattr(preset, cls.attribute)
        if settings is None:
            having = ", ".join(p.name for p in PRESETS.values() if getattr(p, cls.attribute) is not None)
            raise ValueError(f"curriculum {cls.attribute!r} is not offered on preset {preset.name!r}: it has no "
                             f"{cls.label} settings (Preset.{cls.attribute}); presets with them: {having}")
        return {f.name: getattr(settings, f.name) for f in fields(cls)}

    def settings(self, preset: Preset) -> Any:
        """The preset's settings of this method with these switches on top."""
        return replace(getattr(preset, self.attribute), **{f.name: getattr(self, f.name) for f in fields(self)})


@dataclass(frozen=True)
class ACLSwitches(PresetMethodSwitches, attribute="acl", label="ACL"):
    """ACL (docs/ALGORITHM_BASELINES.md): the fields of protocol.presets.ACLSettings. A preset without
    them refuses the method by name."""

    bins: int
    """Bins per context dimension: bins ** d arms (Point Mass: 50 x 50 = 2,500)."""
    eta: float
    """Exp3.S step size."""
    eps: float
    """Share of uniform exploration in the sampling probabilities."""
    norm_hist_len: int
    """Rewards the "window" normalisation takes its min and max over (exp3s.py never reads it)."""
    normalisation: Literal["history", "window"]
    """Progress scaled to [-1, 1] by the min and max of every reward so far (exp3s.py), or of the last
    norm_hist_len."""
    return_kind: Literal["discounted", "undiscounted"]
    """The return R of an arm's progress |R - the arm's last R|."""

    report_every: int
    """Episodes between metric reports (a metrics row, a state hash and a checkpoint each); the method
    itself learns at every episode. Default 40, CURROT's n_update, so the rows line up."""

    def out_of_range(self) -> Iterator[tuple[str, str]]:
        if self.report_every < 1:
            yield "report_every", f"must be at least 1, not {self.report_every}"
        if not 1 <= self.bins <= MAX_ACL_BINS:
            yield "bins", f"must be at least 1 and at most {MAX_ACL_BINS}, not {self.bins}"
        if not (math.isfinite(self.eta) and self.eta > 0):
            yield "eta", f"must be finite and above 0, not {self.eta}"
        if not 0 <= self.eps <= 1:
            yield "eps", f"must be between 0 and 1, not {self.eps}"
        if self.norm_hist_len < 1:
            yield "norm_hist_len", f"must be at least 1, not {self.norm_hist_len}"



@dataclass(frozen=True)
class ALPGMMSwitches(PresetMethodSwitches, attribute="alp_gmm", label="ALP-GMM"):
    """ALP-GMM (docs/ALGORITHM_BASELINES.md): the fields of protocol.presets.ALPGMMSettings. A preset
    without them refuses the method by name."""

    fit_rate: int
    """Episodes between GMM fits; a fit takes the last fit_rate episodes; the first fit_rate tasks are uniform."""
    random_task_ratio: float
    """Share of uniform tasks once a GMM is fitted."""
    max_size: int
    """Earlier tasks the ALP's nearest-neighbour store keeps at each flush of its buffer."""
    buffer_size: int
    """Tasks that gather in the ALP's buffer before they join the store."""
    min_components: int
    """Fewest Gaussians a fit tries."""
    max_components: int
    """Most Gaussians a fit tries."""
    criterion: Literal["aic", "bic"]
    """Which of the candidate GMMs is kept: the lowest AIC (the reference) or BIC."""
    em_inits: int
    """EM restarts per candidate GMM."""
    return_kind: Literal["discounted", "undiscounted"]
    """The return R of ALP = |R - R of the nearest earlier task|."""

    def out_of_range(self) -> Iterator[tuple[str, str]]:
        if not 0 <= self.random_task_ratio <= 1:
            yield "random_task_ratio", f"must be between 0 and 1, not {self.random_task_ratio}"
        for key in ("max_size", "buffer_size", "min_components", "em_inits"):
            if getattr(self, key) < 1:
                yield key, f"must be at least 1, not {getattr(self, key)}"
        if self.max_components < self.min_components:
            yield "max_components", (f"must be at least min_components ({self.min_components}), "
                                     f"not {self.max_components}")
        if self.fit_rate < self.max_components:  # a GMM of k components is fitted to at least k points
            yield "fit_rate", f"must be at least max_components ({self.max_components}), not {self.fit_rate}"



@dataclass(frozen=True)
class GoalGANSwitches(PresetMethodSwitches, attribute="goal_gan", label="GoalGAN"):
    """GoalGAN (docs/ALGORITHM_BASELINES.md): the fields of protocol.presets.GoalGANSettings. A preset
    without them refuses the method by name."""

    noise_level: float
    """Std of the noise on new goals and on replayed old ones, per unit of the context extent."""
    fit_rate: int
    """Labelled goals per fit (a fit trains the GAN if any of them is of intermediate difficulty)."""
    p_old: float
    """Probability of replaying an old goal from the success buffer."""
    n_rollouts: int
    """Rollouts per new goal; their mean success labels the goal."""
    goid_lb: float
    """Lowest mean success of a goal of intermediate difficulty."""
    goid_ub: float
    """Highest mean success of a goal of intermediate difficulty; above it a goal joins the success buffer."""
    success_distance: float
    """Buffered goals lie more than this times the norm of the extent apart."""
    pretrain_samples: int
    """Uniform goals the GAN is pretrained on (0: none)."""
    pretrain_iters: int
    """GAN iterations of the pretraining."""
    gan_iters: int
    """GAN iterations per fit."""
    batch_size: int
    """Real goals per GAN iteration, and as many generated ones."""
    learning_rate: float
    """RMSprop's step size, generator and discriminator."""

    def out_of_range(self) -> Iterator[tuple[str, str]]:
        if not (math.isfinite(self.noise_level) and self.noise_level >= 0):
            yield "noise_level", f"must be finite and at least 0, not {self.noise_level}"
        if not 0 <= self.p_old <= 1:
            yield "p_old", f"must be between 0 and 1, not {self.p_old}"
        if not 0 <= self.goid_lb <= 1:
            yield "goid_lb", f"must be between 0 and 1, not {self.goid_lb}"
        if not self.goid_lb <= self.goid_ub <= 1:
            yield "goid_ub", f"must be at least goid_lb ({self.goid_lb}) and at most 1, not {self.goid_ub}"
        if not (math.isfinite(self.success_distance) and self.success_distance >= 0):
            yield "success_distance", f"must be finite and at least 0, not {self.success_distance}"
        for key in ("fit_rate", "n_rollouts", "pretrain_iters", "gan_iters", "batch_size"):
            if getattr(self, key) < 1:
                yield key, f"must be at least 1, not {getattr(self, key)}"
        if self.pretrain_samples < 0:
            yield "pretrain_samples", f"must be at least 0, not {self.pretrain_samples}"
        if not (math.isfinite(self.learning_rate) and self.learning_rate > 0):
            yield "learning_rate", f"must be finite and above 0, not {self.learning_rate}"



@dataclass(frozen=True)
class PLRSwitches(PresetMethodSwitches, attribute="plr", label="PLR"):
    """PLR (docs/ALGORITHM_BASELINES.md): the fields of protocol.presets.PLRSettings. A preset without
    them refuses the method by name."""

    replay_rate: float
    """Probability of replaying a buffered level (once the buffer holds one); else a new uniform level."""
    buffer_size: int
    """Levels the buffer keeps; when full, a new level replaces the lowest-scoring one if it scores higher."""
    beta: float
    """Temperature of the rank prioritisation, P(level) ~ (1 / rank) ** (1 / beta)."""
    rho: float
    """Share of the staleness distribution in the replay distribution."""

    report_every: int
    """Episodes between metric reports (a metrics row, a state hash and a checkpoint each); the method
    itself learns at every episode. Default 40, CURROT's n_update, so the rows line up."""

    def out_of_range(self) -> Iterator[tuple[str, str]]:
        if self.report_every < 1:
            yield "report_every", f"must be at least 1, not {self.report_every}"
        if not 0 <= self.replay_rate <= 1:
            yield "replay_rate", f"must be between 0 and 1, not {self.replay_rate}"
        if self.buffer_size < 1:
            yield "buffer_size", f"must be at least 1, not {self.buffer_size}"
        if not (math.isfinite(self.beta) and self.beta > 0):
            yield "beta", f"must be finite and above 0, not {self.beta}"
        if not 0 <= self.rho <= 1:
            yield "rho", f"must be between 0 and 1, not {self.rho}"



@dataclass(frozen=True)
class SPRLSwitches(PresetMethodSwitches, attribute="sprl", label="SPRL"):
    """SPRL (docs/ALGORITHM_BASELINES.md): the scalar fields of protocol.presets.SPRLSettings; its vectors
    (initial mean and std, std lower bound) stay the preset's. A preset without them refuses the method by
    name."""

    delta: float
    """Performance threshold on the importance-weighted expected return of a batch."""
    kl_epsilon: float
    """Bound on KL(old || new) of one distribution update."""
    kl_threshold: float
    """The std lower bound holds while the estimated KL to the target exceeds this."""
    episodes_per_update: int
    """Episodes of one batch: a distribution update after every this many."""
    kl_samples: int
    """Samples of each Monte-Carlo estimate of the KL to the target."""
    return_kind: Literal["discounted", "undiscounted"]
    """Which return of an episode the batch carries."""

    def out_of_range(self) -> Iterator[tuple[str, str]]:
        if not math.isfinite(self.delta):
            yield "delta", f"must be finite, not {self.delta}"
        if not (math.isfinite(self.kl_epsilon) and self.kl_epsilon > 0):
            yield "kl_epsilon", f"must be finite and above 0, not {self.kl_epsilon}"
        if not self.kl_threshold >= 0:  # inf: never exceeded, so the std lower bound never holds
            yield "kl_threshold", f"must be at least 0, not {self.kl_threshold}"
        for key in ("episodes_per_update", "kl_samples"):
            if getattr(self, key) < 1:
                yield key, f"must be at least 1, not {getattr(self, key)}"



@dataclass(frozen=True)
class VDSSwitches(PresetMethodSwitches, attribute="vds", label="VDS"):
    """VDS (docs/ALGORITHM_BASELINES.md): the scalar fields of protocol.presets.VDSSettings; the Q-functions'
    layers and the probe state stay the preset's. A preset without them refuses the method by name."""

    n_q: int
    """Q-functions in the ensemble; at least 2 (the disagreement is their std)."""
    learning_rate: float
    """Adam's step size, the whole ensemble."""
    n_epochs: int
    """Epochs of Q training per update."""
    batches_per_epoch: int
    """Batches per epoch; each Q-function gets its own batch of replay size // batches_per_epoch + 1."""
    replay_size: int
    """Transitions the replay buffer keeps (the last ones)."""
    steps_per_update: int
    """Env steps between updates: one is due at the first episode end at or past each multiple."""
    n_samples: int
    """Candidate contexts, uniform in the bounds, scored at each update; the contexts are drawn from them."""
    bootstrap_timeouts: bool
    """Bootstrap the Q target at a time-limit end (False, the reference: every episode's last step is terminal)."""

    def out_of_range(self) -> Iterator[tuple[str, str]]:
        if self.n_q < 2:
            yield "n_q", f"must be at least 2, not {self.n_q}"
        if not (math.isfinite(self.learning_rate) and self.learning_rate > 0):
            yield "learning_rate", f"must be finite and above 0, not {self.learning_rate}"
        for key in ("n_epochs", "batches_per_epoch", "steps_per_update"):
            if getattr(self, key) < 1:
                yield key, f"must be at least 1, not {getattr(self, key)}"
        if not 1 <= self.replay_size <= MAX_VDS_REPLAY:
            yield "replay_size", f"must be at least 1 and at most {MAX_VDS_REPLAY}, not {self.replay_size}"
        if not 1 <= self.n_samples <= MAX_VDS_SAMPLES:
            yield "n_samples", f"must be at least 1 and at most {MAX_VDS_SAMPLES}, not {self.n_samples}"



def _checked(key: str, value: Any, kind: Any) -> Any:
    """`value` as a switch of type `kind`: an int is a fine float, a bool is no int, a choice is named."""
    if get_origin(kind) is Literal:
        if value in get_args(kind):
            return value
        raise ValueError(f"{key} must be one of {', '.join(map(repr, get_args(kind)))}, not {value!r}")
    if kind is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, kind) and not (kind is int and isinstance(value, bool)):
        return value
    raise ValueError(f"{key} must be {TYPE_NAMES[kind]}, not {value!r} ({type(value).__name__})")


def _did_you_mean(key: str, names: Mapping[str, Any]) -> str:
    close = difflib.get_close_matches(key, names, n=1)
    return f" (did you mean {close[0]}?)" if close else ""


def _listing(names: Mapping[str, Any]) -> str:
    return f"the switches are: {', '.join(sorted(names))}" if names else "this curriculum has no switches"
