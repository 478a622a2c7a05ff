"""``python -m constrained_unwrap.batch``: the batch command (``batch.main``)."""
import sys

from . import main

sys.exit(main())
