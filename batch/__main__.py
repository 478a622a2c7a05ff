"""``python -m constrained_unwrap.batch``: the batch command (``batch.main``)."""
import sys

from . import main

# guarded: spawned worker processes import the main module again
if __name__ == "__main__":
    sys.exit(main())
