"""``python -m kcalib.cli`` (e.g. under ``torchrun``)."""

import sys

from kcalib.cli import main

sys.exit(main())
