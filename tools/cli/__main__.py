import sys

from formation.tools.cli.main import main

sys.exit(main())
