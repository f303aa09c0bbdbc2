"""Environments whose dynamics change mid-episode: task spaces, schedules, the wrapper, suites."""

from escp.envs.gridworld import GridWorldEnv, WindSpace
from escp.envs.nonstationary import NonstationaryEnv
from escp.envs.params import PARAMETERS, SPLITS, MujocoParams, TaskSpace
from escp.envs.schedule import Explicit, Periodic, RandomIntervals, Schedule, Stationary
from escp.envs.suites import SUITES, Suite, get_suite, gym_id, make, register_all

register_all()

__all__ = [
    "PARAMETERS",
    "SPLITS",
    "SUITES",
    "Explicit",
    "GridWorldEnv",
    "MujocoParams",
    "NonstationaryEnv",
    "Periodic",
    "RandomIntervals",
    "Schedule",
    "Stationary",
    "Suite",
    "TaskSpace",
    "WindSpace",
    "get_suite",
    "gym_id",
    "make",
    "register_all",
]
