import os
import shutil
import tempfile

import jax

jax.config.update("jax_enable_x64", True)

# One persistent compilation cache for the whole session, shared by the xdist workers: each
# worker otherwise compiles the same solves again (the default solve of the reference alone is
# 15-20 s). The controller makes the folder before it starts the workers, which inherit it; the
# command-line tests use it too (POWERBALANCE_CACHE), so the user's own cache is left alone. As
# for the command line (powerbalance/_cli.py), equinox's runtime checks, host callbacks JAX will
# not cache, answer NaN instead of raising: the only ones traced into a solve are diffrax's checks
# of the saved times, which validated inputs pass, and a NaN is turned into a SolveError by every
# solve's finiteness check.
_OWN = "POWERBALANCE_CACHE" not in os.environ
if _OWN:
    os.environ["POWERBALANCE_CACHE"] = tempfile.mkdtemp(prefix="powerbalance-test-jax-")
jax.config.update("jax_compilation_cache_dir", os.environ["POWERBALANCE_CACHE"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
if "EQX_ON_ERROR" not in os.environ:
    import equinox._errors as _errors

    _errors.EQX_ON_ERROR = "nan"


def pytest_unconfigure(config):
    if _OWN and not hasattr(config, "workerinput"):  # the controller (or a run without workers)
        shutil.rmtree(os.environ["POWERBALANCE_CACHE"], ignore_errors=True)
