"""The credit view: per-UAV Shapley credit along an episode from a run's learnt critic."""

import jax
import numpy as np
import pytest

from jaxswarm.analysis import credit
from jaxswarm.runs import runner
from jaxswarm.runs.programs import make_init
from jaxswarm.runs.rundir import RunDir
from jaxswarm.training.train import make_train
from tests.helpers import tiny_config


def make_learner_run(path, algo, **changes):
    """A run directory whose checkpoint holds an untrained learner's whole run state."""
    config = tiny_config(**{"algo": algo, "out": str(path), "env.team_size": 4, **changes})
    runner.open_run_dir(RunDir(str(path)), config)
    trainer = make_train(config)
    state = jax.jit(make_init(trainer))(jax.random.key(3)[None])
    ckpt = RunDir(str(path)).checkpointer(config=config)
    ckpt.save(1, state, jax.vmap(trainer.policy)(state.train))
    ckpt.wait()
    ckpt.close()
    return str(path)


@pytest.fixture(scope="module")
def view(tmp_path_factory):
    run = make_learner_run(tmp_path_factory.mktemp("credit") / "run", "smfmarl")
    return credit.run_credit(run, opponent="random", seed=1, num_samples=64)


def test_credits_sum_to_the_camps_value_and_stop_at_removal(view):
    steps, n = view.credit.shape
    assert (steps, n) == (100, 4)
    np.testing.assert_allclose(view.credit.sum(axis=1), view.value, rtol=1e-4, atol=1e-5)
    assert np.all(view.credit[~view.alive] == 0)
    assert np.any(view.credit[view.alive] != 0)
    # a UAV removed at step t is alive before it and never after
    for t, i in zip(*np.nonzero(view.losses)):
        assert view.alive[t, i] and not view.alive[t + 1 :, i].any()
    assert not (view.catches & ~view.alive).any()  # only an alive UAV catches
    assert view.winner in (0, 1, -1, -2)


def test_the_plot_is_written(view, tmp_path):
    path = tmp_path / "credit.png"
    credit.plot_credit(view, str(path))
    assert path.stat().st_size > 10_000


def test_a_run_without_a_coalition_critic_is_refused(tmp_path):
    run = make_learner_run(tmp_path / "mfac", "mfac")
    with pytest.raises(ValueError, match="mfac, which has no coalition critic"):
        credit.run_credit(run)
