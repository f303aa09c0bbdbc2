"""docs/extending.md, kept working: a new algorithm and a new suite, each defined here in the
test as a user would define theirs, trained and evaluated by the unchanged package."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from own_settings import its_own

import escp
from escp.algos import ALGOS, AlgoSpec, check_settings
from escp.algos.presets import preset
from escp.envs import suites
from escp.evaluation.evaluate import evaluate
from escp.runs import stored
from escp.training.loop import Checkpointed, TrainingLoop, training_env

# --- a new algorithm: ESCP's variance term alone, without the log-det that separates tasks ---
# It is defined outside the package, as a user's own module (tests/plugin_demo/, the code of
# docs/extending.md; tests/test_plugins.py offers it through an entry point).

sys.path.insert(0, str(Path(__file__).parent / "plugin_demo"))
from escp_variance_only import ALGORITHM as VARIANCE_ONLY
from escp_variance_only import SUITE as CHEETAH_DAMPING
from escp_variance_only import variance_only_context, variance_only_loss

sys.path.pop(0)

TINY = {
    "encoder.pre_hidden": 16,
    "encoder.gru_hidden": 16,
    "encoder.history": 4,
    "sac.actor_hidden": (16,),
    "sac.critic_hidden": (16,),
    "sac.batch_size": 16,
    "random_steps": 200,
    "learning_starts": 200,
    "final_eval_envs": 2,
}


def test_a_new_algorithm_is_one_registry_entry(tmp_path, monkeypatch):
    monkeypatch.setitem(ALGOS, VARIANCE_ONLY.name, VARIANCE_ONLY)
    config = preset("quick", "gridworld", algo=VARIANCE_ONLY.name, total_steps=400, **TINY)
    results = escp.train(config, tmp_path / "run", progress=False)
    assert set(results) == {"stationary", "changing", "ood_changing"}
    metrics = (tmp_path / "run" / "metrics.csv").read_text()
    assert "train/variance_only" in metrics and "train/logdet" not in metrics
    agent = escp.load(tmp_path / "run")  # it loads and acts like any entry
    assert agent.act(np.zeros(2)).shape == (2,)
    # its seeds pack: its context model is an EncoderContext, its objective elementwise per seed
    packed = escp.train(config, tmp_path / "packed", seeds=(0, 1), progress=False)
    assert set(packed) == {0, 1}


def test_the_new_objective_pulls_each_tasks_latents_together():
    torch.manual_seed(0)
    z = torch.randn(64, 3, requires_grad=True)
    task_id = torch.arange(64) % 4
    zbar, seen = torch.zeros(4, 3), torch.zeros(4, dtype=torch.bool)
    loss, _, _ = variance_only_loss(z, task_id, zbar, seen, ema=0.0)
    loss.backward()
    with torch.no_grad():
        moved = z - 0.5 * z.grad * 64 / 2  # half a step toward each task's mean
        after, _, _ = variance_only_loss(moved, task_id, zbar, seen, ema=0.0)
    assert after < 0.5 * loss


# --- a new algorithm with its own learner and trainer: the uniform random policy ---


class RandomAgent:
    """Acts uniformly within the action bounds, the floor every method must beat; the shared
    evaluation drives it like any agent (`reset`, `act`, `latent`, `adapt`, `history`)."""

    history = 0  # it reads no window

    def __init__(self, low, high, train_contexts, seed: int):
        self.low, self.high = np.asarray(low), np.asarray(high)
        self.train_contexts = train_contexts
        self.rng = np.random.default_rng(seed)
        self.latent = np.zeros(0, dtype=np.float32)

    def adapt(self, make_env, num_envs: int, seed: int) -> None:
        """No test-time steps: nothing to adapt."""

    def reset(self) -> None:
        """No memory between episodes."""

    def act(self, obs, deterministic: bool = False, context=None):
        single = np.asarray(obs).ndim == 1
        count = 1 if single else len(obs)
        actions = self.rng.uniform(self.low, self.high, size=(count, len(self.low)))
        self.latent = np.zeros((count, 0), dtype=np.float32)
        if single:
            self.latent = self.latent[0]
            return actions[0]
        return actions


class RandomLearner:
    """Nothing to learn; it counts the episodes it was shown (what its checkpoint keeps)."""

    def __init__(self, config, obs_dim, act_dim, task_contexts, device):
        self.config, self.device = config, device
        self.task_contexts = np.asarray(task_contexts)
        self.updates = 0

    def state_dict(self) -> dict:
        return {"updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.updates = int(state["updates"])

    def eval(self) -> None:
        """No networks to switch to evaluation mode."""

    def agent(self, obs_dim, action_low, action_high) -> RandomAgent:
        return RandomAgent(action_low, action_high, self.task_contexts, self.config.seed)


class RandomTrainer(Checkpointed, TrainingLoop):
    """One episode per unit of work; the shared loop does evaluation, checkpoints, status."""

    def __init__(self, config, run_dir, progress=True):
        self.config, self.run_dir, self.progress = config, Path(run_dir), progress
        self.device = torch.device("cpu")
        self.env = training_env(config)
        self.bounds = self.env.action_space.low, self.env.action_space.high
        self.obs_dim, act_dim = self.env.observation_space.shape[0], len(self.bounds[0])
        self.learner = RandomLearner(config, self.obs_dim, act_dim, self.env.contexts, self.device)
        self.acting = self.learner.agent(self.obs_dim, *self.bounds)
        self.step = self.episodes = 0

    @property
    def seats(self):
        return [self]

    def parts(self):
        return {"learner": self.learner}

    def evaluate(self, num_envs):
        agent = self.learner.agent(self.obs_dim, *self.bounds)
        return evaluate(agent, self.config.suite, self.config.seed, num_envs)

    def advance(self):
        obs, _ = self.env.reset(seed=self.config.seed + self.episodes)
        episode_return, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = self.env.step(self.acting.act(obs))
            episode_return += float(reward)
            self.step += 1
            done = terminated or truncated
        self.episodes += 1
        self.learner.updates += 1
        return [{"train/episode_return": episode_return}]


RANDOM_POLICY = AlgoSpec(
    "random-policy",
    None,  # no context model
    "Uniform random actions: the floor",
    escp.Config,  # the run's own settings alone: no replay, no SAC, no encoder
    learner=RandomLearner,
    trainer=RandomTrainer,
)


def test_an_algorithm_with_its_own_learner_and_trainer_is_one_registry_entry(tmp_path, monkeypatch):
    monkeypatch.setitem(ALGOS, RANDOM_POLICY.name, RANDOM_POLICY)
    config = preset("quick", "gridworld", algo=RANDOM_POLICY.name, total_steps=400)
    config = escp.core.config.replace(config, checkpoint_every=200, final_eval_envs=2)
    results = escp.train(config, tmp_path / "run", progress=False)
    assert set(results) == {"stationary", "changing", "ood_changing"}
    status = json.loads((tmp_path / "run" / "status.json").read_text())
    assert status["state"] == "finished" and status["step"] >= 400
    assert "train/episode_return" in (tmp_path / "run" / "metrics.csv").read_text()
    agent = escp.load(tmp_path / "run")  # rebuilt through the entry's learner
    assert isinstance(agent, RandomAgent) and agent.act(np.zeros(2)).shape == (2,)
    with pytest.raises(escp.ConfigError, match="--sac.batch-size is not a setting"):
        check_settings(RANDOM_POLICY.name, ["sac.batch_size"])  # what the CLI asks of a flag
    with pytest.raises(escp.ConfigError, match="random-policy cannot be packed"):
        escp.train(config, tmp_path / "packed", seeds=(0, 1), progress=False)
    with pytest.raises(escp.ConfigError, match="no stand-alone policy to export"):
        escp.export_policy(tmp_path / "run", tmp_path / "policy.pt")


def test_an_entry_is_a_context_model_or_its_own_learner_and_trainer():
    with pytest.raises(ValueError, match="not a mix"):
        AlgoSpec("half", None, "a learner without a context model", learner=RandomLearner)
    with pytest.raises(ValueError, match="not a mix"):
        AlgoSpec(
            "both", variance_only_context, "both", learner=RandomLearner, trainer=RandomTrainer
        )


# --- a new suite: HalfCheetah with its joints' damping alone varying (the plugin's SUITE) ---


def test_a_new_suite_is_one_suite_entry(tmp_path, monkeypatch):
    monkeypatch.setitem(suites.SUITES, CHEETAH_DAMPING.name, CHEETAH_DAMPING)
    env = escp.envs.make(CHEETAH_DAMPING.name, split="test", changing=True)
    obs, info = env.reset(seed=0)
    assert obs.shape == (17,) and np.asarray(info["context"]).shape == (1,)
    assert preset("paper", CHEETAH_DAMPING.name).total_steps == 2_400_000
    config = preset(
        "quick", CHEETAH_DAMPING.name, algo="sac", total_steps=300, **its_own("sac", TINY)
    )
    escp.train(config, tmp_path / "run", progress=False)
    summary = json.loads((tmp_path / "run" / "eval.json").read_text())
    assert summary["results"]["changing"]["changes"] > 0
    assert stored.read_config(tmp_path / "run").suite == CHEETAH_DAMPING.name


def test_an_unregistered_name_is_refused_with_the_registry_listed():
    with pytest.raises(escp.ConfigError, match="escp-variance-only"):  # not registered here
        preset("quick", "gridworld", algo="escp-variance-only")


def test_the_new_algorithm_honours_every_setting_it_declares_and_refuses_the_others():
    from escp.algos import make_learner
    from escp.core.nets import WindowMLPEncoder

    with_mlp = {"encoder.kind": "mlp", "sac.critic_context": "latent", "precision": "fp32"}
    ALGOS[VARIANCE_ONLY.name] = VARIANCE_ONLY
    try:
        config = preset("quick", "gridworld", algo=VARIANCE_ONLY.name, **{**TINY, **with_mlp})
        context = make_learner(config, 2, 2, np.zeros((4, 2)), torch.device("cpu")).context
        assert isinstance(context.encoder, WindowMLPEncoder)  # --encoder.kind mlp reached it
        assert not context.critic_reads_task_mean  # --sac.critic-context latent reached it
        with pytest.raises(escp.ConfigError, match="not a setting of --algo escp-variance-only"):
            check_settings(VARIANCE_ONLY.name, ["objective.rbf_alpha"])  # ESCP's loss: not its
    finally:
        ALGOS.pop(VARIANCE_ONLY.name)
