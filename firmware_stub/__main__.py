"""``python -m firmware_stub``: the same as the ``firmware-stub`` console script."""

import sys

from firmware_stub.cli import main

sys.exit(main())
