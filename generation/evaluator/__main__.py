"""python -m generation.evaluator: the evaluator commands (same as ``zerowbc evaluator``)."""

import sys

from generation.evaluator.cli import main

sys.exit(main())
