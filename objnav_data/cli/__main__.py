"""`python -m objnav_data.cli ...` is `objnav-data ...`."""

import sys

from objnav_data.cli.main import main

sys.exit(main())
