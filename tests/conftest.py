"""Shared fixtures. `jax_compile_cache`: JAX's persistent compilation cache for planner tests.

Every training test builds a new trainer and so a new jitted program with the same HLO;
with the cache (in the session's temporary directory) only the first one compiles.

JAX decides at a process's first compilation whether it uses the persistent cache, so
the fixture takes effect only where a module that uses it compiles first (one planner
test file run alone, as while working on it). In the whole suite the environment tests
compile first and the fixture changes nothing. A session-wide cache, set before the first
compilation, was measured slower on 2 cores (714 s against 547 s for the default suite),
so the suite does not use one.
"""

import jax
import pytest


@pytest.fixture(scope="module")
def jax_compile_cache(tmp_path_factory):
    before = (jax.config.jax_compilation_cache_dir,
              jax.config.jax_persistent_cache_min_compile_time_secs)
    path = tmp_path_factory.getbasetemp() / "planner-jax-cache"
    path.mkdir(exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    yield path
    jax.config.update("jax_compilation_cache_dir", before[0])
    jax.config.update("jax_persistent_cache_min_compile_time_secs", before[1])
