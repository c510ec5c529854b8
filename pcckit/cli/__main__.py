import sys

from pcckit.cli.commands import main

sys.exit(main())
