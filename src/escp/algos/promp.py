"""ProMP (Rothfuss et al. 2019): a meta-learned Gaussian policy that adapts to a task by
policy-gradient steps from its meta-learned initialisation.

It is on-policy, so it has its own learner and trainer here and shares the envs, the evaluation,
the run folders and the CLI with the SAC-based entries, not the replay or the SAC update. One
meta-iteration:

    sample `meta_batch` training tasks
    for k in 0..K-1: roll out pi_k on each task, theta_{k+1} = theta_k + alpha grad J_LVC(theta_k)
    roll out the adapted policy pi_K on each task
    `outer_steps` Adam steps on theta of  -J_clip(theta_K(theta)) + sum_k eta_k KL(pi_k_old || pi_k)

J_LVC, ProMP's low-variance curvature surrogate, is mean_t exp(log pi - stop(log pi)) A_t: its
gradient is the policy gradient, and its Hessian leaves out the high-variance term. Each
theta_k(theta) is rebuilt differentiably at every outer step, so the meta-gradient flows through
the inner steps. The KL penalty keeps each pre-update policy near the one that gathered its
episodes; its weight eta_k adapts toward `target_inner_kl`.

At test time the agent takes the same K inner steps from episodes the evaluation gathers in each
test env (`adapt_episodes` per step, with the env's own task schedule), then acts with the
adapted policy. It does not adapt within an episode: that is what the paper measures it on.

Shapes: M tasks (or test envs), R episodes each, T steps, N = R * T steps of a task's batch. The
policy's parameters are a list of tensors [W_0, b_0, ..., W_L, b_L, log_std], each with a leading
M where one copy per task is adapted.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from escp.algos.spec import AlgoSpec
from escp.core.config import Config, PrompSettings, replace
from escp.envs.suites import Suite
from escp.evaluation.evaluate import evaluate
from escp.evaluation.rollout import lockstep
from escp.learner.agent import to_env_action
from escp.training.loop import Checkpointed, TrainingLoop, resolve_device, training_env

Params = list[torch.Tensor]


def init_params(obs_dim: int, act_dim: int, hidden: tuple[int, ...], init_log_std: float) -> Params:
    """A tanh MLP's weights (nn.Linear's uniform initialisation) and a state-independent
    log std, from torch's global generator."""
    params: Params = []
    width = obs_dim
    for size in (*hidden, act_dim):
        bound = 1.0 / math.sqrt(width)
        params.append(torch.empty(width, size).uniform_(-bound, bound))
        params.append(torch.empty(size).uniform_(-bound, bound))
        width = size
    params.append(torch.full((act_dim,), float(init_log_std)))
    return params


def policy_mean(params: Params, obs: torch.Tensor) -> torch.Tensor:
    """The Gaussian's mean for obs [..., N, obs]; parameters with or without a leading M
    (matching obs's leading dims)."""
    x = obs
    layers = params[:-1]
    for i in range(0, len(layers), 2):
        x = x @ layers[i] + layers[i + 1].unsqueeze(-2)
        if i < len(layers) - 2:
            x = torch.tanh(x)
    return x


def log_prob(params: Params, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    """log pi(a | s) [..., N] of the Gaussian (actions as sampled, before clipping)."""
    mean, log_std = policy_mean(params, obs), params[-1].unsqueeze(-2)
    z = (actions - mean) * torch.exp(-log_std)
    return (-0.5 * z.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


def gaussian_kl(p: Params, q: Params, obs: torch.Tensor) -> torch.Tensor:
    """KL(pi_p(. | s) || pi_q(. | s)) [..., N]."""
    mean_p, mean_q = policy_mean(p, obs), policy_mean(q, obs)
    log_std_p, log_std_q = p[-1].unsqueeze(-2), q[-1].unsqueeze(-2)
    var_p, var_q = torch.exp(2 * log_std_p), torch.exp(2 * log_std_q)
    return (log_std_q - log_std_p + (var_p + (mean_p - mean_q).pow(2)) / (2 * var_q) - 0.5).sum(-1)


def per_task(params: Params, tasks: int) -> Params:
    """One copy of the parameters per task, [M, ...], still a function of `params`."""
    return [p.unsqueeze(0).expand(tasks, *p.shape) for p in params]


def masked_mean(values_MN: torch.Tensor, mask_MN: torch.Tensor) -> torch.Tensor:
    """The mean over each task's valid steps: [M]."""
    return (values_MN * mask_MN).sum(-1) / mask_MN.sum(-1).clamp(min=1.0)


@dataclass
class Episodes:
    """The steps of R episodes per task, flattened per task to N = R * T (padding masked)."""

    obs: torch.Tensor  # [M, N, obs]
    actions: torch.Tensor  # [M, N, act], as sampled
    advantages: torch.Tensor  # [M, N], normalised per task
    mask: torch.Tensor  # [M, N], 1 for a step that happened
    returns: np.ndarray  # [M, R] undiscounted episode returns
    steps: int  # env steps gathered


def lvc_surrogate(
    params_M: Params, data: Episodes, acted_logp: torch.Tensor | None = None
) -> torch.Tensor:
    """ProMP's J_LVC per task [M]: mean_t pi(a_t | s_t) / stop(pi_acted(a_t | s_t)) A_t. Where the
    acting policy is the one being adapted (`acted_logp` None) the ratio is pi / stop(pi): its
    gradient is the policy gradient and its Hessian the low-variance one. Later outer steps
    give the acting policy's log-probabilities, as ProMP's likelihood ratio does."""
    logp = log_prob(params_M, data.obs, data.actions)
    reference = logp.detach() if acted_logp is None else acted_logp
    return masked_mean(torch.exp(logp - reference) * data.advantages, data.mask)


def inner_step(
    params_M: Params,
    data: Episodes,
    inner_lr: float,
    create_graph: bool,
    acted_logp: torch.Tensor | None = None,
) -> Params:
    """theta' = theta + alpha grad J_LVC, for every task at once (each task's surrogate reaches
    only its own copy). `create_graph` keeps theta' a differentiable function of theta."""
    surrogate = lvc_surrogate(params_M, data, acted_logp).sum()
    grads = torch.autograd.grad(surrogate, params_M, create_graph=create_graph)
    return [p + inner_lr * g for p, g in zip(params_M, grads, strict=True)]


def linear_baseline(obs_RTO: np.ndarray, returns_RT: np.ndarray, mask_RT: np.ndarray) -> np.ndarray:
    """ProMP's linear feature baseline, fitted to one task's discounted returns by ridge
    regression on (s, s^2, t, t^2, t^3, 1) and evaluated on the same steps: [R, T]."""
    steps = obs_RTO.shape[1]
    obs = np.clip(obs_RTO, -10, 10)
    time_ = np.broadcast_to((np.arange(steps) / 100.0)[None, :, None], (*obs.shape[:2], 1))
    features = np.concatenate(
        [obs, obs**2, time_, time_**2, time_**3, np.ones_like(time_)], axis=-1
    )
    valid = mask_RT.astype(bool)
    x, y = features[valid], returns_RT[valid]
    gram, target = x.T @ x, x.T @ y
    for reg in (1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0):  # ProMP raises the ridge until it solves
        try:
            weights = np.linalg.solve(gram + reg * np.eye(len(gram)), target)
        except np.linalg.LinAlgError:
            continue
        if np.isfinite(weights).all():
            return features @ weights
    return np.zeros_like(returns_RT)


def advantages(
    obs_MRTO: np.ndarray, rewards_MRT: np.ndarray, mask_MRT: np.ndarray, discount: float
) -> np.ndarray:
    """Discounted return-to-go minus the task's baseline (GAE with lambda = 1, as ProMP),
    normalised over each task's steps: [M, R, T]."""
    returns = np.zeros_like(rewards_MRT)
    running = np.zeros(rewards_MRT.shape[:2])
    for t in reversed(range(rewards_MRT.shape[2])):
        running = rewards_MRT[:, :, t] + discount * running * mask_MRT[:, :, t]
        returns[:, :, t] = running
    out = np.zeros_like(rewards_MRT)
    for m in range(len(rewards_MRT)):
        adv = (returns[m] - linear_baseline(obs_MRTO[m], returns[m], mask_MRT[m])) * mask_MRT[m]
        valid = mask_MRT[m].astype(bool)
        out[m] = np.where(valid, (adv - adv[valid].mean()) / (adv[valid].std() + 1e-8), 0.0)
    return out


def scale_actions(actions: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """The env's action for a policy output: clipped to [-1, 1], then mapped onto its bounds."""
    return to_env_action(np.clip(actions, -1.0, 1.0), low, high)


def gather(
    envs_MR: list[list[Any]],
    task_ids_M: list[int],
    seeds_MR: np.ndarray,
    params_M: Params,
    generator: torch.Generator,
    discount: float,
) -> Episodes:
    """One episode in each env of envs_MR[m][r] (reset on task m's id with its seed), acting
    with task m's parameters and Gaussian noise; every env steps together."""
    tasks, per_task_envs = len(envs_MR), len(envs_MR[0])
    low, high = envs_MR[0][0].action_space.low, envs_MR[0][0].action_space.high
    device = params_M[0].device
    obs = np.stack(
        [
            [
                env.reset(seed=int(seeds_MR[m, r]), options={"task_id": int(task_ids_M[m])})[0]
                for r, env in enumerate(row)
            ]
            for m, row in enumerate(envs_MR)
        ]
    ).astype(np.float32)
    all_obs, all_actions, all_rewards, all_mask = [], [], [], []

    def choose(obs_EO: np.ndarray) -> np.ndarray:
        obs_t = torch.as_tensor(obs_EO.reshape(tasks, per_task_envs, -1), device=device)
        with torch.no_grad():
            mean = policy_mean(params_M, obs_t)
            std = torch.exp(params_M[-1]).unsqueeze(-2)
            noise = torch.randn(mean.shape, generator=generator, device="cpu").to(device)
            return (mean + std * noise).cpu().numpy().reshape(tasks * per_task_envs, -1)

    envs = [env for row in envs_MR for env in row]  # row by row: m * per_task_envs + r
    obs_EO = obs.reshape(tasks * per_task_envs, -1)

    def to_env(action: np.ndarray) -> np.ndarray:
        return scale_actions(action.astype(np.float64), low, high)

    for step in lockstep(envs, obs_EO, choose, to_env):
        all_obs.append(step.obs.reshape(obs.shape))
        all_actions.append(step.actions.reshape(tasks, per_task_envs, -1))
        all_mask.append(step.active.reshape(tasks, per_task_envs))
        all_rewards.append(np.where(step.active, step.rewards, 0.0).reshape(tasks, per_task_envs))
    obs_MRTO = np.stack(all_obs, axis=2)
    actions_MRTA = np.stack(all_actions, axis=2)
    mask_MRT = np.stack(all_mask, axis=2).astype(np.float64)
    rewards_MRT = np.stack(all_rewards, axis=2) * mask_MRT
    adv = advantages(obs_MRTO, rewards_MRT, mask_MRT, discount)

    def flat(array: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(
            array.reshape(tasks, -1, *array.shape[3:]), dtype=torch.float32, device=device
        )

    return Episodes(
        obs=flat(obs_MRTO),
        actions=flat(actions_MRTA),
        advantages=flat(adv),
        mask=flat(mask_MRT),
        returns=rewards_MRT.sum(-1),
        steps=int(mask_MRT.sum()),
    )


@dataclass
class Adaptation:
    """The K inner steps on every task: the adapted parameters [M, ...], the parameters that
    acted in each batch, the episodes behind each step, and (training) the adapted policy's."""

    params: Params
    acted: list[Params]
    batches: list[Episodes]
    post: Episodes | None


def adapt(
    params: Params,
    envs_MR: list[list[Any]],
    task_ids_M: list[int],
    seeds_KMR: np.ndarray,
    config: PrompSettings,
    generator: torch.Generator,
    *,
    gather_post: bool = False,
) -> Adaptation:
    """The K inner steps from `params`, each from fresh episodes of the policy it adapts
    (reset seeds seeds_KMR[k]); with `gather_post`, episodes of the adapted policy too
    (seeds_KMR[K])."""
    # A copy: the optimiser updates `params` in place, and the KL penalty needs these as acted.
    params_M = [p.detach().clone() for p in per_task(params, len(envs_MR))]
    acted, batches = [], []
    for k in range(config.inner_steps):
        data = gather(envs_MR, task_ids_M, seeds_KMR[k], params_M, generator, config.discount)
        acted.append(params_M)
        batches.append(data)
        with torch.enable_grad():
            leaves = [p.clone().requires_grad_(True) for p in params_M]
            params_M = [p.detach() for p in inner_step(leaves, data, config.inner_lr, False)]
    post = None
    if gather_post:
        acted.append(params_M)
        post = gather(
            envs_MR,
            task_ids_M,
            seeds_KMR[config.inner_steps],
            params_M,
            generator,
            config.discount,
        )
    return Adaptation(params_M, acted, batches, post)


@dataclass
class MetaStats:
    """What one meta-iteration measured."""

    pre_return: float  # mean episode return before adaptation
    post_return: float  # after the K inner steps
    surrogate: float  # J_clip at the last outer step
    inner_kl: list[float]  # per inner step, at the last outer step
    kl_penalty: list[float]  # eta_k after this iteration's adaptation

    def as_floats(self) -> dict[str, float]:
        out = {
            "promp/pre_return": self.pre_return,
            "promp/post_return": self.post_return,
            "promp/surrogate": self.surrogate,
        }
        for k, (kl, eta) in enumerate(zip(self.inner_kl, self.kl_penalty, strict=True)):
            out[f"promp/inner_kl_{k}"] = kl
            out[f"promp/kl_penalty_{k}"] = eta
        return out


class PrompLearner:
    """The meta-learned initialisation theta, its Adam optimiser and the KL penalty weights."""

    def __init__(
        self,
        config: Config,
        obs_dim: int,
        act_dim: int,
        task_contexts: np.ndarray,
        device: torch.device,
    ):
        self.config, self.device = config, device
        self.task_contexts = np.asarray(task_contexts)
        pro = config.promp
        torch.manual_seed(config.seed)
        self.params = [
            p.to(device).requires_grad_(True)
            for p in init_params(obs_dim, act_dim, pro.hidden, pro.init_log_std)
        ]
        self.optimizer = torch.optim.Adam(self.params, lr=pro.outer_lr)
        self.kl_penalty = [pro.init_kl_penalty] * pro.inner_steps
        self.updates = 0  # outer gradient steps
        self.iterations = 0

    def _objective(
        self,
        batches: list[Episodes],
        old_params: list[Params],
        acted_logp: list[torch.Tensor],
        post: Episodes,
        create_graph: bool,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """J_clip of the policy rebuilt from theta through the inner steps, and the KL of each
        inner step's policy to the one that acted [K]."""
        pro = self.config.promp
        params_M = per_task(self.params, len(post.obs))
        kls = []
        for k, data in enumerate(batches):
            kl = masked_mean(gaussian_kl(old_params[k], params_M, data.obs), data.mask)
            kls.append(kl.mean())
            params_M = inner_step(params_M, data, pro.inner_lr, create_graph, acted_logp[k])
        ratio = torch.exp(log_prob(params_M, post.obs, post.actions) - acted_logp[-1])
        clipped = torch.minimum(
            ratio * post.advantages, ratio.clamp(1 - pro.clip, 1 + pro.clip) * post.advantages
        )
        return masked_mean(clipped, post.mask).mean(), torch.stack(kls)

    def meta_update(
        self, batches: list[Episodes], old_params: list[Params], post: Episodes
    ) -> tuple[float, list[float]]:
        """`outer_steps` steps of ProMP's objective. `old_params[k]` acted in batches[k] and
        old_params[K] in `post`. Returns J_clip and the inner KLs after the last step, which
        set the KL penalties."""
        pro = self.config.promp
        with torch.no_grad():
            acted_logp = [
                log_prob(params, data.obs, data.actions)
                for params, data in zip(old_params, [*batches, post], strict=True)
            ]
        for _ in range(pro.outer_steps):
            surrogate, kls = self._objective(batches, old_params, acted_logp, post, True)
            penalty = torch.tensor(self.kl_penalty, device=self.device)
            loss = -surrogate + (penalty * kls).mean()  # ProMP averages the inner steps' terms
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            self.updates += 1
        surrogate, kls = self._objective(batches, old_params, acted_logp, post, False)
        inner_kl = [float(v) for v in kls.detach()]
        for k, kl in enumerate(inner_kl):  # ProMP's adaptive penalty
            if kl < pro.target_inner_kl / 1.5:
                self.kl_penalty[k] /= 2
            elif kl > pro.target_inner_kl * 1.5:
                self.kl_penalty[k] *= 2
        if not all(math.isfinite(float(p.detach().sum())) for p in self.params):
            from escp.learner.sac import TrainingDiverged

            raise TrainingDiverged(
                f"promp's policy parameters became non-finite at meta-iteration "
                f"{self.iterations}; lower --promp.outer-lr or --promp.inner-lr"
            )
        return float(surrogate.detach()), inner_kl

    def state_dict(self) -> dict[str, Any]:
        return {
            "params": [p.detach().clone() for p in self.params],
            "optimizer": self.optimizer.state_dict(),
            "kl_penalty": list(self.kl_penalty),
            "updates": self.updates,
            "iterations": self.iterations,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        params = state["params"]
        if len(params) != len(self.params) or any(
            a.shape != b.shape for a, b in zip(params, self.params, strict=True)
        ):
            raise ValueError("the policy's parameter shapes differ from the configuration's")
        with torch.no_grad():
            for mine, saved in zip(self.params, params, strict=True):
                mine.copy_(saved)
        self.optimizer.load_state_dict(state["optimizer"])
        self.kl_penalty = [float(v) for v in state["kl_penalty"]]
        self.updates, self.iterations = int(state["updates"]), int(state["iterations"])

    def eval(self) -> None:
        """Nothing to switch: the policy has no train-time-only layers."""

    def agent(self, obs_dim: int, action_low, action_high) -> PrompAgent:
        return PrompAgent(
            [p.detach() for p in self.params],
            self.config.promp,
            obs_dim=obs_dim,
            action_low=action_low,
            action_high=action_high,
            train_contexts=self.task_contexts,
            seed=self.config.seed,
        )


class PrompAgent:
    """Acts with the meta-learned policy, or with the per-env policies `adapt` produced.

    The evaluation calls `adapt(make_env, num_envs, seed)` before each setting's episodes; the
    adapted policies stay until the next `adapt` (`reset` starts episodes, it does not forget)."""

    history = 0  # no window: the policy sees the state alone

    def __init__(
        self,
        params: Params,
        config: PrompSettings,
        *,
        obs_dim: int,
        action_low: np.ndarray,
        action_high: np.ndarray,
        train_contexts: np.ndarray | None = None,
        seed: int = 0,
    ):
        self.params, self.config, self.obs_dim = params, config, obs_dim
        self.low = np.asarray(action_low, dtype=np.float64)
        self.high = np.asarray(action_high, dtype=np.float64)
        self.train_contexts, self.seed = train_contexts, seed
        self.adapted: Params | None = None
        self.latent: np.ndarray | None = None

    def adapt(self, make_env: Callable[[int], Any], num_envs: int, seed: int) -> None:
        """The K inner steps in each of `num_envs` envs (env i on task i mod n, as the
        evaluated episode), from `adapt_episodes` episodes per step."""
        episodes = self.config.adapt_episodes
        envs = [[make_env(i) for _ in range(episodes)] for i in range(num_envs)]
        task_ids = [i % envs[0][0].num_tasks for i in range(num_envs)]
        generator = torch.Generator().manual_seed(seed)
        # Apart from the evaluated episodes' seeds (seed + i).
        seeds = seed + 1_000_000 * np.arange(1, self.config.inner_steps + 1)[:, None, None]
        seeds = seeds + np.arange(num_envs * episodes).reshape(1, num_envs, episodes)
        self.adapted = adapt(self.params, envs, task_ids, seeds, self.config, generator).params
        for row in envs:
            for env in row:
                env.close()

    def reset(self) -> None:
        """A new episode; the adapted policies are kept."""

    @torch.no_grad()
    def act(
        self, obs: np.ndarray, deterministic: bool = True, context: np.ndarray | None = None
    ) -> np.ndarray:
        """The env action for `obs` ([obs_dim] or [E, obs_dim]): the Gaussian's mean (or a
        sample), with env i's adapted policy once `adapt` has run for E envs."""
        single = np.ndim(obs) == 1
        device = self.params[0].device
        obs_t = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=device)
        obs_t = obs_t.reshape(-1, self.obs_dim)
        envs = len(obs_t)
        if self.adapted is not None and len(self.adapted[0]) == envs:
            params, obs_in = self.adapted, obs_t.unsqueeze(1)  # [E, 1, obs] for per-env weights
        else:
            params, obs_in = self.params, obs_t
        action = policy_mean(params, obs_in).reshape(envs, -1)
        if not deterministic:
            std = torch.exp(params[-1]).reshape(-1, action.shape[-1])
            action = action + std * torch.randn_like(action)
        self.latent = np.zeros((envs, 0), dtype=np.float32)
        scaled = scale_actions(action.cpu().numpy().astype(np.float64), self.low, self.high)
        if single:
            self.latent = self.latent[0]
            return scaled[0]
        return scaled


class PrompTrainer(Checkpointed, TrainingLoop):
    """One promp run in memory, the counterpart of
    escp.training.replay_trainer.ReplayTrainer: `run()` (TrainingLoop's) meta-trains to
    total_steps env steps (whole meta-iterations), checkpointing between iterations."""

    @property
    def seats(self) -> list[PrompTrainer]:
        return [self]

    def __init__(self, config: Config, run_dir: Path, progress: bool = True):
        self.config, self.run_dir, self.progress = config, Path(run_dir), progress
        if config.threads:
            torch.set_num_threads(config.threads)
        self.device = resolve_device(config.device)
        pro = config.promp
        self.envs = [
            [training_env(config) for _ in range(pro.episodes_per_task)]
            for _ in range(pro.meta_batch)
        ]
        env = self.envs[0][0]
        self.obs_dim = env.observation_space.shape[0]
        self.learner = PrompLearner(
            config, self.obs_dim, env.action_space.shape[0], env.contexts, self.device
        )
        self.eval_agent_bounds = (env.action_space.low, env.action_space.high)
        self.step = 0
        self.episodes = 0

    def iterate(self) -> MetaStats:
        """One meta-iteration; its randomness comes from (seed, iteration) alone, so a run
        resumed between iterations continues exactly."""
        cfg, pro, learner = self.config, self.config.promp, self.learner
        iteration = learner.iterations
        rng = np.random.default_rng([cfg.seed, iteration])
        num_train = self.envs[0][0].num_tasks
        tasks = rng.choice(num_train, pro.meta_batch, replace=pro.meta_batch > num_train)
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        seeds = rng.integers(
            2**31, size=(pro.inner_steps + 1, pro.meta_batch, pro.episodes_per_task)
        )
        run = adapt(learner.params, self.envs, list(tasks), seeds, pro, generator, gather_post=True)
        batches, post = run.batches, run.post
        surrogate, inner_kl = learner.meta_update(batches, run.acted, post)
        learner.iterations += 1
        gathered = [*batches, post]
        self.step += sum(d.steps for d in gathered)
        self.episodes += sum(d.returns.size for d in gathered)
        return MetaStats(
            pre_return=float(batches[0].returns.mean()),
            post_return=float(post.returns.mean()),
            surrogate=surrogate,
            inner_kl=inner_kl,
            kl_penalty=list(learner.kl_penalty),
        )

    def parts(self) -> dict[str, Any]:
        return {"learner": self.learner}

    def evaluate(self, num_envs: int | None) -> dict[str, dict[str, object]]:
        agent = self.learner.agent(self.obs_dim, *self.eval_agent_bounds)
        return evaluate(agent, self.config.suite, self.config.seed, num_envs)

    def advance(self) -> list[dict[str, float] | None]:
        """One meta-iteration; its train/ row."""
        stats = self.iterate()
        return [{"train/episode_return": stats.post_return, **stats.as_floats()}]


@dataclass(frozen=True)
class PrompConfig(Config):
    """promp: its own on-policy learner; none of the SAC, encoder or replay settings."""

    algo: str = "promp"
    promp: PrompSettings = field(default_factory=PrompSettings)


def budget(base: Config, name: str, suite: Suite) -> Config:
    """promp's own budget: on-policy, it needs far more env steps than the replay-based entries,
    and each costs far less (no update per step; docs/algorithms/promp.md)."""
    if name == "quick":  # two meta-iterations of two tasks, one episode before and after a step
        steps = 2 * 2 * (base.promp.inner_steps + 1) * suite.episode_steps
        return replace(
            base,
            total_steps=steps,
            eval_every=0,
            eval_envs=4,
            checkpoint_every=steps // 2,
            **{"promp.meta_batch": 2, "promp.episodes_per_task": 1, "promp.adapt_episodes": 1},
        )
    steps = 5_000_000 if suite.is_gridworld else 20_000_000
    return replace(base, total_steps=steps, eval_every=steps // 10, checkpoint_every=steps // 20)


SPEC = AlgoSpec(
    "promp",
    None,
    "ProMP: a meta-learned policy adapted by policy-gradient steps (on-policy)",
    PrompConfig,
    on_policy=True,
    packable=False,
    budget=budget,
    learner=PrompLearner,
    trainer=PrompTrainer,
)
