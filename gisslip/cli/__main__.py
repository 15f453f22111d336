import sys

from gisslip.cli import main

sys.exit(main())
