"""python -m generation.vlm: the generator commands (same as ``zerowbc vlm``)."""

import sys

from generation.vlm.cli import main

sys.exit(main())
