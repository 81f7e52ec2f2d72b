"""``python -m tensegrity_gym`` is the ``tensegrity-gym`` command."""

import sys

from .cli import main

sys.exit(main())
