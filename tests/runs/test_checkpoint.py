"""Checkpoints (orbax): an exact round trip of a pytree with typed keys, pruning, and clear
errors for a missing or mismatched checkpoint."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxswarm.runs.checkpoint import Checkpointer


def tree(scale=1.0):
    return {
        "w": scale * jnp.arange(6, dtype=jnp.float32).reshape(2, 3),
        "step": jnp.int32(7),
        "key": jax.random.key(3),
    }


def test_round_trip_keeps_values_dtypes_and_typed_keys(tmp_path):
    ckpt = Checkpointer(str(tmp_path), keep=2)
    for step in (1, 2, 3):
        ckpt.save(step, tree(step), {"p": jnp.full(2, float(step))})
    ckpt.wait()
    assert ckpt.latest_step() == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["2", "3"]
    step, restored = ckpt.restore(tree(0.0))
    assert step == 3
    np.testing.assert_array_equal(restored["w"], tree(3.0)["w"])
    assert restored["step"].dtype == jnp.int32 and int(restored["step"]) == 7
    assert jax.dtypes.issubdtype(restored["key"].dtype, jax.dtypes.prng_key)
    np.testing.assert_array_equal(
        jax.random.key_data(restored["key"]), jax.random.key_data(jax.random.key(3))
    )
    np.testing.assert_array_equal(ckpt.restore_policy({"p": jnp.zeros(2)}, step=2)["p"], 2.0)
    ckpt.close()


def test_missing_and_mismatched_checkpoints_are_clear_errors(tmp_path):
    empty = Checkpointer(str(tmp_path / "empty"))
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        empty.restore(tree())
    empty.close()
    ckpt = Checkpointer(str(tmp_path / "run"))
    ckpt.save(1, tree(), {"p": jnp.zeros(2)})
    ckpt.wait()
    wrong = dict(tree(), w=jnp.zeros((4, 4)))
    with pytest.raises(ValueError, match="does not match this config"):
        ckpt.restore(wrong)
    ckpt.close()


def test_a_checkpoint_recording_the_earlier_config_digest_restores_as_its_runs(tmp_path):
    """Checkpoints whose identity digests the config with its total step count (as jaxswarm
    recorded before a run could be extended) still restore; any other digest is refused."""
    import json

    import jaxswarm
    from jaxswarm.runs.rundir import NOT_IDENTITY_0_1, config_digest
    from tests.helpers import make_run, tiny_config

    run = make_run(tmp_path / "run", "smfmarl")
    record_file = tmp_path / "run" / "checkpoints" / "1" / "jaxswarm.json"
    record = json.loads(record_file.read_text())
    config = tiny_config(out=run)
    for digest, restores in ((config_digest(config, NOT_IDENTITY_0_1), True), ("0" * 64, False)):
        record["identity"]["config_sha256"] = digest
        record_file.write_text(json.dumps(record))
        if restores:
            assert jaxswarm.load_policy(run)[1] is not None
        else:
            with pytest.raises(ValueError, match="belongs to another run: config_sha256"):
                jaxswarm.load_policy(run)
