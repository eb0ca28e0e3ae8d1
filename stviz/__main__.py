import sys

from stviz.cli import main

sys.exit(main())
