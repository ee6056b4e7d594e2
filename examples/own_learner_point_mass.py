"""Bring your own learner: a small PyTorch actor-critic trained on Point Mass with a teacher's contexts.

Start a teacher that serves the run, then this learner:

    cpdrl teacher configs/point_mass.toml --listen tcp/127.0.0.1:7447 --only point_mass-currot-s1
    python examples/own_learner_point_mass.py --run point_mass-currot-s1 --connect tcp/127.0.0.1:7447

No stable-baselines3: the only link to the teacher is the TeacherContexts wrapper. Each epoch collects
`--steps-per-epoch` steps and takes one A2C step (a Gaussian policy, a value net, GAE advantages); it
evaluates on the run's schedule, so its evaluations.csv reads like an SB3 run's. Written to be read,
not tuned: expect it to learn far less than the project's PPO.
"""
from __future__ import annotations

import argparse

import gymnasium as gym
import numpy as np
import torch
from torch import nn

import student_worker.envs  # noqa: F401  (registers cpdrl/PointMass-v0)
from student_worker.client import TeacherContexts

GAE_LAMBDA = 0.95
LEARNING_RATE = 1e-3


def mlp(n_in: int, n_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, n_out))


class ActorCritic(nn.Module):
    """A Gaussian policy with a learned, state-independent standard deviation, and a separate value net."""

    def __init__(self, obs_dim: int, action_dim: int) -> None:
        super().__init__()
        self.mean = mlp(obs_dim, action_dim)
        self.log_std = nn.Parameter(torch.zeros(action_dim))
        self.value = mlp(obs_dim, 1)

    def policy(self, obs: torch.Tensor) -> torch.distributions.Normal:
        return torch.distributions.Normal(self.mean(obs), self.log_std.exp())

    def act(self, obs: np.ndarray, deterministic: bool) -> np.ndarray:
        """A batch of observations -> a batch of actions (the env clips them to its bounds)."""
        with torch.no_grad():
            obs_t = torch.as_tensor(obs, dtype=torch.float32)
            return (self.mean(obs_t) if deterministic else self.policy(obs_t).sample()).numpy()


Batch = dict[str, torch.Tensor]  # one column per field of a step, rows in the order they were taken


def collect(env: gym.Env, model: ActorCritic, obs: np.ndarray, steps: int) -> tuple[Batch, np.ndarray, list[float]]:
    """`steps` steps of the sampled policy: the batch, the observation to go on from (an unfinished
    episode continues in the next epoch, as in SB3), and the returns of the episodes that ended."""
    columns: dict[str, list] = {key: [] for key in ("obs", "action", "reward", "next_obs", "terminated", "ended")}
    returns: list[float] = []
    episode_return = 0.0
    for _ in range(steps):
        action = model.act(obs[None], deterministic=False)[0]
        next_obs, reward, terminated, truncated, _ = env.step(action)
        for key, value in zip(columns, (obs, action, reward, next_obs, terminated, terminated or truncated)):
            columns[key].append(value)
        episode_return += float(reward)
        obs = next_obs
        if terminated or truncated:  # the wrapper has just reported the episode to the teacher
            returns.append(episode_return)
            episode_return = 0.0
            obs, _ = env.reset()  # waits for the teacher's next context
    batch = {key: torch.as_tensor(np.array(values), dtype=torch.float32) for key, values in columns.items()}
    return batch, obs, returns


def update(model: ActorCritic, optimizer: torch.optim.Optimizer, batch: Batch, gamma: float) -> float:
    """One A2C step on GAE(λ) advantages. A crash into the wall (termination) has no future value; the
    100-step time limit (truncation) and the epoch's cut do: there we bootstrap from V(next obs)."""
    with torch.no_grad():
        values = model.value(batch["obs"]).squeeze(-1)
        next_values = model.value(batch["next_obs"]).squeeze(-1) * (1.0 - batch["terminated"])
        deltas = batch["reward"] + gamma * next_values - values
        advantages = torch.zeros_like(deltas)
        running = torch.tensor(0.0)
        for t in reversed(range(len(deltas))):
            running = deltas[t] + gamma * GAE_LAMBDA * (1.0 - batch["ended"][t]) * running
            advantages[t] = running
        returns = advantages + values
        advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
    log_prob = model.policy(batch["obs"]).log_prob(batch["action"]).sum(-1)
    value_loss = (model.value(batch["obs"]).squeeze(-1) - returns).pow(2).mean()
    loss = -(log_prob * advantages).mean() + 0.5 * value_loss
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    return loss.item()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", required=True, help="the run id, e.g. point_mass-currot-s1")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the teacher's (or a router's) endpoint")
    parser.add_argument("--namespace", default="default", help="the job's Zenoh namespace")
    parser.add_argument("--out", default="runs/client", help="where unacknowledged episodes are spooled")
    parser.add_argument("--epochs", type=int, help="default: the run's own")
    parser.add_argument("--steps-per-epoch", type=int, help="default: the run's preset.epoch_steps")
    args = parser.parse_args()
    torch.set_num_threads(1)  # a small MLP: more threads only contend with the teacher for the cores

    env = TeacherContexts(
        gym.make("cpdrl/PointMass-v0"), run_id=args.run, connect=args.connect, namespace=args.namespace, out=args.out
    )
    try:
        preset = env.preset
        epochs = args.epochs or env.run_spec.epochs
        steps = args.steps_per_epoch or preset.epoch_steps
        torch.manual_seed(env.run_spec.seed)
        model = ActorCritic(env.observation_space.shape[0], env.action_space.shape[0])
        optimizer = torch.optim.Adam(model.parameters(), lr=LEARNING_RATE)

        def act(obs: np.ndarray) -> np.ndarray:
            return model.act(obs, deterministic=preset.eval_deterministic)

        obs, _ = env.reset(seed=env.run_spec.seed)
        episodes = 0
        for epoch in range(epochs):
            evaluated = ""
            if epoch % preset.eval_every == 0:  # the policy before this epoch's training, as the SB3 Student
                evaluated = f" (evaluation {env.evaluate(act, epoch).mean_discounted:.3f})"
            batch, obs, returns = collect(env, model, obs, steps)
            loss = update(model, optimizer, batch, preset.gamma)
            episodes += len(returns)
            mean_return = f"{np.mean(returns):.2f}" if returns else "-"
            print(f"epoch {epoch}{evaluated}: {len(returns)} episodes, mean return {mean_return}, "
                  f"loss {loss:.3f}; {env.total_steps} env steps in all", flush=True)
        if preset.eval_at_end:
            print(f"final evaluation {env.evaluate(act, epochs).mean_discounted:.3f}", flush=True)
        env.finish()  # every episode and evaluation acknowledged: the spool is empty
        unfinished = len(env.observations) - 1  # the steps of the episode in progress, never reported
        print(f"done: {env.total_steps} env steps trained, {episodes} episodes "
              f"({env.total_steps - unfinished} steps) reported and acknowledged", flush=True)
    finally:
        env.close()


if __name__ == "__main__":
    main()
