"""`python -m simplant ...` = `simplant ...`."""

import sys

from simplant.cli import main

sys.exit(main())
