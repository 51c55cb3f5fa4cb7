"""`python -m station.cli`: the `station` command."""
import sys

from .main import main

sys.exit(main())
