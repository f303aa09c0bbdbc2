"""What can vary in an environment: task spaces, their splits, and how a task is applied.

A *task* is a point in a task space, stored as a float vector. For MuJoCo parameters the vector
holds the exponents u of the multipliers 1.5**u applied to the model's defaults; the *context*
(what `info["context"]` shows) is u / L_train, so the training range is [-1, 1] per component and
out-of-distribution tasks have at least one component beyond it.

Splits: `train` and `test` draw independently from the training range; `ood` draws from the
broader range and keeps only tasks with at least one component outside the training range;
`ood-paper` draws from the whole broader range, inside included, as the paper's OOD
environments do ("a distribution that is 33% broader than the training distribution": with
U(-4, 4) against U(-3, 3), three tasks of four in a 1-D space lie inside the training range).
"""

from __future__ import annotations

import itertools
from abc import ABC, abstractmethod
from dataclasses import dataclass

import gymnasium as gym
import mujoco
import numpy as np

from escp.errors import ConfigError, check_choice, check_positive

SPLITS = ("train", "test", "ood", "ood-paper")  # appended only: each index seeds its draws
BASE = 1.5  # the multiplier law 1.5**u of the paper and the authors' code


def split_rng(seed: int, split: str) -> np.random.Generator:
    """The generator of one split's task draws: independent per split, fixed by (seed, split)."""
    check_choice("split", split, SPLITS)
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(SPLITS.index(split),)))


class TaskSpace(ABC):
    """What varies in one environment instance: sampling, context vectors, and applying a task."""

    names: tuple[str, ...]  # one per context component

    @property
    def dim(self) -> int:
        return len(self.names)

    @abstractmethod
    def sample(self, split: str, n: int, seed: int) -> np.ndarray:
        """Return `n` tasks [n, dim] of `split`, the same for the same seed."""

    @abstractmethod
    def context(self, tasks: np.ndarray) -> np.ndarray:
        """The context vectors [..., dim] of tasks [..., dim]."""

    @abstractmethod
    def normalised_parameters(self, contexts: np.ndarray) -> np.ndarray:
        """Each varying parameter's value at these contexts [..., dim], min-max normalised over
        the training range to [0, 1] linearly in the value, as the authors' code gives OSI its
        target; tasks outside the training range fall outside [0, 1]."""

    @abstractmethod
    def apply(self, task: np.ndarray) -> None:
        """Make `task` the dynamics in force from the next step on."""

    @abstractmethod
    def describe(self, task: np.ndarray) -> str:
        """A short human-readable account of a task, e.g. 'gravity x1.92'."""

    def check_tasks(self, tasks: np.ndarray) -> np.ndarray:
        """Return tasks as a float64 [n, dim] array, or raise ConfigError."""
        tasks = np.asarray(tasks, dtype=np.float64)
        if tasks.ndim != 2 or tasks.shape[1] != self.dim or len(tasks) == 0:
            raise ConfigError(
                f"tasks must be a non-empty array of shape [n, {self.dim}] "
                f"(components {', '.join(self.names)}), got shape {tasks.shape}"
            )
        if not np.isfinite(tasks).all():
            raise ConfigError("tasks must be finite numbers")
        return tasks


@dataclass(frozen=True)
class ParamSpec:
    """One MuJoCo model quantity that can vary.

    field: the model attribute (dotted for `opt.gravity`).
    shared: one multiplier for the whole field, else one per varying row.
    rows_as_one: treat the whole field as one row (a vector such as gravity).
    set_const: derived model constants depend on it (mass, inertia): rerun mj_setConst.
    """

    name: str
    field: str
    help: str
    shared: bool
    rows_as_one: bool = False
    set_const: bool = False
    row_kind: str = ""  # mjtObj name kind used to label rows: "body", "dof", "geom"


PARAMETERS: dict[str, ParamSpec] = {
    p.name: p
    for p in (
        ParamSpec("gravity", "opt.gravity", "gravity vector scaled by one factor", True, True),
        ParamSpec(
            "dof_damping",
            "dof_damping",
            "damping of each joint DoF with nonzero damping",
            False,
            row_kind="dof",
        ),
        ParamSpec(
            "dof_damping_1_dim", "dof_damping", "all joint damping scaled by one factor", True
        ),
        ParamSpec(
            "body_mass", "body_mass", "mass of each body", False, set_const=True, row_kind="body"
        ),
        ParamSpec(
            "body_inertia",
            "body_inertia",
            "inertia of each body (all 3 axes by one factor)",
            False,
            set_const=True,
            row_kind="body",
        ),
        ParamSpec(
            "geom_friction",
            "geom_friction",
            "friction of each geom (all 3 coefficients)",
            False,
            row_kind="geom",
        ),
        ParamSpec(
            "geom_friction_1_dim", "geom_friction", "all geom friction scaled by one factor", True
        ),
    )
}

_OBJ = {
    "body": mujoco.mjtObj.mjOBJ_BODY,
    "dof": mujoco.mjtObj.mjOBJ_JOINT,
    "geom": mujoco.mjtObj.mjOBJ_GEOM,
}


def check_params(params: tuple[str, ...]) -> None:
    """Raise ConfigError unless `params` is a non-empty tuple of distinct known parameter names."""
    if not params:
        raise ConfigError(
            f"at least one parameter is needed; valid choices: {', '.join(PARAMETERS)}"
        )
    for name in params:
        check_choice("parameter", name, PARAMETERS)
    if len(set(params)) != len(params):
        raise ConfigError(f"parameters must be distinct, got {params}")


def check_limits(train_limit: float, ood_limit: float) -> None:
    """Raise ConfigError unless 0 < train_limit < ood_limit."""
    check_positive("train_limit (L)", train_limit)
    check_positive("ood_limit (L_ood)", ood_limit)
    if not ood_limit > train_limit:
        raise ConfigError(
            f"ood_limit must exceed train_limit so OOD tasks can lie outside the training range, "
            f"got train_limit={train_limit}, ood_limit={ood_limit}"
        )


def mujoco_model(env: gym.Env) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The live model and data of a gymnasium MuJoCo env, or ConfigError if it has none."""
    base = env.unwrapped
    model, data = getattr(base, "model", None), getattr(base, "data", None)
    if not isinstance(model, mujoco.MjModel) or not isinstance(data, mujoco.MjData):
        name = base.spec.id if base.spec is not None else type(base).__name__
        raise ConfigError(
            f"env {name!r} has no MuJoCo model (env.unwrapped.model); physical parameters can vary "
            f"only in gymnasium MuJoCo envs such as HalfCheetah-v5"
        )
    return model, data


class _Field:
    """A live view of one varying model field as rows [n_rows, k], with its defaults."""

    def __init__(self, model: mujoco.MjModel, spec: ParamSpec):
        owner = model.opt if spec.field.startswith("opt.") else model
        array = getattr(owner, spec.field.removeprefix("opt."))
        view = array.reshape(1, -1) if spec.rows_as_one else array.reshape(len(array), -1)
        if not np.shares_memory(view, array):
            raise RuntimeError(f"cannot write model field {spec.field} in place")
        self.view = view
        self.default = view.copy()  # a copy: views of live memory would compound multipliers
        # Rows whose default is zero cannot be scaled (root DoFs: no damping; the world: no mass).
        self.rows = np.flatnonzero(np.any(self.default != 0, axis=1))
        if len(self.rows) == 0:
            raise ConfigError(
                f"parameter {spec.name!r}: every default of {spec.field} is zero "
                f"in this model, so a multiplier has no effect"
            )
        self.dim = 1 if spec.shared else len(self.rows)
        self.labels = self._labels(model, spec)

    def _labels(self, model: mujoco.MjModel, spec: ParamSpec) -> tuple[str, ...]:
        if self.dim == 1:
            return (spec.name,)
        labels = []
        for row in self.rows:
            index = model.dof_jntid[row] if spec.row_kind == "dof" else row
            label = mujoco.mj_id2name(model, _OBJ[spec.row_kind], int(index)) or str(row)
            labels.append(f"{spec.name}[{label}]")
        return tuple(labels)

    def apply(self, u: np.ndarray) -> None:
        factors = np.power(BASE, u)
        self.view[self.rows] = self.default[self.rows] * factors[:, None]

    def signs(self) -> np.ndarray:
        """[dim] the sign of each component's default value (gravity's: negative)."""
        signs = np.sign(self.default[self.rows].sum(axis=1))
        return signs[:1] if self.dim == 1 else signs


class MujocoParams(TaskSpace):
    """Multipliers 1.5**u on the defaults of a live MuJoCo model, u ~ U(-L, L) per component."""

    def __init__(
        self,
        env: gym.Env,
        params: tuple[str, ...],
        train_limit: float = 3.0,
        ood_limit: float = 4.0,
    ):
        check_params(tuple(params))
        check_limits(train_limit, ood_limit)
        self.model, self._data = mujoco_model(env)
        self.params = tuple(params)
        self.train_limit, self.ood_limit = float(train_limit), float(ood_limit)
        self._fields = [_Field(self.model, PARAMETERS[name]) for name in self.params]
        bounds = np.cumsum([0] + [f.dim for f in self._fields])
        self._slices = [slice(a, b) for a, b in itertools.pairwise(bounds)]
        self.names = tuple(label for f in self._fields for label in f.labels)
        self._set_const = any(PARAMETERS[n].set_const for n in self.params)
        # mj_setConst uses its MjData as scratch space: never hand it the live one.
        self._scratch = mujoco.MjData(self.model) if self._set_const else None

    def sample(self, split: str, n: int, seed: int) -> np.ndarray:
        rng = split_rng(seed, split)
        if split == "ood-paper":
            return rng.uniform(-self.ood_limit, self.ood_limit, size=(n, self.dim))
        if split != "ood":
            return rng.uniform(-self.train_limit, self.train_limit, size=(n, self.dim))
        accepted: list[np.ndarray] = []
        count = 0
        while count < n:  # rejection keeps the OOD draw uniform over the broad range minus the box
            draw = rng.uniform(-self.ood_limit, self.ood_limit, size=(max(4 * n, 16), self.dim))
            draw = draw[np.any(np.abs(draw) > self.train_limit, axis=1)]
            accepted.append(draw)
            count += len(draw)
        return np.concatenate(accepted)[:n]

    def context(self, tasks: np.ndarray) -> np.ndarray:
        return np.asarray(tasks, dtype=np.float64) / self.train_limit

    def normalised_parameters(self, contexts: np.ndarray) -> np.ndarray:
        """Each component's value (its default times 1.5**u) min-max normalised over the
        training range, linear in the value: for a negative default (gravity's z) the
        strongest multiplier is 0, as the authors' code has it."""
        low, high = BASE**-self.train_limit, BASE**self.train_limit
        u = np.asarray(contexts, dtype=np.float64) * self.train_limit
        rising = (np.power(BASE, u) - low) / (high - low)
        signs = np.concatenate([f.signs() for f in self._fields])
        return np.where(signs < 0, 1.0 - rising, rising)

    def apply(self, task: np.ndarray) -> None:
        for field, part in zip(self._fields, self._slices, strict=True):
            field.apply(task[part])
        if self._set_const:
            # Keeps subtree masses and inverse weights consistent with the new mass/inertia
            # without touching the live state (qpos, qvel, time).
            mujoco.mj_setConst(self.model, self._scratch)

    def describe(self, task: np.ndarray) -> str:
        factors = np.power(BASE, np.asarray(task))
        return ", ".join(f"{name} x{f:.3g}" for name, f in zip(self.names, factors, strict=True))
