import sys

from shovelsim.cli import main

sys.exit(main())
