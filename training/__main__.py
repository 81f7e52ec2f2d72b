"""``python -m training`` is the ``tensegrity-gym`` command (:mod:`training.cli`)."""

import sys

from .cli import main

sys.exit(main())
