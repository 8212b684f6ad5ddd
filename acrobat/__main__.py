"""``python -m acrobat`` is the ``acrobat`` command."""
import sys

from .cli import main

sys.exit(main())
