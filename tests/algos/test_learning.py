"""Learning smoke test: every algorithm's update solves a per-agent contextual bandit.

Each agent's reward is -|a_i - target(o_i)|², the target being the first two features of its
own observation, and every transition terminates. A deterministic actor trained through its
critic must move its greedy action onto the target, a discrete policy onto the grid action
nearest it; a sign error, a wrong stop-gradient, a target network that never moves or a
critic that ignores the actions all fail this.
"""

import jax
import jax.numpy as jnp
import pytest

from jaxswarm.algos import (
    COMAConfig,
    MADDPGConfig,
    MAPPOConfig,
    MFACConfig,
    MFQConfig,
    QMIXConfig,
    SMFMARLConfig,
    SQDDPGConfig,
    TeamBatch,
    make_coma,
    make_maddpg,
    make_mappo,
    make_mfac,
    make_mfq,
    make_qmix,
    make_smfmarl,
    make_sqddpg,
)
from tests.helpers import OPTIMISED

pytestmark = pytest.mark.slow

N, OBS, STATE = 4, 6, 10
FAST = dict(actor_hidden=(64,), critic_hidden=(64,), actor_lr=1e-3, critic_lr=1e-3)
ALGOS = {
    "smfmarl": lambda: make_smfmarl(SMFMARLConfig(**FAST), OBS, STATE, N),
    "smfmarl-team": lambda: make_smfmarl(SMFMARLConfig(**FAST, critic_view="team"), OBS, STATE, N),
    "mfac": lambda: make_mfac(MFACConfig(**FAST), OBS, STATE, N),
    # the joint critic values all N actions from the state, which holds every observation
    # here; a second hidden layer fits that sum of N quadratics
    "maddpg": lambda: make_maddpg(
        MADDPGConfig(**{**FAST, "critic_hidden": (64, 64)}), OBS, N * OBS, N
    ),
    # each marginal contribution is told its agent, so one layer fits its own quadratic
    "sqddpg": lambda: make_sqddpg(SQDDPGConfig(**FAST), OBS, N * OBS, N),
    "qmix": lambda: make_qmix(QMIXConfig(hidden=(64,), lr=1e-3), OBS, STATE, N),
    # the bandit's rewards are O(1): a Boltzmann temperature of that order keeps exploring
    "mfq": lambda: make_mfq(MFQConfig(hidden=(64,), lr=1e-3, temperature=1.0), OBS, STATE, N),
    # a policy gradient on the grid: the actor slower than the critic, and an entropy bonus
    # that keeps it off "always (0, 0)" (0.67, the best blind action) until the critic
    # tells the actions apart
    "coma": lambda: make_coma(
        COMAConfig(actor_hidden=(64,), critic_hidden=(64, 64), critic_lr=1e-3, entropy_coef=0.05),
        OBS,
        N * OBS,
        N,
    ),
    "mappo": lambda: make_mappo(
        MAPPOConfig(actor_hidden=(64,), critic_hidden=(64,)), OBS, STATE, N
    ),
}
STATE_DIM = {"maddpg": N * OBS, "sqddpg": N * OBS, "coma": N * OBS}
# The grid {-1, 0, 1}² is 1/12 per coordinate from a uniform target on average (1/6 in all):
# the best a discrete policy can do.
# transitions per update: 32, and 64 where the gradient needs less noise (the team view's one
# critic for the camp, COMA's policy gradient)
BATCH = {"smfmarl-team": 64, "coma": 64}
# COMA's policy gradient converges slowest: its actor alone, given the true action values,
# needs 6000 steps to reach 0.25; 0.4 is well under the blind policy's 0.67.
BAR = {"qmix": 0.25, "mfq": 0.25, "coma": 0.4}


def bandit_batch(algo, actor, key, state_dim=STATE, B=32) -> TeamBatch:
    k_obs, k_act = jax.random.split(key)
    obs = jax.random.uniform(k_obs, (B, N, OBS), minval=-1, maxval=1)
    actions = algo.act(actor, obs, k_act, 0.3)  # exploring, 30% into a run
    reward = -jnp.sum((actions - obs[..., :2]) ** 2, -1)
    alive = jnp.ones((B, N), bool)
    state = obs.reshape(B, -1)[:, :state_dim]
    return TeamBatch(
        obs=obs,
        state=state,
        actions=actions,
        alive=alive,
        reward=reward.sum(-1),
        agent_reward=reward,
        terminated=jnp.ones(B),
        next_obs=obs,
        next_state=state,
        next_alive=alive,
        done=jnp.ones(B),
        weights=jnp.ones(B),
    )


def greedy_error(algo, actor) -> float:
    obs = jax.random.uniform(jax.random.key(99), (256, N, OBS), minval=-1, maxval=1)
    actions = algo.policy(actor, obs, None)
    return float(jnp.mean(jnp.sum((actions - obs[..., :2]) ** 2, -1)))


@pytest.mark.parametrize("name", sorted(ALGOS))
def test_update_learns_a_per_agent_bandit(name):
    algo = ALGOS[name]()

    def step(state, key):
        key_batch, key_update = jax.random.split(key)
        params, state_dim = algo.policy_params(state), STATE_DIM.get(name, STATE)
        batch = bandit_batch(algo, params, key_batch, state_dim, BATCH.get(name, 32))
        if algo.on_policy:  # one step of B envs, sampled by the policy being updated
            batch = jax.tree.map(lambda x: x[None], batch)
        return algo.update(state, batch, key_update, jnp.float32(0.3))[0], None

    state = algo.init(jax.random.key(0))
    before = greedy_error(algo, algo.policy_params(state))
    learn = jax.jit(lambda s, k: jax.lax.scan(step, s, k), compiler_options=OPTIMISED)
    state, _ = learn(state, jax.random.split(jax.random.key(1), 1500))
    after = greedy_error(algo, algo.policy_params(state))
    assert before > 0.3  # the untrained actor sits near a = 0
    assert after < BAR.get(name, 0.05), f"{name}: greedy error {before:.3f} -> {after:.3f}"
