"""`python -m dropdagger.cli`: the `dropdagger` command."""

import sys

from dropdagger.cli import main

main(sys.argv[1:])
