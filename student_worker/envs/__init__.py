"""Gymnasium registration of the project's contextual environments (on import)."""
from gymnasium.envs.registration import register

POINT_MASS_ID = "cpdrl/PointMass-v0"

register(
    id=POINT_MASS_ID,
    entry_point="student_worker.envs.point_mass:PointMassEnv",
    max_episode_steps=100,
)

STUMP_TRACKS_ID = "cpdrl/StumpTracks-v0"

register(
    id=STUMP_TRACKS_ID,
    entry_point="student_worker.envs.stump_tracks:StumpTracksEnv",
    max_episode_steps=2000,
)

SPARSE_GOAL_REACHING_ID = "cpdrl/SparseGoalReaching-v0"

register(
    id=SPARSE_GOAL_REACHING_ID,
    entry_point="student_worker.envs.sparse_goal_reaching:SparseGoalReachingEnv",
    max_episode_steps=200,  # Maze-v1's horizon (CP-DRL: pointmass/deep_sprl/environments/__init__.py)
)
