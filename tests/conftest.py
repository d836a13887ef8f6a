"""Test-session settings: cheaper XLA compilation and one compilation cache for the session.

The tests run tiny configs, so compiling, not running, is most of their time:
- XLA's CPU backend compiles with LLVM optimisation level 0 and without its fusion emitters
  (`XLA_FLAGS`, appended to any the caller set): each takes about a third off compiling a
  trainer chunk. They change how fast the compiled code runs, not what it computes; speed is
  measured in experiments/, never here. The few tests that run long compiled loops (the
  learning smoke tests) ask for optimised code for those loops (`tests.helpers.OPTIMISED`).
- Several tests compile the same programs (the runner's runs, the notebook's tiny run, the
  CLI's). JAX's persistent compilation cache, in a fresh temporary folder removed at the end,
  loads a program compiled once in the session instead of compiling it again. The folder is
  made by the first process that loads this file (pytest itself, or its only process without
  pytest-xdist) and handed on by environment variables to every process it starts: the xdist
  workers, the notebook's kernel, `python -m jaxswarm`. Nothing leaks between sessions or into
  CI.
- The suite runs on every core (pytest-xdist, `-n auto --dist loadfile` in pyproject.toml):
  compiling and tracing use one core each, so two test files compile side by side. A file's
  tests stay on one worker, so its module fixtures still compile once.
"""

import os
import shutil
import tempfile

os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "")
    + " --xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"
).strip()

import jax  # noqa: E402  (after XLA_FLAGS, which the backend reads when it starts)

_OWNER = "JAXSWARM_TEST_CACHE_DIR" not in os.environ  # this process made the folder
if _OWNER:
    os.environ["JAXSWARM_TEST_CACHE_DIR"] = tempfile.mkdtemp(prefix="jaxswarm-test-xla-")
_CACHE_DIR = os.environ["JAXSWARM_TEST_CACHE_DIR"]
os.environ["JAX_COMPILATION_CACHE_DIR"] = _CACHE_DIR
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"


def pytest_configure(config):
    jax.config.update("jax_compilation_cache_dir", _CACHE_DIR)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def pytest_unconfigure(config):
    if _OWNER:
        shutil.rmtree(_CACHE_DIR, ignore_errors=True)
