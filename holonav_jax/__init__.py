"""holonav_jax: holistic deep-RL navigation (global planner + waypoints + DRL local planner) in JAX."""

from holonav_jax.config import EnvConfig
from holonav_jax.env import EnvParams, EnvState, NavEnv, make

__all__ = ["EnvConfig", "EnvParams", "EnvState", "NavEnv", "make"]
__version__ = "0.1.0"
