"""python -m generation.tokenizer: the tokenizer commands (same as ``zerowbc tokenizer``)."""

import sys

from generation.tokenizer.cli import main

sys.exit(main())
