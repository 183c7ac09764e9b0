"""``python -m axial_jax``: the ``axial-jax`` command line."""

import sys

from axial_jax.cli.main import main

sys.exit(main())
