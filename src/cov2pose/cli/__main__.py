"""``python -m cov2pose.cli``: the ``cov2pose`` command."""

import sys

from cov2pose.cli import main

sys.exit(main())
