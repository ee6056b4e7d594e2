"""Environment presets: everything teacher and student must agree on for one environment.

A preset names the context space, the initial / target / evaluation samplers, and the curriculum and
learner settings of ALGORITHM.md 1.10 and 3.3. One registry, keyed by name (DESIGN.md rule 2).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from protocol.contexts import ContextSpace

Sampler = Callable[[int, np.random.Generator], np.ndarray]


@dataclass(frozen=True)
class CurrotSettings:
    """Main-branch sampling CURROT (ALGORITHM.md section 1)."""

    n_particles: int
    n_update: int  # episodes per teacher update (N_upd)
    delta: float  # performance threshold, applied to the return CURROT sees (R, or R + CM)
    epsilon: float  # squared per-particle displacement budget: each particle moves <= sqrt(epsilon)
    wait_until_threshold: bool
    return_kind: str  # "discounted" (Point Mass), "undiscounted" (BipedalWalker), "success" (Sparse Goal Reaching)
    # delta over the run (teacher_service/curricula/delta_schedule.py): "constant" (the reference code) or
    # "linear", from delta down to delta_final over delta_decay_updates updates (the paper's "decreases").
    delta_schedule: str = "constant"
    delta_final: float = 0.0
    delta_decay_updates: int = 100


@dataclass(frozen=True)
class CPDRLSettings:
    """Causal misalignment (ALGORITHM.md section 2); defaults are the project-default table's."""

    weights: dict[str, float]  # per component: state, action, transition, reward
    combination: str = "multiplicative"  # w * D (paper, PM code); "divisive": w / D (BW code)
    ensemble_size: int = 10
    learning_rate: float = 1e-3
    beta: float = 4.0  # beta-VAE weight of the KL term (paper); the reference code's is 1
    vae_loss: str = "paper"  # "paper": per-sample sums, beta applied; "reference": MSE mean + KL summed over batch
    vae_prediction: str = "sample"  # "sample": decoder(mu + sigma * noise); "mean": decoder(mu)
    alignment: str = "paper"  # "paper": (s_t, a_t) -> s_{t+1}, r_t; "reference": the off-by-one of 2.3
    report_one_step_episodes: bool = True  # the reference never reports Point Mass episodes of length 1
    # Which bonus a context is ranked with (a control of issue 4, not in the paper): "own" (the paper);
    # "shuffled", another episode's of the same update batch (the bonus's level without its link to
    # the context); "batch_mean", the batch's mean (CURROT with delta lowered by the running mean bonus).
    bonus_pairing: str = "own"
    state_latent: int = 32
    action_latent: int = 16
    transition_hidden: int = 32
    reward_hidden: int = 256
    # Components of weight 0 add nothing to CM: skip scoring and training them (CM, the other components
    # and the generator's stream unchanged; their disagreement metrics are nan). False: train all four.
    skip_zero_weights: bool = True


@dataclass(frozen=True)
class ACLSettings:
    """ACL (Graves et al. 2017): Exp3.S over a grid of bins, as currot's point_mass_2d_experiment.py
    runs it (docs/ALGORITHM_BASELINES.md, ACL); a preset without them refuses `acl`."""

    bins: int  # per context dimension: bins ** d arms, each its bin's centre plus uniform jitter in the bin
    eta: float  # Exp3.S step size (ACL_ETA)
    eps: float  # uniform exploration mixed into the sampling probabilities (ACL_EPS)
    norm_hist_len: int  # the experiment passes it, exp3s.py never reads it: used by normalisation "window" only
    normalisation: str  # "history": min/max of every reward so far (exp3s.py); "window": of the last norm_hist_len
    return_kind: str  # the R of |R - the arm's last R|: the ACLWrapper passes the discounted return
    report_every: int = 40  # episodes between metric reports (a version each): CURROT's n_update, rows line up


@dataclass(frozen=True)
class ALPGMMSettings:
    """ALP-GMM (Portelas et al. 2019) as currot's point_mass_2d_experiment.py runs it: its AG_* constants
    (PPO's row), the rest alp_gmm.py's defaults (docs/ALGORITHM_BASELINES.md, ALP-GMM); a preset without
    them refuses `alp_gmm`."""

    fit_rate: int  # episodes between GMM fits; each fit takes the last fit_rate; the first fit_rate uniform
    random_task_ratio: float  # share of uniform tasks once a GMM is fitted (AG_P_RAND)
    max_size: int  # the ALP's nearest-neighbour store keeps its last max_size at each flush (AG_MAX_SIZE)
    buffer_size: int = 500  # tasks that gather in the ALP's buffer before a flush into the store
    min_components: int = 2  # a fit tries min_components .. max_components Gaussians (potential_ks)
    max_components: int = 10
    criterion: str = "aic"  # the fit kept: lowest "aic" (gmm_fitness_fun) or "bic"
    em_inits: int = 1  # EM restarts per candidate GMM (nb_em_init)
    return_kind: str = "discounted"  # the R of ALP = |R - R of the nearest earlier task|: the wrapper's


@dataclass(frozen=True)
class GoalGANSettings:
    """GoalGAN (Florensa et al. 2018) as currot's point_mass_2d_experiment.py runs it: its GG_* constants
    (PPO's row), the GoalGAN call's arguments and the GAN's defaults of goal_gan/gan.py and generator.py
    (docs/ALGORITHM_BASELINES.md, GoalGAN); a preset without them refuses `goal_gan`."""

    noise_level: float  # std of the noise on new goals and on replayed old ones, per unit of extent (GG_NOISE_LEVEL)
    fit_rate: int  # labelled goals per fit (GG_FIT_RATE, the teacher's update_size)
    p_old: float  # probability of replaying an old goal from the success buffer (GG_P_OLD)
    n_rollouts: int = 2  # rollouts per new goal, whose mean success labels it
    goid_lb: float = 0.25  # a goal is positive (of intermediate difficulty) iff goid_lb <= mean success <= goid_ub
    goid_ub: float = 0.75
    success_distance: float = 0.01  # buffered goals lie more than this times ||ub - lb|| apart
    pretrain_samples: int = 1000  # uniform goals the GAN is pretrained on, all positive (0: no pretraining)
    pretrain_iters: int = 500  # GAN iterations of the pretraining (StateGAN.pretrain's outer_iters)
    gan_iters: int = 250  # GAN iterations per fit (GoalGAN.update's outer_iters)
    batch_size: int = 64  # real goals per iteration (and as many generated ones)
    learning_rate: float = 1e-3  # RMSprop's, generator and discriminator


@dataclass(frozen=True)
class PLRSettings:
    """PLR (Jiang et al. 2021, Prioritized Level Replay) as currot's point_mass_2d_experiment.py runs it:
    its PLR_* constants (docs/ALGORITHM_BASELINES.md, PLR); a preset without them refuses `plr`."""

    replay_rate: float  # probability of replaying a buffered level once the buffer has one (PLR_REPLAY_RATE)
    buffer_size: int  # levels kept; when full a new level replaces the lowest score if it scores higher
    beta: float  # temperature of the rank prioritisation: P ~ (1 / rank) ** (1 / beta) (PLR_BETA)
    rho: float  # share of the staleness distribution mixed into the replay distribution (PLR_RHO)
    report_every: int = 40  # episodes between metric reports (a version each): CURROT's n_update, rows line up


@dataclass(frozen=True)
class VDSSettings:
    """VDS (Zhang et al. 2020, Value Disagreement Sampling) as currot's point_mass_2d_experiment.py runs it:
    its VDS_* constants, STEPS_PER_ITER and state_provider, the rest vds.py's defaults; the discount is the
    preset's gamma (DISCOUNT_FACTOR) (docs/ALGORITHM_BASELINES.md, VDS); a preset without them refuses `vds`."""

    n_q: int  # Q-functions in the ensemble (VDS_NQ)
    learning_rate: float  # Adam's step size, the whole ensemble (VDS_LR)
    n_epochs: int  # epochs of Q training per update (VDS_EPOCHS)
    batches_per_epoch: int  # batches per epoch, each of size // batches_per_epoch + 1 per Q-function (VDS_BATCHES)
    replay_size: int  # transitions the replay buffer keeps, the last ones (5 * STEPS_PER_ITER)
    steps_per_update: int  # env steps between updates, due at the first episode end past each (STEPS_PER_ITER)
    n_samples: int = 1000  # candidate contexts, uniform in the bounds, scored at each update
    layers: tuple[int, ...] = (128, 128, 128)  # tanh hidden layers of each Q-function (net_arch)
    # The state the candidates are scored in, before the context: the experiment's state_provider, [0, 0, -3, 0]
    # (the goal's side, y = -3; the episodes start at [0, 0, 3, 0])
    probe_state: tuple[float, ...] = (0.0, 0.0, -3.0, 0.0)
    # False (the reference: SB3 1.3's done is true at the time limit, handle_timeout_termination=False) makes
    # every episode's last transition terminal for the Q targets; True bootstraps a time-limit end
    bootstrap_timeouts: bool = False


@dataclass(frozen=True)
class SPRLSettings:
    """SPRL (Klink et al.), self_paced_teacher_v2.py as currot's point_mass_2d_experiment.py runs it: a
    Gaussian context distribution moved by trust-constr (docs/ALGORITHM_BASELINES.md, SPRL); a preset
    without them (or without `log_target`) refuses `sprl`."""

    delta: float  # DELTA: the performance threshold (perf_lb) on the importance-weighted expected return
    kl_epsilon: float  # KL_EPS: bound on KL(old || new) of one update (max_kl)
    kl_threshold: float  # KL_THRESHOLD: the std lower bound holds while the KL to the target exceeds it
    episodes_per_update: int  # EP_PER_UPDATE: episodes of one batch (the wrapper's episodes_per_update)
    initial_mean: tuple[float, ...]  # INITIAL_MEAN
    initial_std: tuple[float, ...]  # INITIAL_VARIANCE = diag(initial_std ** 2)
    std_lower_bound: tuple[float, ...]  # STD_LOWER_BOUND, on the Cholesky factor's diagonal
    kl_samples: int = 1000  # samples of each Monte-Carlo KL estimate (the teacher's 1000)
    return_kind: str = "discounted"  # the R of the batch: the SelfPacedWrapper's (use_undiscounted_reward False)


@dataclass(frozen=True)
class PPOSettings:
    """SB3 PPO as in ALGORITHM.md 3.3, with the shared 3x128 tanh trunk of the reference's SB3 1.3."""

    n_steps: int = 4096
    batch_size: int = 128
    n_epochs: int = 10
    gamma: float = 0.95
    gae_lambda: float = 0.99
    learning_rate: float = 3e-4
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    trunk: tuple[int, ...] = (128, 128, 128)
    shared_trunk: bool = True  # False: SB3 2.x's separate actor and critic networks of the same sizes
    # False (the reference's SB3 1.3.0, whose PPO had no timeout handling: SB3 PR #658, Nov. 2021, came
    # later) shows the learner a time-limit end as a termination; True is SB3 2.x's bootstrap of the
    # value there. It moves the Point Mass scores by points (docs/RESULTS.md, the investigation).
    bootstrap_timeouts: bool = False


@dataclass(frozen=True)
class SACSettings:
    """SB3 SAC with the paper's table (ALGORITHM.md 4.3 and the project-default table): twin Q, no V
    network, one gradient step per 10 env steps instead of spinup's ceil(T/10) steps at episode end."""

    gamma: float = 0.99
    batch_size: int = 1000
    buffer_size: int = 2_000_000  # capped at the run's total env steps
    tau: float = 0.005  # polyak 0.995
    learning_starts: int = 10_000  # uniform-random actions first
    ent_coef: float | str = 0.005  # fixed, not learned; "auto" (SB3's default): learned, from 1.0
    learning_rate: float = 1e-3
    hidden: tuple[int, ...] = (400, 300)
    train_freq: int = 10  # env steps per gradient step
    gradient_steps: int = 1


@dataclass(frozen=True)
class Preset:
    name: str
    env_id: str
    context_space: ContextSpace
    state_dim: int
    action_dim: int
    max_episode_steps: int
    context_in_observation: bool
    gamma: float  # discount of the reported discounted return (and of the evaluation metric)
    sample_initial: Sampler
    sample_target: Sampler
    sample_evaluation: Sampler
    sample_target_in_bounds: Sampler  # the target restricted to the bounds: `default` and the W2 metric
    currot: CurrotSettings
    cp_drl: CPDRLSettings
    learner: str  # "ppo" or "sac"
    ppo: PPOSettings = field(default_factory=PPOSettings)
    sac: SACSettings = field(default_factory=SACSettings)
    epoch_steps: int = 4096
    epochs: int = 200
    eval_every: int = 5  # epochs between evaluations, starting at epoch 0
    # Also evaluate the policy of the last epoch's end: the BW protocol tests at every epoch end; the
    # Point Mass one stops at the checkpoint of epoch 195 (ALGORITHM.md 3.4, 4.4).
    eval_at_end: bool = False
    eval_episodes: int = 100
    eval_deterministic: bool = False
    eval_return_kind: str = "discounted"
    acl: ACLSettings | None = None  # Point Mass only: the other presets refuse `acl`
    alp_gmm: ALPGMMSettings | None = None  # Point Mass only: the other presets refuse `alp_gmm`
    sprl: SPRLSettings | None = None  # Point Mass only: the other presets refuse `sprl`
    log_target: Callable[[np.ndarray], np.ndarray] | None = None  # log-density of the target, [n, d] -> [n]
    goal_gan: GoalGANSettings | None = None  # Point Mass only: the other presets refuse `goal_gan`
    plr: PLRSettings | None = None  # Point Mass only: the other presets refuse `plr`
    vds: VDSSettings | None = None  # Point Mass only: the other presets refuse `vds`


# --- Point Mass (ALGORITHM.md 3.2) ---------------------------------------------------------------

POINT_MASS_SPACE = ContextSpace(names=("gate_pos", "gate_width"), lower=(-4.0, 0.5), upper=(4.0, 8.0))
_PM_MEANS = np.array([[3.0, 0.5], [-3.0, 0.5]])
_PM_STD = 0.01


def point_mass_target(n: int, rng: np.random.Generator) -> np.ndarray:
    """The two narrow gates, equal weights, component drawn per sample; not truncated (as CP-DRL's code)."""
    components = rng.integers(0, 2, size=n)
    return _PM_MEANS[components] + _PM_STD * rng.standard_normal((n, 2))


def point_mass_log_target(contexts: np.ndarray) -> np.ndarray:
    """The target's log-likelihood as point_mass_2d_experiment.py defines it for SPRL: the density of the
    untruncated two-gate mixture (equal weights, std 0.01) times the experiment's extra 0.5 ("since exactly
    half of the distribution is out of bounds"), i.e. log(0.25 * (N_0(c) + N_1(c))); [n, 2] -> [n]."""
    contexts = np.atleast_2d(np.asarray(contexts, dtype=np.float64))
    d = contexts.shape[1]
    squared = np.sum(((contexts[:, None, :] - _PM_MEANS[None]) / _PM_STD) ** 2, axis=-1)  # [n, 2 gates]
    log_normal = -0.5 * squared - d * np.log(_PM_STD) - 0.5 * d * np.log(2 * np.pi)
    return np.log(0.25) + np.logaddexp(log_normal[:, 0], log_normal[:, 1])


def point_mass_evaluation(n: int, rng: np.random.Generator) -> np.ndarray:
    """The target mixture rejection-sampled inside the bounds (DistributionSampler of the reference)."""
    accepted: list[np.ndarray] = []
    count = 0
    while count < n:
        draw = point_mass_target(n, rng)
        draw = draw[POINT_MASS_SPACE.contains(draw)]
        accepted.append(draw)
        count += draw.shape[0]
    return np.concatenate(accepted)[:n]


def point_mass_initial(n: int, rng: np.random.Generator) -> np.ndarray:
    return POINT_MASS_SPACE.uniform(n, rng)


POINT_MASS = Preset(
    name="point_mass",
    env_id="cpdrl/PointMass-v0",
    context_space=POINT_MASS_SPACE,
    state_dim=4,
    action_dim=2,
    max_episode_steps=100,
    context_in_observation=True,
    gamma=0.95,
    sample_initial=point_mass_initial,
    sample_target=point_mass_target,
    sample_evaluation=point_mass_evaluation,
    sample_target_in_bounds=point_mass_evaluation,
    currot=CurrotSettings(
        n_particles=100, n_update=40, delta=4.0, epsilon=0.5, wait_until_threshold=True,
        return_kind="discounted",
    ),
    cp_drl=CPDRLSettings(weights={"state": 0.0, "action": 0.0, "transition": 10.0, "reward": 0.0}),
    learner="ppo",
    acl=ACLSettings(bins=50, eta=0.025, eps=0.2, norm_hist_len=2000, normalisation="history",
                    return_kind="discounted"),
    alp_gmm=ALPGMMSettings(fit_rate=100, random_task_ratio=0.1, max_size=500),
    sprl=SPRLSettings(delta=4.0, kl_epsilon=0.25, kl_threshold=8000.0, episodes_per_update=40,
                      initial_mean=(0.0, 4.25), initial_std=(2.0, 1.875), std_lower_bound=(0.2, 0.1875)),
    log_target=point_mass_log_target,
    goal_gan=GoalGANSettings(noise_level=0.1, fit_rate=200, p_old=0.2),
    plr=PLRSettings(replay_rate=0.85, buffer_size=100, beta=0.45, rho=0.15),
    vds=VDSSettings(n_q=5, learning_rate=1e-3, n_epochs=3, batches_per_epoch=20, replay_size=5 * 4096,
                    steps_per_update=4096),
)

# --- Stump Tracks (TeachMyAgent's parametric continuous stump tracks; ALGORITHM.md 4) -------------


def stump_tracks_test_set(n: int = 100, rng: np.random.Generator | None = None) -> np.ndarray:
    """TeachMyAgent's parametric_stumps_test_set: the 10 x 10 grid of heights {0, 1/3, ..., 3} x
    spacings {0, 2/3, ..., 6}, the same for both settings; fixed, so the rng is unused. A smaller n
    (smoke tests) takes an evenly spread subset of the grid."""
    if not 1 <= n <= 100:
        raise ValueError(f"the stump-tracks test set has 100 tasks; asked for {n}")
    heights, spacings = np.meshgrid(np.linspace(0.0, 3.0, 10), np.linspace(0.0, 6.0, 10), indexing="ij")
    grid = np.stack([heights.ravel(), spacings.ravel()], axis=1)
    return grid[np.linspace(0, 99, n).round().astype(int)]


def _stump_tracks(name: str, height: tuple[float, float]) -> Preset:
    space = ContextSpace(names=("stump_height", "stump_spacing"), lower=(height[0], 0.0), upper=(height[1], 6.0))
    epsilon = 0.05 * float(np.linalg.norm(space.extent))  # the TeachMyAgent CURROT default
    return Preset(
        name=name,
        env_id="cpdrl/StumpTracks-v0",
        context_space=space,
        state_dim=24,
        action_dim=4,
        max_episode_steps=2000,
        context_in_observation=False,
        gamma=0.99,
        sample_initial=space.uniform,
        sample_target=space.uniform,
        sample_evaluation=stump_tracks_test_set,
        sample_target_in_bounds=space.uniform,
        currot=CurrotSettings(
            n_particles=500, n_update=50, delta=180.0, epsilon=epsilon, wait_until_threshold=False,
            return_kind="undiscounted",
        ),
        cp_drl=CPDRLSettings(weights={"state": 100.0, "action": 20.0, "transition": 100.0, "reward": 100.0}),
        learner="sac",
        epoch_steps=50_000,  # the paper's epoch (the reference command runs 5e5)
        epochs=40,
        eval_every=1,
        eval_at_end=True,
        eval_episodes=100,
        eval_deterministic=True,
        eval_return_kind="undiscounted",
    )


STUMP_TRACKS_TRIVIAL = _stump_tracks("stump_tracks_trivial", (-3.0, 3.0))
STUMP_TRACKS_INFEASIBLE = _stump_tracks("stump_tracks_infeasible", (0.0, 9.0))

# --- Sparse Goal Reaching (the CP-DRL paper's appendix "When Causal Signals Fail") ---------------
# Every constant from the CP-DRL repository's pointmass/deep_sprl/experiments/maze_experiment.py
# (MazeExperiment) unless said otherwise; docs/ALGORITHM_BASELINES.md, Sparse Goal Reaching, lists them
# and every difference from psclklnk/currot's version and from the paper.

SPARSE_GOAL_REACHING_SPACE = ContextSpace(
    names=("x_goal", "y_goal", "tolerance"), lower=(-9.0, -9.0, 0.05), upper=(9.0, 9.0, 18.0)
)
SGR_TARGET_TOLERANCE = 0.05  # TARGET_LOWER/UPPER_CONTEXT_BOUNDS: goals in [-9, 9]^2 at tolerance 0.05
SGR_INITIAL_TOLERANCE = 18.0  # CurrOT's init_samples: goals in [-9, 9]^2 at tolerance 18
_SGR_GOALS_LB, _SGR_GOALS_UB = np.array([-9.0, -9.0]), np.array([9.0, 9.0])


def sparse_goal_reaching_feasible(contexts: np.ndarray) -> np.ndarray:
    """Row-wise: is each context's goal reachable, inside the outer wall [-7, 7]^2 and outside the central
    one (-5, 5)^2? MazeEnv._is_feasible, vectorised; it tests the tolerance too, which for the 0.05 of
    the target (all it is asked about) passes both tests, so only the goal decides."""
    contexts = np.atleast_2d(np.asarray(contexts, dtype=np.float64))
    inside_outer = np.all((contexts >= -7.0) & (contexts <= 7.0), axis=-1)
    in_wall = np.all((contexts > -5.0) & (contexts < 5.0), axis=-1)
    return inside_outer & ~in_wall


def _goals_at(tolerance: float, n: int, rng: np.random.Generator) -> np.ndarray:
    goals = rng.uniform(_SGR_GOALS_LB, _SGR_GOALS_UB, size=(n, 2))
    return np.concatenate((goals, np.full((n, 1), tolerance)), axis=1)


def sparse_goal_reaching_target(n: int, rng: np.random.Generator) -> np.ndarray:
    """MazeExperiment.target_sampler: goals uniform in [-9, 9]^2 at tolerance 0.05, including the goals
    inside the wall and beyond the outer wall, which no policy can reach."""
    return _goals_at(SGR_TARGET_TOLERANCE, n, rng)


def sparse_goal_reaching_initial(n: int, rng: np.random.Generator) -> np.ndarray:
    """CurrOT's init_samples: goals uniform in [-9, 9]^2 at tolerance 18 (the upper bound)."""
    return _goals_at(SGR_INITIAL_TOLERANCE, n, rng)


def sparse_goal_reaching_evaluation(n: int, rng: np.random.Generator) -> np.ndarray:
    """MazeSampler: the target rejection-sampled to the feasible goals (the evaluation's and `default`'s)."""
    accepted: list[np.ndarray] = []
    count = 0
    while count < n:
        draw = sparse_goal_reaching_target(n, rng)
        draw = draw[sparse_goal_reaching_feasible(draw)]
        accepted.append(draw)
        count += draw.shape[0]
    return np.concatenate(accepted)[:n]


SPARSE_GOAL_REACHING = Preset(
    name="sparse_goal_reaching",
    env_id="cpdrl/SparseGoalReaching-v0",
    context_space=SPARSE_GOAL_REACHING_SPACE,
    state_dim=2,
    action_dim=2,
    max_episode_steps=200,
    context_in_observation=True,
    gamma=0.995,  # DISCOUNT_FACTOR
    sample_initial=sparse_goal_reaching_initial,
    sample_target=sparse_goal_reaching_target,
    sample_evaluation=sparse_goal_reaching_evaluation,
    # `default` trains on the MazeSampler as the reference's does; the W2 metric is to the feasible target
    sample_target_in_bounds=sparse_goal_reaching_evaluation,
    currot=CurrotSettings(
        # 500 initial particles, METRIC_EPS 1.5, DELTA 0.6 (currot's file: 0.8), EP_PER_UPDATE 50, CurrOT's
        # default wait_until_threshold=False; delta on the success signal (use_undiscounted_reward=True of
        # reward_from_info=True: the undiscounted sum of info["reward"], 1 at the goal, else 0)
        n_particles=500, n_update=50, delta=0.6, epsilon=1.5, wait_until_threshold=False,
        return_kind="success",
    ),
    # Neither the paper's table nor the code gives SGR weights (run.py's scales default to 0 and no SGR
    # command is shipped): Point Mass's, the only ones the fork's pointmass/ code documents (--t_scale 10),
    # multiplicative (run.py's --aligned False). docs/ALGORITHM_BASELINES.md says why.
    cp_drl=CPDRLSettings(weights={"state": 0.0, "action": 0.0, "transition": 10.0, "reward": 0.0}),
    learner="sac",
    sac=SACSettings(
        # create_learner_params' sac row and the common row (gamma, ACHI_NET: 3 x 128 ReLU); SB3's defaults
        # for the rest (tau 0.005, one gradient step per train_freq steps, ent_coef and target entropy "auto")
        gamma=0.995, batch_size=512, buffer_size=200_000, tau=0.005, learning_starts=1000, ent_coef="auto",
        learning_rate=3e-4, hidden=(128, 128, 128), train_freq=5, gradient_steps=1,
    ),
    epoch_steps=10_000,  # STEPS_PER_ITER
    epochs=400,  # timesteps = 400 * STEPS_PER_ITER
    # evaluate_learner: the checkpoints of iterations 0, 10, ..., 390 (save_interval 10), 200 episodes
    # each on MazeSampler goals, the stochastic policy; the reported figure is the success rate
    eval_every=10,
    eval_at_end=False,
    eval_episodes=200,
    eval_deterministic=False,
    eval_return_kind="undiscounted",  # evaluations.csv's `return`: the env's (-1 per step); success_rate beside it
)

PRESETS: dict[str, Preset] = {
    p.name: p for p in (POINT_MASS, STUMP_TRACKS_TRIVIAL, STUMP_TRACKS_INFEASIBLE, SPARSE_GOAL_REACHING)
}


def get_preset(name: str) -> Preset:
    try:
        return PRESETS[name]
    except KeyError:
        raise KeyError(f"unknown preset {name!r}; known presets: {sorted(PRESETS)}") from None
