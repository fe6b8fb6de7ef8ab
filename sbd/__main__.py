import sys

from sbd.cli import main

sys.exit(main())
