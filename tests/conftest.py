import os

# Tests run on the CPU; keep XLA from grabbing every core's worth of threads per process.
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
# Tests are dominated by compilation: XLA's backend optimisation level 1 compiles training
# programs about 35% faster here with no measurable loss of run time (level 0 runs 2.5x slower).
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=1"
    ).strip()

import jax

# Many tests compile the same training programs: share compiled executables across tests
# and test processes through XLA's persistent cache. IGNT_JAX_XLA_CACHE=off disables it
# (to time a cold run); any other value is the cache directory.
_cache = os.environ.get(
    "IGNT_JAX_XLA_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "ignt_jax_xla")
)
if _cache != "off":
    jax.config.update("jax_compilation_cache_dir", _cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def pytest_xdist_auto_num_workers(config) -> int:
    """``-n auto`` (pyproject's addopts): one test process per core, at most 4. Each process
    holds its own compiled programs (up to about 3 GB), so more would cost memory and gain
    little."""
    return max(1, min(os.cpu_count() or 1, 4))
