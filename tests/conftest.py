import os

import jax

jax.config.update("jax_enable_x64", True)

# The command line keeps a persistent compilation cache (powerbalance/_cli.py) and, to fill it,
# stores every compile from then on in that process. In the suite that meant every later test of a
# worker writing its programs to disk after the first CLI test: measured on a clean clone, a
# session-wide cache made the suite 14 min instead of 9.6. The CLI tests run without it; what they
# check (the output) does not depend on it.
os.environ.setdefault("POWERBALANCE_CACHE", "off")
