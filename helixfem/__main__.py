import sys

from helixfem.cli import main

sys.exit(main())
